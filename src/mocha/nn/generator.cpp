#include "mocha/nn/generator.h"

#include <ATen/autocast_mode.h>

#include <algorithm>

#include "mocha/core/error.h"
#include "mocha/core/json.h"

namespace mocha::nn {

namespace F = torch::nn::functional;

const char* contextMappingName(ContextMapping m) { return m == ContextMapping::InstanceNorm ? "instance-norm" : "mlp-instance-norm"; }

GeneratorOptions GeneratorOptions::preset(const std::string& name) {
  GeneratorOptions o;
  if (name == "paper") return o;
  if (name == "cpu") {
    o.channels = 128;
    o.encoder_dim_head = 64;
    o.decoder_dim_head = 128;
    o.mlp_dim = 256;
    return o;
  }
  fail("unknown model configuration '" + name + "' (expected 'paper' or 'cpu')");
}

void GeneratorOptions::validate() const {
  auto need = [](bool ok, const std::string& what) {
    if (!ok) fail("model configuration: " + what);
  };
  need(channels >= 8 && channels % temporal_patch == 0, "channels must be >= 8 and a multiple of temporal_patch");
  need(temporal_patch >= 1 && window % temporal_patch == 0, "window must be a multiple of temporal_patch");
  need(window / temporal_patch >= 2, "window must hold at least two temporal patches");
  need(heads >= 1 && depth >= 1 && encoder_dim_head >= 1 && decoder_dim_head >= 1 && mlp_dim >= 1, "sizes must be positive");
  need(dropout >= 0 && dropout < 1, "dropout must be in [0, 1)");
  need(joint_kernel % 2 == 1 && body_kernel % 2 == 1, "temporal kernels must be odd");
  // Reflection padding needs fewer padded frames than the sequence has.
  need(joint_kernel / 2 < window && body_kernel / 2 < window / temporal_patch, "a temporal kernel must be shorter than twice what it pads (window frames, window / temporal_patch tokens)");
}

torch::Tensor tokenInstanceNorm(const torch::Tensor& x_in, double eps) {
  // Under training's bfloat16 autocast the statistics are float32. The variance is kept off zero:
  // a channel whose tokens all agree (to bfloat16's 8 bits under autocast; exactly, in float32,
  // for a channel a ReLU zeroed at every token) has none, and the square root's gradient there is
  // infinite, so the step's gradient is NaN (autocast: within 40 steps; float32: step 12,744 of
  // the 30 fps recipe, found by --detect-anomaly-from). The output is the reference's: such a
  // channel is zero either way, and others' variances are far above the floor.
  const bool autocast = at::autocast::is_cpu_enabled() || at::autocast::is_enabled();
  const torch::Tensor x = autocast ? x_in.to(torch::kFloat32) : x_in;
  // Two passes (mean, then the centred squares): the same statistics as torch::std_mean, which
  // reduces a non-last axis 6x slower on one thread (measured on (1, 90, 128)).
  auto d = x - x.mean({1}, /*keepdim=*/true);
  auto var = d.square().sum({1}, /*keepdim=*/true) / double(x.size(1) - 1);
  var = var.clamp_min(1e-12);
  return d / (var.sqrt() + eps);
}

namespace {
// A 1x1 convolution as one 2-D matrix product (Cout x Cin) x (Cin x B T V): the same function as
// Conv2d with a 1x1 kernel without libtorch's generic convolution path, and without
// torch::matmul's batched path for a (1, Cin, T V) batch (measured 5.6x slower than mm for
// (384 x 32) x (32 x 1440) on one thread). For B = 1 the transposes are views, no copies.
torch::Tensor pointwise(const torch::Tensor& weight, const torch::Tensor& bias, const torch::Tensor& x) {
  const auto B = x.size(0), Cin = x.size(1), Cout = weight.size(0);
  const auto cols = x.numel() / (B * Cin);
  auto w = weight.reshape({Cout, Cin});
  auto xs = x.reshape({B, Cin, cols}).transpose(0, 1).reshape({Cin, B * cols});
  auto y = bias.defined() ? torch::addmm(bias.view({Cout, 1}), w, xs) : torch::mm(w, xs);
  auto shape = x.sizes().vec();
  shape[1] = Cout;
  return y.view({Cout, B, cols}).transpose(0, 1).reshape(shape);
}
torch::Tensor pointwise(const torch::nn::Conv2d& conv, const torch::Tensor& x) { return pointwise(conv->weight, conv->bias, x); }

torch::Tensor leaky(const torch::Tensor& x) { return F::leaky_relu(x, F::LeakyReLUFuncOptions().negative_slope(0.2)); }

torch::Tensor graphTensor(const GraphSlices& g) {
  return torch::from_blob(const_cast<float*>(g.A.data()), {g.slices, g.nodes, g.nodes}, torch::kFloat32).clone();
}
}  // namespace

SpatialConvImpl::SpatialConvImpl(int in, int out, const GraphSlices& graph) : out_channels(out), slices(graph.slices) {
  conv = register_module("conv", torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out * graph.slices, 1)));
  A = register_buffer("A", graphTensor(graph));
}

torch::Tensor SpatialConvImpl::forward(const torch::Tensor& x) {
  const auto B = x.size(0), Cin = x.size(1), T = x.size(2), V = x.size(3);
  const int64_t K = slices, Cout = out_channels;
  if (Cin < Cout) {
    // Mix over the nodes first, on the narrower input: sum_k W_k (x A_k) + sum_k b_k colsum(A_k),
    // the same function with Cin instead of Cout channels in the node products (the embedding's
    // joint block: 32 instead of 128) and one (Cout x K Cin) x (K Cin x T V) product.
    auto mixed = torch::matmul(x.reshape({B * Cin * T, V}), A.permute({1, 0, 2}).reshape({V, K * V}));  // [(b,c,t), (k,w)]
    mixed = mixed.view({B, Cin, T, K, V}).permute({0, 3, 1, 2, 4}).reshape({B, K * Cin, T, V});
    auto w = conv->weight.view({K, Cout, Cin}).permute({1, 0, 2}).reshape({Cout, K * Cin});
    auto y = pointwise(w, torch::Tensor(), mixed);
    if (conv->bias.defined()) y = y + (conv->bias.view({K, Cout, 1}) * A.sum(1).view({K, 1, V})).sum(0).view({1, Cout, 1, V});
    return y;
  }
  auto y = pointwise(conv, x).view({B, K, Cout, T, V});
  // sum_k y[:, k] A[k] ("nkctv,kvw->nctw"), as one small matrix product per slice: each y[:, k]
  // is contiguous, so these are (B C T) x V x V products without copies (einsum permutes).
  auto out = torch::matmul(y.select(1, 0), A[0]);
  for (int64_t k = 1; k < K; ++k) out.add_(torch::matmul(y.select(1, k), A[k]));
  return out;
}

StgcnBlockImpl::StgcnBlockImpl(int in, int out, int kt, const GraphSlices& graph) {
  gcn = register_module("gcn", SpatialConv(in, out, graph));
  tcn = register_module("tcn", torch::nn::Conv2d(torch::nn::Conv2dOptions(out, out, {kt, 1})
                                                     .padding(torch::IntArrayRef{(kt - 1) / 2, 0})
                                                     .padding_mode(torch::kReflect)));
}

torch::Tensor reflectPadTime(const torch::Tensor& x, int p, int64_t dim) {
  // [x_p .. x_1, x_0 .. x_{T-1}, x_{T-2} .. x_{T-1-p}] along `dim`, as padding_mode reflect; one
  // concatenation of slices (libtorch's reflection_pad2d measured 10x slower on (1, 128, 60, 24)).
  const int64_t T = x.size(dim);
  if (p <= 0) return x;
  if (p >= T) fail("reflection padding of " + std::to_string(p) + " frames needs more than " + std::to_string(T) + " frames");
  std::vector<torch::Tensor> parts;
  for (int i = p; i >= 1; --i) parts.push_back(x.narrow(dim, i, 1));
  parts.push_back(x);
  for (int i = 1; i <= p; ++i) parts.push_back(x.narrow(dim, T - 1 - i, 1));
  return torch::cat(parts, dim);
}

torch::Tensor StgcnBlockImpl::spatial(const torch::Tensor& x) { return gcn->forward(leaky(x)); }

torch::Tensor StgcnBlockImpl::temporal(const torch::Tensor& y) {
  // The temporal conv's reflect padding, done here; the conv itself then pads nothing.
  return F::conv2d(reflectPadTime(y, pad()), tcn->weight, F::Conv2dFuncOptions().bias(tcn->bias));
}

torch::Tensor StgcnBlockImpl::forward(const torch::Tensor& x) { return temporal(spatial(x)); }

AttentionImpl::AttentionImpl(int dim, int heads_, int dim_head_, double dropout_)
    : heads(heads_), dim_head(dim_head_), dropout(dropout_) {
  const int inner = heads * dim_head;
  to_q = register_module("to_q", torch::nn::Linear(torch::nn::LinearOptions(dim, inner).bias(false)));
  to_k = register_module("to_k", torch::nn::Linear(torch::nn::LinearOptions(dim, inner).bias(false)));
  to_v = register_module("to_v", torch::nn::Linear(torch::nn::LinearOptions(dim, inner).bias(false)));
  to_out = register_module("to_out", torch::nn::Linear(inner, dim));
}

torch::Tensor AttentionImpl::forward(const torch::Tensor& q_in, const torch::Tensor& k_in, const torch::Tensor& v_in) {
  const auto B = q_in.size(0), N = q_in.size(1), M = k_in.size(1);
  const double scale = 1.0 / std::sqrt(double(dim_head));
  auto qp = runLinear(to_q, q_, q_in), kp = runLinear(to_k, k_, k_in), vp = runLinear(to_v, v_, v_in);
  if (!is_training() && packedAttentionUsable(qp, kp, vp)) return runLinear(to_out, out_, nn::attention(qp, kp, vp, heads, scale));
  // Packed projections may return bfloat16 (ProductOutput::ProductFormat): back to the module's dtype.
  const auto type = to_q->weight.scalar_type();
  qp = qp.to(type), kp = kp.to(type), vp = vp.to(type);
  auto q = qp.view({B, N, heads, dim_head}).transpose(1, 2);
  auto k = kp.view({B, M, heads, dim_head}).transpose(1, 2);
  auto v = vp.view({B, M, heads, dim_head}).transpose(1, 2);
  auto attn = torch::softmax(torch::matmul(q, k.transpose(-1, -2)) * scale, -1);
  attn = F::dropout(attn, F::DropoutFuncOptions().p(dropout).training(is_training()));
  auto out = torch::matmul(attn, v).transpose(1, 2).reshape({B, N, heads * dim_head});
  return F::dropout(runLinear(to_out, out_, out), F::DropoutFuncOptions().p(dropout).training(is_training()));
}

void AttentionImpl::pack(Products p) {
  // q, k and v only feed the attention's products: kept in the products' format.
  q_ = packLinear(to_q, Activation::None, p, ProductOutput::ProductFormat);
  k_ = packLinear(to_k, Activation::None, p, ProductOutput::ProductFormat);
  v_ = packLinear(to_v, Activation::None, p, ProductOutput::ProductFormat);
  out_ = packLinear(to_out, Activation::None, p);
}

FeedForwardImpl::FeedForwardImpl(int dim, int hidden, double dropout_) : dropout(dropout_) {
  fc1 = register_module("fc1", torch::nn::Linear(dim, hidden));
  fc2 = register_module("fc2", torch::nn::Linear(hidden, dim));
}

torch::Tensor FeedForwardImpl::forward(const torch::Tensor& x) {
  auto y = F::dropout(runLinear(fc1, fc1_, x, Activation::Gelu), F::DropoutFuncOptions().p(dropout).training(is_training()));
  return F::dropout(runLinear(fc2, fc2_, y), F::DropoutFuncOptions().p(dropout).training(is_training()));
}

void FeedForwardImpl::pack(Products p) {
  fc1_ = packLinear(fc1, Activation::Gelu, p);
  fc2_ = packLinear(fc2, Activation::None, p);
}

ContextMapImpl::ContextMapImpl(int dim, ContextMapping k) : kind(k) {
  if (kind == ContextMapping::MlpInstanceNorm) {
    fc1 = register_module("fc1", torch::nn::Linear(dim, dim));
    fc2 = register_module("fc2", torch::nn::Linear(dim, dim));
  }
}

torch::Tensor ContextMapImpl::forward(const torch::Tensor& z) {
  if (kind == ContextMapping::InstanceNorm) return tokenInstanceNorm(z);
  auto h = F::leaky_relu(runLinear(fc1, fc1_, z), F::LeakyReLUFuncOptions().negative_slope(0.2));
  return tokenInstanceNorm(runLinear(fc2, fc2_, h));
}

void ContextMapImpl::pack(Products p) {
  fc1_ = packLinear(fc1, Activation::None, p);
  fc2_ = packLinear(fc2, Activation::None, p);
}

AdaInImpl::AdaInImpl(int dim) {
  fc1 = register_module("fc1", torch::nn::Linear(dim, 2 * dim));
  fc2 = register_module("fc2", torch::nn::Linear(2 * dim, 2 * dim));
}

torch::Tensor AdaInImpl::forward(const torch::Tensor& x, const torch::Tensor& s) {
  auto g = s.mean({1});  // (B, C)
  auto gb = runLinear(fc2, fc2_, F::leaky_relu(runLinear(fc1, fc1_, g), F::LeakyReLUFuncOptions().negative_slope(0.2)));
  auto parts = gb.chunk(2, -1);
  return (1 + parts[0].unsqueeze(1)) * tokenInstanceNorm(x) + parts[1].unsqueeze(1);
}

void AdaInImpl::pack(Products p) {
  fc1_ = packLinear(fc1, Activation::None, p);
  fc2_ = packLinear(fc2, Activation::None, p);
}

EncoderLayerImpl::EncoderLayerImpl(const GeneratorOptions& o) {
  attn = register_module("attn", Attention(o.channels, o.heads, o.encoder_dim_head, o.dropout));
  ff = register_module("ff", FeedForward(o.channels, o.mlp_dim, o.dropout));
}

torch::Tensor EncoderLayerImpl::forward(const torch::Tensor& x) {
  // Plain self-attention: the encoder's query and key inputs are not normalised (only the
  // decoder's cross-attention applies the context mapping; checked against the parity vectors).
  auto y = attn->forward(x, x, x) + x;
  return ff->forward(y) + y;
}

DecoderLayerImpl::DecoderLayerImpl(const GeneratorOptions& o) {
  if (o.adain) adain = register_module("adain", AdaIn(o.channels));
  attn = register_module("attn", Attention(o.channels, o.heads, o.decoder_dim_head, o.dropout));
  ff = register_module("ff", FeedForward(o.channels, o.mlp_dim, o.dropout));
}

torch::Tensor DecoderLayerImpl::forward(const torch::Tensor& x, const torch::Tensor& s, const torch::Tensor& f_s, ContextMap& f,
                                        int64_t keep) {
  // AdaIN (no residual); without it (ablation) the tokens are only normalised.
  auto y = adain ? adain->forward(x, s) : tokenInstanceNorm(x);
  // Cross-attention with the context mapping: Q = W_q f(y), K = W_k f(s), V = W_v s.
  auto q = f->forward(y);  // over all tokens (its normalisation's statistics)
  if (keep > 0 && keep < y.size(1)) {
    q = q.narrow(1, q.size(1) - keep, keep);
    y = y.narrow(1, y.size(1) - keep, keep);
  }
  y = attn->forward(q, f_s, s) + y;
  return ff->forward(y) + y;
}

void PackedBodyBlock::pack(StgcnBlockImpl& block, ProductPrecision precision) {
  const auto& g = block.gcn;
  const int64_t K = g->slices, C = g->out_channels, Cin = g->conv->weight.size(1), V = g->A.size(1);
  mix = g->A.permute({2, 0, 1}).reshape({V * K, V}).contiguous();
  gcn = PackedLinear(g->conv->weight.view({K, C, Cin}).permute({1, 0, 2}).reshape({C, K * Cin}), {}, Activation::None, precision,
                     g->conv->weight);
  bias = g->conv->bias.defined() ? g->A.sum(1).t().matmul(g->conv->bias.view({K, C})).contiguous() : torch::zeros({V, C});
  tcn = PackedLinear(block.tcn->weight.reshape({C, -1}), block.tcn->bias, Activation::None, precision, block.tcn->weight);
}

bool PackedBodyBlock::current(const StgcnBlockImpl& block) const {
  return gcn.current(block.gcn->conv->weight) && tcn.current(block.tcn->weight);
}

torch::Tensor PackedBodyBlock::run(const torch::Tensor& y, int pad) const {
  const int64_t B = y.size(0), L = y.size(1), V = y.size(2), C = bias.size(1);
  auto h = gcn.run(mixNodes(mix, leaky(y).reshape({B * L, V, -1})).view({B * L * V, -1})).view({B, L, V, C}) + bias;
  auto win = reflectPadTime(h, pad, 1).unfold(1, 2 * pad + 1, 1);  // (B, L, V, C, kt)
  return tcn.run(win.reshape({B * L * V, -1})).view({B, L, V, C});
}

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

namespace {
// Token times whose frames the joint block's temporal conv reads for frame T - 1.
int jointTokenTimes(int window, int patch, int joint_pad) { return window / patch - (window - 1 - joint_pad) / patch; }
}  // namespace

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

GeneratorImpl::GeneratorImpl(const GeneratorOptions& o, const SkeletonMap& map) : options(o) {
  o.validate();
  embedding = register_module("embedding", PatchEmbedding(o, map));
  pos_emb = register_parameter("pos_emb", torch::randn({1, o.tokens(), o.channels}));
  encoder = register_module("encoder", torch::nn::ModuleList());
  decoder = register_module("decoder", torch::nn::ModuleList());
  for (int i = 0; i < o.depth; ++i) {
    encoder->push_back(EncoderLayer(o));
    decoder->push_back(DecoderLayer(o));
  }
  context_map = register_module("context_map", ContextMap(o.channels, o.context));
  output_head = register_module("output_head", OutputHead(o, map));
}

torch::Tensor GeneratorImpl::encode(const torch::Tensor& x) {
  auto z = embedding->forward(x) + pos_emb;
  for (const auto& layer : *encoder) z = layer->as<EncoderLayer>()->forward(z);
  return z;
}

torch::Tensor GeneratorImpl::context(const torch::Tensor& z) { return context_map->forward(z); }

torch::Tensor GeneratorImpl::decode(const torch::Tensor& z_src, const torch::Tensor& z_cha, int64_t keep) {
  auto f_cha = context_map->forward(z_cha);
  auto x = z_src;
  for (size_t i = 0; i < decoder->size(); ++i)
    x = decoder[i]->as<DecoderLayer>()->forward(x, z_cha, f_cha, context_map, i + 1 == decoder->size() ? keep : 0);
  return x;
}

HeadOutput GeneratorImpl::newestFrame(const torch::Tensor& z_src, const torch::Tensor& z_cha, int track_joint) {
  const int64_t keep = track_joint >= 0 ? 0 : int64_t(output_head->newestFrameTokenTimes()) * kBodyParts;
  return output_head->newestFrame(decode(z_src, z_cha, keep), track_joint);
}

void GeneratorImpl::freeze(Products products) {
  eval();
  embedding->freeze(products);
  output_head->freeze(products);
  for (size_t i = 0; i < encoder->size(); ++i) {
    auto layer = encoder[i]->as<EncoderLayer>();
    layer->attn->pack(products);
    layer->ff->pack(products);
  }
  for (size_t i = 0; i < decoder->size(); ++i) {
    auto layer = decoder[i]->as<DecoderLayer>();
    if (layer->adain) layer->adain->pack(products);
    layer->attn->pack(products);
    layer->ff->pack(products);
  }
  context_map->pack(products);
}

torch::Tensor GeneratorImpl::forward(const torch::Tensor& x_src, const torch::Tensor& x_cha) {
  return head(decode(encode(x_src), encode(x_cha)));
}

long long countParameters(torch::nn::Module& m) {
  long long n = 0;
  for (const auto& p : m.parameters()) n += p.numel();
  return n;
}

ParameterCounts countParameters(GeneratorImpl& g) {
  ParameterCounts c;
  c.embedding = countParameters(*g.embedding);
  c.pos_emb = g.pos_emb.numel();
  c.encoder = countParameters(*g.encoder);
  c.decoder = countParameters(*g.decoder);
  c.context = countParameters(*g.context_map);
  c.head = countParameters(*g.output_head);
  return c;
}

}  // namespace mocha::nn

namespace mocha::nn {

namespace {
struct CostTerms {
  long long T, C, c0, P, Tp, N, Kj, Kb, ie, id;
  explicit CostTerms(const GeneratorOptions& o)
      : T(o.window), C(o.channels), c0(o.channels / o.temporal_patch), P(kBodyParts), Tp(o.window / o.temporal_patch),
        N(o.tokens()), Kj(3), Kb(2), ie(o.heads * o.encoder_dim_head), id(o.heads * o.decoder_dim_head) {}
};
// Graph conv on t frames of v nodes: 1x1 conv to K * Cout, node mixing on the narrower side.
long long spatialCost(long long t, long long v, long long cin, long long cout, long long k) {
  return t * v * cin * cout * k + k * std::min(cin, cout) * t * v * v;
}
long long stgcnCost(long long t, long long v, long long cin, long long cout, long long k, long long kt) {
  return spatialCost(t, v, cin, cout, k) + t * v * cout * cout * kt;
}
long long encoderCost(const GeneratorOptions& o, const CostTerms& c) {
  return o.depth * (3 * c.N * c.C * c.ie + 2 * c.N * c.N * c.ie + c.N * c.ie * c.C + 2 * c.N * c.C * o.mlp_dim);
}
long long contextCost(const GeneratorOptions& o, const CostTerms& c) {
  return o.context == ContextMapping::MlpInstanceNorm ? o.depth * 2 * c.N * c.C * c.C + 2 * c.N * c.C * c.C : 0;
}
// One decoder layer whose output keeps `q` of the N tokens.
long long decoderLayerCost(const GeneratorOptions& o, const CostTerms& c, long long q) {
  return (o.adain ? c.C * 2 * c.C + 4 * c.C * c.C : 0) + q * c.C * c.id + 2 * c.N * c.C * c.id + 2 * q * c.N * c.id + q * c.id * c.C +
         2 * q * c.C * o.mlp_dim;
}
}  // namespace

FrameCost runtimeFrameCost(const GeneratorOptions& o, int J) {
  const CostTerms c(o);
  FrameCost f;
  f.embedding = c.T * J * 15 * c.c0 + stgcnCost(c.T, J, c.c0, c.C, c.Kj, o.joint_kernel) + c.C * c.T * J * c.P +
                stgcnCost(c.Tp, c.P, c.C, c.C, c.Kb, o.body_kernel);
  f.encoder = encoderCost(o, c);
  f.context = contextCost(o, c);
  f.decoder = o.depth * decoderLayerCost(o, c, c.N);
  f.head = stgcnCost(c.Tp, c.P, c.C, c.C, c.Kb, o.body_kernel) + c.C * c.T * c.P * J + stgcnCost(c.T, J, c.C, c.c0, c.Kj, o.joint_kernel) +
           c.T * J * c.c0 * 15;
  return f;
}

FrameCost computedFrameCost(const GeneratorOptions& o, int J, bool root_track) {
  const CostTerms c(o);
  const long long pj = (o.joint_kernel - 1) / 2, pb = (o.body_kernel - 1) / 2;
  const long long Lj = std::min<long long>(c.Tp, jointTokenTimes(o.window, o.temporal_patch, int(pj)));
  const long long Lz = root_track ? c.Tp : std::min(c.Tp, Lj + pb);  // token times through the head
  FrameCost f;
  f.embedding = c.T * J * 15 * c.c0 + spatialCost(c.T, J, c.c0, c.C, c.Kj) + c.C * c.T * J * c.P +
                c.Tp * c.P * c.C * c.C * (o.joint_kernel + o.temporal_patch - 1) + stgcnCost(c.Tp, c.P, c.C, c.C, c.Kb, o.body_kernel);
  f.encoder = encoderCost(o, c);
  f.context = contextCost(o, c);
  f.decoder = (o.depth - 1) * decoderLayerCost(o, c, c.N) + decoderLayerCost(o, c, Lz * c.P);
  const long long tracked = root_track ? c.T : 0;  // frames of the tracked joint
  f.head = stgcnCost(Lz, c.P, c.C, c.C, c.Kb, o.body_kernel) + c.C * Lz * c.P * J + spatialCost(Lz, J, c.C, c.c0, c.Kj) +
           ((pj + 1) * J + tracked) * c.c0 * c.c0 * o.joint_kernel + (J + tracked) * c.c0 * 15;
  return f;
}

}  // namespace mocha::nn

#include <nlohmann/json.hpp>
#include <sstream>

namespace mocha::nn {

std::string GeneratorOptions::toJson() const {
  const nlohmann::json j = {{"channels", channels},
                            {"window", window},
                            {"temporal_patch", temporal_patch},
                            {"heads", heads},
                            {"depth", depth},
                            {"encoder_dim_head", encoder_dim_head},
                            {"decoder_dim_head", decoder_dim_head},
                            {"mlp_dim", mlp_dim},
                            {"dropout", dropout},
                            {"context", contextMappingName(context)},
                            {"adain", adain},
                            {"joint_kernel", joint_kernel},
                            {"body_kernel", body_kernel}};
  return j.dump();
}

GeneratorOptions GeneratorOptions::fromJson(const std::string& text, const std::string& source) {
  const nlohmann::json j = parseJson(text, source);
  GeneratorOptions o = readJsonFields(source, "generator configuration", [&] {
    GeneratorOptions o;
    o.channels = j.at("channels");
    o.window = j.at("window");
    o.temporal_patch = j.at("temporal_patch");
    o.heads = j.at("heads");
    o.depth = j.at("depth");
    o.encoder_dim_head = j.at("encoder_dim_head");
    o.decoder_dim_head = j.at("decoder_dim_head");
    o.mlp_dim = j.at("mlp_dim");
    o.dropout = j.at("dropout");
    const std::string c = j.at("context");
    if (c == "instance-norm") o.context = ContextMapping::InstanceNorm;
    else if (c == "mlp-instance-norm") o.context = ContextMapping::MlpInstanceNorm;
    else fail(source + ": unknown context mapping '" + c + "'");
    o.adain = j.at("adain");
    o.joint_kernel = j.at("joint_kernel");
    o.body_kernel = j.at("body_kernel");
    return o;
  });
  o.validate();
  return o;
}

torch::Tensor jointStats(const std::vector<float>& v, int joints) {
  if (v.size() != size_t(joints) * 15) fail("statistics: " + std::to_string(v.size()) + " values for " + std::to_string(joints) + " joints");
  return torch::from_blob(const_cast<float*>(v.data()), {joints, 15}, torch::kFloat32).clone();
}

std::string moduleToBytes(torch::nn::Module& m) {
  torch::serialize::OutputArchive ar;
  m.save(ar);
  std::ostringstream out;
  ar.save_to(out);
  return out.str();
}

void loadModuleChecked(torch::nn::Module& m, torch::serialize::InputArchive& archive, const std::string& what) {
  std::vector<std::pair<std::string, std::vector<int64_t>>> shapes;
  for (const auto& p : m.named_parameters(true)) shapes.emplace_back(p.key(), p.value().sizes().vec());
  for (const auto& b : m.named_buffers(true)) shapes.emplace_back(b.key(), b.value().sizes().vec());
  try {
    m.load(archive);
  } catch (const c10::Error& e) {
    fail(what + ": weights do not fit the network (" + std::string(e.what_without_backtrace()).substr(0, 300) + ")");
  }
  auto params = m.named_parameters(true);
  auto buffers = m.named_buffers(true);
  for (const auto& [name, shape] : shapes) {
    const torch::Tensor* t = params.find(name);
    if (!t) t = buffers.find(name);
    if (!t || t->sizes().vec() != shape)
      fail(what + ": weights do not fit the network (tensor '" + name + "' has another shape: different configuration or skeleton?)");
  }
}

void moduleFromBytes(torch::nn::Module& m, const std::string& bytes, const std::string& what) {
  torch::serialize::InputArchive ar;
  try {
    std::istringstream in(bytes);
    ar.load_from(in);
  } catch (const c10::Error& e) {
    fail(what + ": unreadable weights (" + std::string(e.what_without_backtrace()).substr(0, 300) + ")");
  }
  loadModuleChecked(m, ar, what);
}

Generator loadGenerator(const ModelBundle& b, const std::string& what) {
  Generator g(GeneratorOptions::fromJson(b.generator_json, what), b.skeletonMap());
  auto it = b.sections.find("generator");
  if (it == b.sections.end()) fail(what + ": no generator weights");
  moduleFromBytes(*g, it->second, what + " (generator)");
  g->freeze();
  return g;
}

}  // namespace mocha::nn
