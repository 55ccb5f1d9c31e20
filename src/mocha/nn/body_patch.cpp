#include "mocha/nn/body_patch.h"

#include "mocha/nn/cost.h"

namespace mocha::nn {

namespace F = torch::nn::functional;

PatchEmbeddingImpl::PatchEmbeddingImpl(const GeneratorOptions& o, const SkeletonMap& map) : patch(o.temporal_patch) {
  const int c0 = o.channels / o.temporal_patch;
  input = register_module("input", torch::nn::Conv2d(torch::nn::Conv2dOptions(15, c0, 1)));
  joint_block = register_module("joint_block", StgcnBlock(c0, o.channels, o.joint_kernel, jointGraph(map)));
  body_block = register_module("body_block", StgcnBlock(o.channels, o.channels, o.body_kernel, bodyGraph(map)));
  const auto P = poolMatrix(map);
  pool = register_buffer("pool", torch::from_blob(const_cast<float*>(P.data()), {map.joints(), kBodyParts}, torch::kFloat32).clone());
}

torch::Tensor PatchEmbeddingImpl::forwardDirect(const torch::Tensor& x) {
  auto y = x.permute({0, 3, 1, 2});  // (B, 15, T, J)
  y = joint_block->forward(pointwise(input, y));
  y = torch::einsum("nctv,vp->nctp", {y, pool});
  y = F::avg_pool2d(y, F::AvgPool2dFuncOptions({patch, 1}).stride({patch, 1}));
  y = body_block->forward(y);                   // (B, C, T/patch, 6)
  const auto B = y.size(0), C = y.size(1);
  return y.permute({0, 2, 3, 1}).reshape({B, -1, C});  // token = t * 6 + part
}

std::pair<torch::Tensor, torch::Tensor> PatchEmbeddingImpl::fusedTemporal() {
  // mean_{j < patch} sum_k w[k] x[patch t + j + k] = sum_m w'[m] x[patch t + m] with
  // w'[m] = mean_j w[m - j]: the kernel shifted by 0 .. patch - 1 taps and averaged.
  const auto& w = joint_block->tcn->weight;  // (C, C, kt, 1)
  torch::Tensor fused;
  for (int j = 0; j < patch; ++j) {
    auto shifted = F::pad(w, F::PadFuncOptions({0, 0, j, patch - 1 - j}));
    fused = fused.defined() ? fused + shifted : shifted;
  }
  // The part mean of the bias: b times each part's pooling weights' sum (1 for a mean).
  auto bias = joint_block->tcn->bias.view({1, -1, 1, 1}) * pool.sum(0).view({1, 1, 1, -1});
  return {fused / double(patch), bias};
}

void PatchEmbeddingImpl::freeze(Products products) {
  torch::NoGradGuard ng;
  eval();
  std::tie(fused_w_, fused_b_) = fusedTemporal();
  pk_ = Packed();
  if (products == Products::Libtorch || !packedProductsAvailable() || fused_w_.scalar_type() != torch::kFloat32 ||
      !fused_w_.device().is_cpu())
    return;
  const auto precision = productPrecision(products);
  const auto& jg = joint_block->gcn;
  const int64_t K = jg->slices, C = jg->out_channels, c0 = input->weight.size(0);
  const int64_t taps = fused_w_.size(2);
  pk_.input = PackedLinear(input->weight.reshape({c0, -1}), input->bias, Activation::None, precision, input->weight);
  // Joint graph conv then part mean: sum_k W_k x (A_k P), mixing first (channels (k, c)).
  const auto AP = torch::matmul(jg->A, pool);  // (K, J, 6)
  pk_.joint_mix = AP.permute({2, 0, 1}).reshape({kBodyParts * K, -1}).contiguous();
  pk_.joint = PackedLinear(jg->conv->weight.view({K, C, c0}).permute({1, 0, 2}).reshape({C, K * c0}), {}, Activation::None, precision,
                           jg->conv->weight);
  // The fused temporal conv over (channel, tap) windows; the joint conv's bias is constant in
  // time, so it comes out of the temporal conv times the kernel's sum over taps.
  pk_.temporal = PackedLinear(fused_w_.reshape({C, C * taps}), {}, Activation::None, precision, joint_block->tcn->weight);
  torch::Tensor bias = fused_b_.reshape({C, kBodyParts}).t();  // (6, C)
  if (jg->conv->bias.defined()) {
    const auto joint_bias = AP.sum(1).t().matmul(jg->conv->bias.view({K, C}));  // (6, C)
    bias = bias + joint_bias.matmul(fused_w_.sum({2, 3}).t());
  }
  pk_.bias = bias.contiguous();
  pk_.body.pack(*body_block, precision);
}

bool PatchEmbeddingImpl::packedUsable(const torch::Tensor& x) const {
  return pk_.input.usable(input->weight, x) && pk_.joint.current(joint_block->gcn->conv->weight) &&
         pk_.temporal.current(joint_block->tcn->weight) && pk_.body.current(*body_block);
}

torch::Tensor PatchEmbeddingImpl::forwardPacked(const torch::Tensor& x) {
  // Channels-last throughout: (B, T, nodes, channels); token = t * 6 + part at the end for free.
  const int64_t B = x.size(0), T = x.size(1), J = x.size(2), C = pk_.bias.size(1);
  auto y = leaky(pk_.input.run(x)).view({B * T, J, -1});                         // (B T, J, c0)
  y = pk_.joint.run(mixNodes(pk_.joint_mix, y).view({B * T * kBodyParts, -1})).view({B, T, kBodyParts, C});
  auto win = reflectPadTime(y, joint_block->pad(), 1).unfold(1, fused_w_.size(2), patch);  // (B, T', 6, C, taps)
  const int64_t Tp = win.size(1);
  y = pk_.temporal.run(win.reshape({B * Tp * kBodyParts, -1})).view({B, Tp, kBodyParts, C}) + pk_.bias;
  return pk_.body.run(y, body_block->pad()).view({B, Tp * kBodyParts, C});
}

void PatchEmbeddingImpl::train(bool on) {
  if (on) {
    fused_w_ = fused_b_ = torch::Tensor();
    pk_ = Packed();
  }
  torch::nn::Module::train(on);
}

torch::Tensor PatchEmbeddingImpl::forward(const torch::Tensor& x) {
  // Training keeps the written order: its backward pass measured 7 % faster at cpu size, batch 16.
  if (is_training()) return forwardDirect(x);
  if (packedUsable(x)) return forwardPacked(x);
  auto y = joint_block->spatial(pointwise(input, x.permute({0, 3, 1, 2})));  // (B, C, T, J)
  y = torch::matmul(y, pool);                                                 // part means (B, C, T, 6)
  const bool frozen = fused_w_.defined() && fused_w_.device() == x.device() && fused_w_.dtype() == x.dtype();
  auto [w, b] = frozen ? std::make_pair(fused_w_, fused_b_) : fusedTemporal();
  y = F::conv2d(reflectPadTime(y, joint_block->pad()), w, F::Conv2dFuncOptions().stride({patch, 1})) + b;
  y = body_block->forward(y);  // (B, C, T/patch, 6)
  const auto B = y.size(0), C = y.size(1);
  return y.permute({0, 2, 3, 1}).reshape({B, -1, C});  // token = t * 6 + part
}

OutputHeadImpl::OutputHeadImpl(const GeneratorOptions& o, const SkeletonMap& map)
    : patch(o.temporal_patch), channels(o.channels), window(o.window) {
  const int c0 = o.channels / o.temporal_patch;
  body_block = register_module("body_block", StgcnBlock(o.channels, o.channels, o.body_kernel, bodyGraph(map)));
  joint_block = register_module("joint_block", StgcnBlock(o.channels, c0, o.joint_kernel, jointGraph(map)));
  output = register_module("output", torch::nn::Conv2d(torch::nn::Conv2dOptions(c0, 15, 1)));
  const auto U = unpoolMatrix(map);
  unpool = register_buffer("unpool", torch::from_blob(const_cast<float*>(U.data()), {kBodyParts, map.joints()}, torch::kFloat32).clone());
}

torch::Tensor OutputHeadImpl::forwardDirect(const torch::Tensor& z) {
  const auto B = z.size(0);
  auto y = z.view({B, -1, kBodyParts, channels}).permute({0, 3, 1, 2});  // (B, C, T/patch, 6)
  y = body_block->forward(y);
  y = y.repeat_interleave(patch, 2);                                     // nearest, x patch in time
  y = torch::einsum("nctp,pv->nctv", {y, unpool});
  y = joint_block->forward(y);
  y = pointwise(output, leaky(y));
  return y.permute({0, 2, 3, 1});                                        // (B, T, J, 15)
}

torch::Tensor OutputHeadImpl::forward(const torch::Tensor& z) {
  const auto B = z.size(0);
  auto y = z.view({B, -1, kBodyParts, channels}).permute({0, 3, 1, 2});  // (B, C, T/patch, 6)
  y = torch::matmul(body_block->forward(y), unpool);                     // (B, C, T/patch, J)
  y = joint_block->spatial(y).repeat_interleave(patch, 2);               // per token, then x patch in time
  y = pointwise(output, leaky(joint_block->temporal(y)));
  return y.permute({0, 2, 3, 1});                                        // (B, T, J, 15)
}

void OutputHeadImpl::freeze(Products products) {
  torch::NoGradGuard ng;
  body_ = PackedBodyBlock();
  joint_ = PackedLinear();
  const auto& g = joint_block->gcn;
  if (products == Products::Libtorch || !packedProductsAvailable() || g->conv->weight.scalar_type() != torch::kFloat32 ||
      !g->conv->weight.device().is_cpu())
    return;
  // The shortcut needs the unpooling to copy (one 1 per joint), as unpoolMatrix() makes it.
  if (!torch::equal(unpool.sum(0), torch::ones({unpool.size(1)}, unpool.options())) ||
      !torch::equal(unpool * unpool, unpool))
    return;
  const auto precision = productPrecision(products);
  body_.pack(*body_block, precision);
  joint_ = PackedLinear(g->conv->weight.reshape({g->conv->weight.size(0), -1}), g->conv->bias, Activation::None, precision,
                        g->conv->weight);
  const auto UA = torch::matmul(unpool, g->A);  // (K, 6, J)
  joint_mix_ = UA.permute({2, 1, 0}).reshape({UA.size(2), -1}).contiguous();
}

bool OutputHeadImpl::packedUsable(const torch::Tensor& z) const {
  return !is_training() && z.scalar_type() == torch::kFloat32 && z.device().is_cpu() && body_.current(*body_block) &&
         joint_.current(joint_block->gcn->conv->weight) && !(torch::GradMode::is_enabled() && joint_block->gcn->conv->weight.requires_grad());
}

int OutputHeadImpl::newestFrameTokenTimes() const {
  return std::min(window / patch, jointTokenTimes(window, patch, joint_block->pad()) + body_block->pad());
}

HeadOutput OutputHeadImpl::newestFrame(const torch::Tensor& z, int track_joint) {
  const auto B = z.size(0);
  const int64_t Lz = z.size(1) / kBodyParts, pj = joint_block->pad();
  const int64_t Lj = std::min<int64_t>(Lz, jointTokenTimes(window, patch, int(pj)));
  // With the last tokens only, the body block's outputs at the last Lj times are exact (the
  // reflection at the end maps inside the tokens given); the earlier ones are not read.
  torch::Tensor y;
  if (packedUsable(z)) {
    // Channels-last; the unpooling copies each part to its joints (a 0/1 matrix), so the LeakyReLU
    // and the 1x1 conv run on the 6 parts and the copy is folded into the node mixing.
    auto h = joint_.run(leaky(body_.run(z.reshape({B, Lz, kBodyParts, channels}), body_block->pad())));  // (B, Lz, 6, K c0)
    const int64_t J = joint_mix_.size(0);
    h = mixNodes(joint_mix_, h.view({B * Lz, joint_mix_.size(1), -1}));  // (B Lz, J, c0)
    y = h.view({B, Lz, J, -1}).permute({0, 3, 1, 2});                          // (B, c0, Lz, J)
  } else {
    y = z.view({B, Lz, kBodyParts, channels}).permute({0, 3, 1, 2});          // (B, C, Lz, 6)
    y = joint_block->spatial(torch::matmul(body_block->forward(y), unpool));  // (B, c0, Lz, J)
  }
  HeadOutput out;
  auto last = y.narrow(2, Lz - Lj, Lj).repeat_interleave(patch, 2);
  last = joint_block->temporal(last.narrow(2, last.size(2) - (pj + 1), pj + 1)).narrow(2, pj, 1);  // (B, c0, 1, J)
  out.newest = pointwise(output, leaky(last)).select(2, 0).transpose(1, 2);                        // (B, J, 15)
  if (track_joint >= 0) {
    auto t = joint_block->temporal(y.narrow(3, track_joint, 1).repeat_interleave(patch, 2));  // (B, c0, T, 1)
    out.track = pointwise(output, leaky(t)).select(3, 0).transpose(1, 2);                   // (B, T, 15)
  }
  return out;
}

}  // namespace mocha::nn
