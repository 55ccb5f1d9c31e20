// The generator's two ends on the body-part graph: the body-patch embedding (joints -> part
// tokens) and the De-STGCN output head (part tokens -> joints), each with its equivalent fast
// order and packed inference path.
#pragma once

#include <torch/torch.h>

#include "mocha/nn/generator_options.h"
#include "mocha/nn/graph.h"
#include "mocha/nn/packed.h"
#include "mocha/nn/stgcn.h"

namespace mocha::nn {

// Body-patch embedding: (B, T, J, 15) -> (B, N, C), before the positional embedding: 1x1 conv
// to C / patch channels, joint STGCN block, mean over each part's joints, average over `patch`
// frames, body STGCN block.
//
// Computed in an equivalent order (test: EmbeddingEqualsItsDirectFormulation): the part mean
// commutes with the joint block's temporal conv (one kernel shared by every joint; the mean's
// weights sum to 1, so the bias passes through), and the average of `patch` consecutive outputs
// of a kt-tap conv is one (kt + patch - 1)-tap conv of stride `patch`. The temporal conv then runs
// on 6 parts at T / patch outputs instead of J joints at T (the cpu frame: 103 M -> 12 M
// multiply-adds). In eval mode only: training runs the written order (its backward pass measured
// faster). freeze() keeps the fused kernel; train() drops it.
//
// With packed products (freeze(Products::Packed...)), inference runs channels-last (B, T, J, C)
// through them: the input 1x1 conv; the joint graph conv fused with the part mean (node mixing by
// A_k P first, on 6 parts instead of J joints, then one product over the K slices' channels);
// the fused temporal conv as one product over its im2col windows; the body block the same way.
// The same function (test: EmbeddingEqualsItsDirectFormulation), the biases carried through.
class PatchEmbeddingImpl : public torch::nn::Module {
 public:
  PatchEmbeddingImpl(const GeneratorOptions& o, const SkeletonMap& map);
  torch::Tensor forward(const torch::Tensor& x);
  // The layers in their written order (the reference's): the check on forward().
  torch::Tensor forwardDirect(const torch::Tensor& x);
  void freeze(Products products = Products::Packed);
  void train(bool on = true) override;
  // Whether forward(x) takes the packed path (frozen with packed products, weights unchanged
  // since, autograd not recording, a CPU float32 x).
  bool packedUsable(const torch::Tensor& x) const;
  torch::nn::Conv2d input{nullptr};
  StgcnBlock joint_block{nullptr}, body_block{nullptr};
  torch::Tensor pool;
  int patch;

 private:
  std::pair<torch::Tensor, torch::Tensor> fusedTemporal();  // (C, C, kt + patch - 1, 1), (C)
  torch::Tensor fused_w_, fused_b_;  // see freeze()
  // The packed inference path (see above); all empty without it (freeze() sets every piece or none).
  struct Packed {
    PackedLinear input, joint, temporal;
    torch::Tensor joint_mix;    // (6 K, J): row (part, slice), column joint: (A_k P)[joint, part]
    torch::Tensor bias;         // (6, C): the joint conv's bias through the part mean and the temporal conv, plus its own
    PackedBodyBlock body;
  };
  Packed pk_;
  torch::Tensor forwardPacked(const torch::Tensor& x);
};
TORCH_MODULE(PatchEmbedding);

// De-STGCN: (B, N, C) -> (B, T, J, 15): body STGCN block, each token copied to its `patch` frames
// and its part to its joints, joint STGCN block, LeakyReLU, 1x1 conv to 15 channels.
//
// The joint block's LeakyReLU and graph conv act on each frame alone and a token's frames are
// copies, so they run once per token and are copied after (the same function, 1 / patch of the
// work). newestFrame() computes only what the runtime reads (test: NewestFrameEqualsTheFullHead).
struct HeadOutput {
  torch::Tensor newest;  // (B, J, 15): frame T - 1
  torch::Tensor track;   // (B, T, 15): one joint over the whole window, or undefined
};
class OutputHeadImpl : public torch::nn::Module {
 public:
  OutputHeadImpl(const GeneratorOptions& o, const SkeletonMap& map);
  torch::Tensor forward(const torch::Tensor& z);
  torch::Tensor forwardDirect(const torch::Tensor& z);  // the written order: the check on forward()
  // The newest frame and, with track_joint >= 0, that joint over the window (the root motion's
  // hip speed). z: all N tokens, or without a track only the last newestFrameTokenTimes() token
  // times (the temporal convs' receptive field of frame T - 1; the reflection at the window's end
  // stays inside it).
  HeadOutput newestFrame(const torch::Tensor& z, int track_joint = -1);
  int newestFrameTokenTimes() const;
  // Packs the body block and the joint block's graph conv for newestFrame() (channels-last, see
  // PackedBodyBlock; the joint conv on the 6 parts before the unpooling copies them to the joints).
  void freeze(Products products);
  bool packedUsable(const torch::Tensor& z) const;  // not in training, packed, weights unchanged, CPU float32
  StgcnBlock body_block{nullptr}, joint_block{nullptr};
  torch::nn::Conv2d output{nullptr};
  torch::Tensor unpool;
  int patch, channels, window;

 private:
  PackedBodyBlock body_;  // with joint_: both packed or both empty
  PackedLinear joint_;     // the joint graph conv's 1x1 conv C -> K c0 (with its bias), on parts
  torch::Tensor joint_mix_;  // (J, 6 K): row joint w, column (part p, slice k): (U A_k)[p, w]
};
TORCH_MODULE(OutputHead);

}  // namespace mocha::nn
