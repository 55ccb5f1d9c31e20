#include "mocha/nn/ncm.h"

#include <cmath>
#include <nlohmann/json.hpp>

#include "mocha/core/error.h"
#include "mocha/core/json.h"
#include "mocha/nn/generator_options.h"

namespace mocha::nn {

namespace F = torch::nn::functional;
using torch::indexing::Slice;

NcmOptions NcmOptions::forGenerator(const GeneratorOptions& g) {
  NcmOptions o;
  o.channels = g.channels;
  o.tokens = g.tokens();
  o.feedforward = 2 * g.channels;
  return o;
}

void NcmOptions::validate() const {
  auto need = [](bool ok, const std::string& what) {
    if (!ok) fail("context matcher configuration: " + what);
  };
  need(channels >= 2 && heads >= 1 && channels % heads == 0, "channels must be a positive multiple of heads");
  need(channels % 2 == 0, "channels must be even (sinusoidal encoding)");
  need(tokens >= 1 && depth >= 1 && feedforward >= 1, "sizes must be positive");
  need(dropout >= 0 && dropout < 1, "dropout must be in [0, 1)");
}

std::string NcmOptions::toJson() const {
  const nlohmann::json j = {{"channels", channels},       {"tokens", tokens}, {"heads", heads},
                            {"feedforward", feedforward}, {"depth", depth},   {"dropout", dropout},
                            {"prior", prior},             {"autoregressive", autoregressive}};
  return j.dump();
}

NcmOptions NcmOptions::fromJson(const std::string& text, const std::string& source) {
  const nlohmann::json j = parseJson(text, source);
  NcmOptions o = readJsonFields(source, "context matcher configuration", [&] {
    NcmOptions o;
    o.channels = j.at("channels");
    o.tokens = j.at("tokens");
    o.heads = j.at("heads");
    o.feedforward = j.at("feedforward");
    o.depth = j.at("depth");
    o.dropout = j.at("dropout");
    o.prior = j.at("prior");
    o.autoregressive = j.at("autoregressive");
    return o;
  });
  validateRead(o, source);
  return o;
}

torch::Tensor sinusoidalEncoding(int positions, int channels) {
  auto pos = torch::arange(positions, torch::kFloat64).unsqueeze(1);
  auto div = torch::exp(torch::arange(0, channels, 2, torch::kFloat64) * (-std::log(10000.0) / channels));
  auto pe = torch::zeros({positions, channels}, torch::kFloat64);
  pe.index_put_({Slice(), Slice(0, torch::indexing::None, 2)}, torch::sin(pos * div));
  pe.index_put_({Slice(), Slice(1, torch::indexing::None, 2)}, torch::cos(pos * div));
  return pe.to(torch::kFloat32);
}

long long ncmFrameCost(const NcmOptions& o) {
  const long long C = o.channels, F = o.feedforward, N = o.tokens, M = 1 + o.conditionTokens();
  long long macs = 0;
  if (o.prior) {
    const long long L = 2 + o.conditionTokens();
    macs += o.depth * (4 * C * C * L + 2 * L * L * C + 2 * C * F * L);
  }
  // Decoder: self-attention over N queries, cross-attention to M memory tokens, feed-forward.
  macs += o.depth * (4 * C * C * N + 2 * N * N * C + 2 * C * C * N + 2 * C * C * M + 2 * N * M * C + 2 * C * F * N);
  return macs;
}

torch::Tensor gaussianKl(const torch::Tensor& mu_q, const torch::Tensor& logvar_q, const torch::Tensor& mu_p,
                         const torch::Tensor& logvar_p) {
  auto kl = 0.5 * (logvar_p - logvar_q + (logvar_q.exp() + (mu_q - mu_p).pow(2)) / logvar_p.exp() - 1.0);
  return kl.sum(-1);
}

MultiheadAttentionImpl::MultiheadAttentionImpl(int dim, int h, double p) : heads(h), dropout(p) {
  in_proj_weight = register_parameter("in_proj_weight", torch::empty({3 * dim, dim}));
  in_proj_bias = register_parameter("in_proj_bias", torch::zeros({3 * dim}));
  out_proj = register_module("out_proj", torch::nn::Linear(dim, dim));
  // PyTorch's initialisation: Xavier-uniform packed projection, zero biases.
  torch::NoGradGuard ng;
  torch::nn::init::xavier_uniform_(in_proj_weight);
  torch::nn::init::zeros_(out_proj->bias);
}

torch::Tensor MultiheadAttentionImpl::forward(const torch::Tensor& q_in, const torch::Tensor& kv_in) {
  const int64_t B = q_in.size(0), Lq = q_in.size(1), Lk = kv_in.size(1), C = q_in.size(2), d = C / heads;
  auto w = in_proj_weight.chunk(3, 0);
  auto b = in_proj_bias.chunk(3, 0);
  // The packed products check that in_proj_weight has not changed since pack() (its slices
  // share its version counter); otherwise, and without pack(), libtorch's.
  const bool packed = q_.usable(in_proj_weight, q_in) && (q_in.is_same(kv_in) || k_.usable(in_proj_weight, kv_in));
  auto q_rows = packed ? q_.run(q_in) : torch::nn::functional::linear(q_in, w[0], b[0]);
  torch::Tensor k, v;
  if (q_in.is_same(kv_in) && !packed) {
    // Self-attention through libtorch: k and v as one product (two views of its rows). The packed
    // path runs them apart: oneDNN's fast attention kernels (AMX included) decline k rows
    // strided by 2 C and fall back to a generic product, 2.5-8x slower here.
    auto kvw = torch::nn::functional::linear(kv_in, in_proj_weight.index({Slice(C, 3 * C)}), in_proj_bias.index({Slice(C, 3 * C)}));
    auto parts = kvw.chunk(2, -1);
    k = parts[0], v = parts[1];
  } else {
    k = packed ? k_.run(kv_in) : torch::nn::functional::linear(kv_in, w[1], b[1]);
    v = packed ? v_.run(kv_in) : torch::nn::functional::linear(kv_in, w[2], b[2]);
  }
  if (!is_training() && packedAttentionUsable(q_rows, k, v))
    return runLinear(out_proj, out_, nn::attention(q_rows, k, v, heads, 1.0 / std::sqrt(double(d))));
  // Packed projections may return bfloat16 (ProductOutput::ProductFormat): back to the module's dtype.
  const auto type = in_proj_weight.scalar_type();
  auto q = q_rows.to(type).view({B, Lq, heads, d}).transpose(1, 2);
  k = k.to(type).reshape({B, Lk, heads, d}).transpose(1, 2);
  v = v.to(type).reshape({B, Lk, heads, d}).transpose(1, 2);
  auto attn = torch::matmul(q * (1.0 / std::sqrt(double(d))), k.transpose(-2, -1)).softmax(-1);
  if (dropout > 0 && is_training()) attn = F::dropout(attn, F::DropoutFuncOptions().p(dropout).training(true));
  auto out = torch::matmul(attn, v).transpose(1, 2).reshape({B, Lq, C});
  return runLinear(out_proj, out_, out);
}

void MultiheadAttentionImpl::pack(Products p) {
  out_ = packLinear(out_proj, Activation::None, p);
  if (p == Products::Libtorch) {
    q_ = k_ = v_ = PackedLinear();
    return;
  }
  const auto precision = productPrecision(p);
  auto w = in_proj_weight.chunk(3, 0);
  auto b = in_proj_bias.chunk(3, 0);
  // The projections only feed the attention's products: kept in the products' format.
  const auto fmt = ProductOutput::ProductFormat;
  q_ = PackedLinear(w[0], b[0], Activation::None, precision, in_proj_weight, fmt);
  k_ = PackedLinear(w[1], b[1], Activation::None, precision, in_proj_weight, fmt);
  v_ = PackedLinear(w[2], b[2], Activation::None, precision, in_proj_weight, fmt);
}

namespace {
torch::Tensor drop(const torch::Tensor& x, double p, bool training) {
  return (p > 0 && training) ? F::dropout(x, F::DropoutFuncOptions().p(p).training(true)) : x;
}
torch::nn::LayerNorm layerNorm(int dim) { return torch::nn::LayerNorm(torch::nn::LayerNormOptions({dim}).eps(1e-5)); }
}  // namespace

PostNormEncoderLayerImpl::PostNormEncoderLayerImpl(const NcmOptions& o) : dropout(o.dropout) {
  self_attn = register_module("self_attn", MultiheadAttention(o.channels, o.heads, o.dropout));
  linear1 = register_module("linear1", torch::nn::Linear(o.channels, o.feedforward));
  linear2 = register_module("linear2", torch::nn::Linear(o.feedforward, o.channels));
  norm1 = register_module("norm1", layerNorm(o.channels));
  norm2 = register_module("norm2", layerNorm(o.channels));
}

torch::Tensor PostNormEncoderLayerImpl::forward(const torch::Tensor& x_in, int64_t outputs) {
  const bool tr = is_training();
  torch::Tensor x;
  if (outputs > 0 && outputs < x_in.size(1)) {
    auto q = x_in.narrow(1, 0, outputs);
    x = norm1->forward(q + drop(self_attn->forward(q, x_in), dropout, tr));
  } else {
    x = norm1->forward(x_in + drop(self_attn->forward(x_in, x_in), dropout, tr));
  }
  auto ff = runLinear(linear2, linear2_, drop(runLinear(linear1, linear1_, x, Activation::Relu), dropout, tr));
  return norm2->forward(x + drop(ff, dropout, tr));
}

void PostNormEncoderLayerImpl::pack(Products p) {
  self_attn->pack(p);
  linear1_ = packLinear(linear1, Activation::Relu, p);
  linear2_ = packLinear(linear2, Activation::None, p);
}

PostNormDecoderLayerImpl::PostNormDecoderLayerImpl(const NcmOptions& o) : dropout(o.dropout) {
  self_attn = register_module("self_attn", MultiheadAttention(o.channels, o.heads, o.dropout));
  multihead_attn = register_module("multihead_attn", MultiheadAttention(o.channels, o.heads, o.dropout));
  linear1 = register_module("linear1", torch::nn::Linear(o.channels, o.feedforward));
  linear2 = register_module("linear2", torch::nn::Linear(o.feedforward, o.channels));
  norm1 = register_module("norm1", layerNorm(o.channels));
  norm2 = register_module("norm2", layerNorm(o.channels));
  norm3 = register_module("norm3", layerNorm(o.channels));
}

torch::Tensor PostNormDecoderLayerImpl::forward(const torch::Tensor& x_in, const torch::Tensor& memory) {
  return crossBlock(selfBlock(x_in), memory);
}

torch::Tensor PostNormDecoderLayerImpl::selfBlock(const torch::Tensor& x_in) {
  return norm1->forward(x_in + drop(self_attn->forward(x_in, x_in), dropout, is_training()));
}

torch::Tensor PostNormDecoderLayerImpl::crossBlock(const torch::Tensor& x_in, const torch::Tensor& memory) {
  const bool tr = is_training();
  auto x = norm2->forward(x_in + drop(multihead_attn->forward(x_in, memory), dropout, tr));
  auto ff = runLinear(linear2, linear2_, drop(runLinear(linear1, linear1_, x, Activation::Relu), dropout, tr));
  return norm3->forward(x + drop(ff, dropout, tr));
}

void PostNormDecoderLayerImpl::pack(Products p) {
  self_attn->pack(p);
  multihead_attn->pack(p);
  linear1_ = packLinear(linear1, Activation::Relu, p);
  linear2_ = packLinear(linear2, Activation::None, p);
}

LatentEncoderImpl::LatentEncoderImpl(const NcmOptions& o) : dropout(o.dropout) {
  mu_token = register_parameter("mu_token", torch::randn({1, 1, o.channels}));
  logvar_token = register_parameter("logvar_token", torch::randn({1, 1, o.channels}));
  layers = register_module("layers", torch::nn::ModuleList());
  for (int i = 0; i < o.depth; ++i) layers->push_back(PostNormEncoderLayer(o));
}

std::pair<torch::Tensor, torch::Tensor> LatentEncoderImpl::forward(const torch::Tensor& tokens, const torch::Tensor& pe) {
  const int64_t B = tokens.size(0);
  auto x = torch::cat({mu_token.expand({B, 1, -1}), logvar_token.expand({B, 1, -1}), tokens}, 1);
  x = drop(x + pe.index({Slice(0, x.size(1))}).unsqueeze(0), dropout, is_training());
  // Only the two read-out tokens of the last layer are used: that layer computes just them.
  for (size_t i = 0; i < layers->size(); ++i) x = layers[i]->as<PostNormEncoderLayer>()->forward(x, i + 1 == layers->size() ? 2 : 0);
  return {x.select(1, 0), x.select(1, 1)};
}

NeuralContextMatcherImpl::NeuralContextMatcherImpl(const NcmOptions& o) : options(o) {
  o.validate();
  if (o.prior) prior_net = register_module("prior_net", LatentEncoder(o));
  posterior_net = register_module("posterior_net", LatentEncoder(o));
  decoder = register_module("decoder", torch::nn::ModuleList());
  for (int i = 0; i < o.depth; ++i) decoder->push_back(PostNormDecoderLayer(o));
  pe = register_buffer("pe", sinusoidalEncoding(2 + o.conditionTokens() + o.tokens, o.channels));
}

std::pair<torch::Tensor, torch::Tensor> NeuralContextMatcherImpl::prior(const torch::Tensor& c) {
  if (!options.prior) {
    auto z = torch::zeros({c.size(0), int64_t(options.channels)}, c.options());
    return {z, z};
  }
  return prior_net->forward(c, pe);
}

std::pair<torch::Tensor, torch::Tensor> NeuralContextMatcherImpl::posterior(const torch::Tensor& c, const torch::Tensor& x) {
  return posterior_net->forward(torch::cat({c, x}, 1), pe);
}

torch::Tensor NeuralContextMatcherImpl::decode(const torch::Tensor& s, const torch::Tensor& c) {
  const int64_t B = c.size(0);
  auto memory = torch::cat({s.unsqueeze(1), c}, 1);
  torch::Tensor x;
  size_t first = 0;
  if (frozen_first_.defined() && !is_training() && frozen_first_.device() == c.device()) {
    x = decoder[0]->as<PostNormDecoderLayer>()->crossBlock(frozen_first_.expand({B, -1, -1}), memory);
    first = 1;
  } else {
    x = drop(pe.index({Slice(0, options.tokens)}).unsqueeze(0).expand({B, -1, -1}), options.dropout, is_training());
  }
  for (size_t i = first; i < decoder->size(); ++i) x = decoder[i]->as<PostNormDecoderLayer>()->forward(x, memory);
  return x;
}

void NeuralContextMatcherImpl::freeze(Products products) {
  torch::NoGradGuard ng;
  eval();
  for (auto* net : {&prior_net, &posterior_net})
    if (*net)
      for (size_t i = 0; i < (*net)->layers->size(); ++i) (*net)->layers[i]->as<PostNormEncoderLayer>()->pack(products);
  for (size_t i = 0; i < decoder->size(); ++i) decoder[i]->as<PostNormDecoderLayer>()->pack(products);
  frozen_first_ = decoder[0]->as<PostNormDecoderLayer>()->selfBlock(pe.index({Slice(0, options.tokens)}).unsqueeze(0));
}

void NeuralContextMatcherImpl::train(bool on) {
  if (on) frozen_first_ = torch::Tensor();
  torch::nn::Module::train(on);
}

torch::Tensor NeuralContextMatcherImpl::sample(const torch::Tensor& c, bool deterministic, torch::Generator* gen) {
  auto [mu, logvar] = prior(c);
  torch::Tensor s = mu;
  if (!deterministic) {
    auto eps = gen ? torch::randn(mu.sizes(), *gen, mu.options()) : torch::randn_like(mu);
    s = mu + (0.5 * logvar).exp() * eps;
  }
  return decode(s, c);
}

torch::Tensor NeuralContextMatcherImpl::sampleRows(const torch::Tensor& c, bool deterministic, const std::vector<torch::Generator*>& gens) {
  auto [mu, logvar] = prior(c);
  torch::Tensor s = mu;
  if (!deterministic) {
    std::vector<torch::Tensor> eps;
    std::vector<int64_t> row(mu.sizes().begin(), mu.sizes().end());
    row[0] = 1;
    for (torch::Generator* g : gens) eps.push_back(torch::randn(row, *g, mu.options()));
    s = mu + (0.5 * logvar).exp() * torch::cat(eps);
  }
  return decode(s, c);
}

}  // namespace mocha::nn
