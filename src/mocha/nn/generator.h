// The stage-1 generator (paper 4.1 and 4.3; reference spec 5): body-patch embedding (STGCN) +
// transformer encoder E_b, context mapping f, characterizer decoder D_c (AdaIN + context
// cross-attention + feed-forward) and the De-STGCN output head.
//
// Shapes (C channels, T frames, J joints, P = 6 parts, N = T / temporal_patch * 6 tokens):
//   X (B, T, J, 15) normalised -> embed (B, N, C) -> + pos_emb -> encoder z (B, N, C)
//   decoder(z_src, z_cha) (B, N, C) -> head -> Y~ (B, T, J, 15) normalised.
// Tokens are time-major: token = t * 6 + part.
//
// libtorch C++ frontend idiom: XOptions (settings with documented defaults) + XImpl + TORCH_MODULE.
#pragma once

#include <torch/torch.h>

#include "mocha/format/model_bundle.h"
#include "mocha/nn/body_patch.h"
#include "mocha/nn/generator_options.h"
#include "mocha/nn/transformer.h"

namespace mocha::nn {

class GeneratorImpl : public torch::nn::Module {
 public:
  GeneratorImpl(const GeneratorOptions& options, const SkeletonMap& map);
  // z = encoder(embedding(X) + pos_emb).
  torch::Tensor encode(const torch::Tensor& x);
  // The context feature f(z).
  torch::Tensor context(const torch::Tensor& z);
  // Characterizer decoder on encoded source and character features; keep > 0: only the last
  // `keep` tokens of the last layer are computed and returned.
  torch::Tensor decode(const torch::Tensor& z_src, const torch::Tensor& z_cha, int64_t keep = 0);
  torch::Tensor head(const torch::Tensor& z) { return output_head->forward(z); }
  // The runtime's output: frame T - 1 of head(decode(z_src, z_cha)) and, with track_joint >= 0,
  // that joint over the window, computing only what they need (without a track the last decoder
  // layer computes only the tokens the newest frame reads).
  HeadOutput newestFrame(const torch::Tensor& z_src, const torch::Tensor& z_cha, int track_joint = -1);
  // G(src, cha) = head(decode(encode(src), encode(cha))).
  torch::Tensor forward(const torch::Tensor& x_src, const torch::Tensor& x_cha);
  // Inference: eval mode, the constants of the equivalent orders precomputed (PatchEmbedding)
  // and the transformer's dense layers packed for `products` (used under no-grad/inference mode).
  void freeze(Products products = Products::Packed);

  GeneratorOptions options;
  PatchEmbedding embedding{nullptr};
  torch::Tensor pos_emb;
  torch::nn::ModuleList encoder{nullptr}, decoder{nullptr};
  ContextMap context_map{nullptr};
  OutputHead output_head{nullptr};
};
TORCH_MODULE(Generator);

// Whether a generator parameter (by its name in named_parameters()) is one the context matchers
// depend on: the body-patch embedding, the positional embedding, the encoder and the context
// mapping. A decoder fine-tune keeps these (stage-1 --freeze-encoder; `mocha model rebase`).
bool feedsTheMatchers(const std::string& parameter_name);

// Parameter counts per component (embedding, pos_emb, encoder, decoder, context, head, total).
struct ParameterCounts {
  long long embedding = 0, pos_emb = 0, encoder = 0, decoder = 0, context = 0, head = 0;
  long long total() const { return embedding + pos_emb + encoder + decoder + context + head; }
};
ParameterCounts countParameters(GeneratorImpl& g);

// The bundle's stage-1 generator with its weights, in eval mode; `what` names the bundle in errors.
Generator loadGenerator(const ModelBundle& bundle, const std::string& what);

}  // namespace mocha::nn
