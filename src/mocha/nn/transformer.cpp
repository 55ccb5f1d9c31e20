#include "mocha/nn/transformer.h"

#include <ATen/autocast_mode.h>

namespace mocha::nn {

namespace F = torch::nn::functional;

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

}  // namespace mocha::nn
