// One target character as the runtime uses it: its Neural Context Matcher, the feature statistics
// that normalise the matcher's inputs and outputs, a small database of its encoded features (for
// the nearest-neighbour baseline and the matcher's first frame), and the skeleton it outputs.
//
// Normalisation (reference spec 7 and 8.2), every statistic of shape (N, C):
//   normalised = (x - mean) / (std / w),  w[t * 6 + p] = linspace(1, temporal_weight_max, T/4)[t]
// so tokens nearer the current frame count up to temporal_weight_max times more in distances and
// losses (the reference: 3; the paper's plain distance: 1).
//   source context f(z_src)   -> src_cnt_mean / src_cnt_std   (over the stage-2 source features)
//   character feature z_cha   -> z_mean / z_std               (over the character's features)
//   context for searching     -> search_mean / search_std     (over both sets)
//
// Stored in a model bundle as section "character/<name>" (a libtorch archive: "ncm" and the
// tensors) plus metadata JSON in the header (see model_bundle.h).
#pragma once

#include <torch/torch.h>

#include <string>

#include "mocha/core/skeleton.h"
#include "mocha/nn/ncm.h"
#include "mocha/nn/serialize.h"

namespace mocha::nn {

torch::Tensor temporalWeight(int tokens, int parts, double max_weight);  // (N, 1)

// Row index of the nearest key (Euclidean) for each query: keys (K, D), queries (B, D) -> (B).
torch::Tensor nearestRows(const torch::Tensor& keys, const torch::Tensor& queries);
// The same with the keys' squared norms (K) computed once (squaredRowNorms), for a search
// repeated over fixed keys: the norms cost as much as the search itself.
torch::Tensor squaredRowNorms(const torch::Tensor& keys);
torch::Tensor nearestRows(const torch::Tensor& keys, const torch::Tensor& key_norms, const torch::Tensor& queries);

// The normalisations above, in one place (stage 2 trains with them, the runtime applies them).
struct FeatureNorm {
  torch::Tensor weight;                      // (N, 1)
  torch::Tensor src_cnt_mean, src_cnt_std;   // (N, C)
  torch::Tensor z_mean, z_std;
  torch::Tensor search_mean, search_std;

  torch::Tensor normSource(const torch::Tensor& cnt) const { return (cnt - src_cnt_mean) / src_cnt_std * weight; }
  torch::Tensor normZ(const torch::Tensor& z) const { return (z - z_mean) / z_std * weight; }
  torch::Tensor denormZ(const torch::Tensor& zn) const { return zn / weight * z_std + z_mean; }
  torch::Tensor normSearch(const torch::Tensor& cnt) const { return (cnt - search_mean) / search_std * weight; }
  FeatureNorm to(const torch::Device& d) const;
};

struct CharacterModel {
  std::string name, description;
  NcmOptions ncm_options;
  NeuralContextMatcher ncm{nullptr};
  double temporal_weight_max = 3.0;
  FeatureNorm norm;
  torch::Tensor database_z;                       // (K, N, C) encoded character features
  torch::Tensor database_action;                  // (K) int64 action (content) index, -1 unknown
  Skeleton skeleton;                              // network joints with the character's proportions
  std::string metadata_json = "{}";               // everything else (clips, training record, figures)

  // Section bytes and header metadata (with the configuration and skeleton), and back. The
  // matcher's parameters in `precision`; the database is float16 either way.
  std::string sectionBytes(StoredPrecision precision = StoredPrecision::Float32);
  std::string headerJson() const;
  static CharacterModel fromBundle(const std::string& name, const std::string& header_json, const std::string& section_bytes,
                                   const std::string& source);
};

}  // namespace mocha::nn
