// The generator's configuration (stored as JSON in model bundles and classifiers): the sizes of
// every layer, and the choices where the paper and the reference code differ. No libtorch here:
// the cost model, the CLI and the bundle tools read it without compiling torch.
#pragma once

#include <string>

namespace mocha::nn {

// Where the paper and the reference code differ (reference spec 13.2).
enum class ContextMapping {
  InstanceNorm,  // reference code: parameter-free instance normalisation over the tokens
  MlpInstanceNorm,  // paper: two linear layers (LeakyReLU 0.2 between) followed by that norm
};
const char* contextMappingName(ContextMapping m);

struct GeneratorOptions {
  int channels = 256;              // C
  int window = 60;                 // T (frames)
  int temporal_patch = 4;          // frames per token; T must be a multiple
  int heads = 4;
  int depth = 2;                   // encoder and decoder layers
  int encoder_dim_head = 128;      // reference: C / 2 (inner 512)
  int decoder_dim_head = 256;      // reference: C (inner 1024)
  int mlp_dim = 512;               // feed-forward width (reference: 2 C)
  double dropout = 0.1;            // attention weights, attention output, feed-forward
  ContextMapping context = ContextMapping::InstanceNorm;
  bool adain = true;               // false: the "without AdaIN" ablation
  int joint_kernel = 5;            // temporal kernel of the joint-level STGCN blocks
  int body_kernel = 3;             // temporal kernel of the body-level STGCN blocks

  // Named configurations: "paper" (the sizes above) and "cpu" (small enough to train stage 1
  // on a 2-core CPU in about two hours). Throws mocha::Error for other names.
  static GeneratorOptions preset(const std::string& name);
  int tokens() const { return window / temporal_patch * 6; }
  void validate() const;  // throws mocha::Error naming the bad setting
  // JSON (core/json.h; stored in model bundles and classifiers); fromJson also validates.
  std::string toJson() const;
  static GeneratorOptions fromJson(const std::string& text, const std::string& source);
};

}  // namespace mocha::nn
