// The transformer layers of the encoder E_b and the characterizer decoder D_c (paper 4.1 and
// 4.3; reference spec 5.2-5.4): attention, feed-forward, the context mapping f, AdaIN and the
// encoder and decoder layers, each with its packed inference path.
#pragma once

#include <torch/torch.h>

#include "mocha/nn/generator_options.h"
#include "mocha/nn/packed.h"

namespace mocha::nn {

// Instance normalisation over the token axis (dim 1 of (B, N, C)): (x - mean) / (std + eps),
// with the unbiased std, as the reference's mean_variance_norm.
torch::Tensor tokenInstanceNorm(const torch::Tensor& x, double eps = 1e-5);

// Multi-head attention without LayerNorm: q = W_q q_in, k = W_k k_in, v = W_v v_in,
// softmax(q k^T / sqrt(d)) with dropout on the weights, output Linear + dropout. The caller
// passes the context-mapped inputs (the decoder: q_in = f(x), k_in = f(s), v_in = s).
class AttentionImpl : public torch::nn::Module {
 public:
  AttentionImpl(int dim, int heads, int dim_head, double dropout);
  torch::Tensor forward(const torch::Tensor& q_in, const torch::Tensor& k_in, const torch::Tensor& v_in);
  void pack(Products p);  // the projections through packed products (inference)
  torch::nn::Linear to_q{nullptr}, to_k{nullptr}, to_v{nullptr}, to_out{nullptr};
  int heads, dim_head;
  double dropout;

 private:
  PackedLinear q_, k_, v_, out_;
};
TORCH_MODULE(Attention);

// Linear -> GELU (erf) -> dropout -> Linear -> dropout.
class FeedForwardImpl : public torch::nn::Module {
 public:
  FeedForwardImpl(int dim, int hidden, double dropout);
  torch::Tensor forward(const torch::Tensor& x);
  void pack(Products p);  // GELU fused into the first product
  torch::nn::Linear fc1{nullptr}, fc2{nullptr};
  double dropout;

 private:
  PackedLinear fc1_, fc2_;
};
TORCH_MODULE(FeedForward);

// The context mapping f: the token instance norm, optionally after a two-layer MLP (paper).
class ContextMapImpl : public torch::nn::Module {
 public:
  ContextMapImpl(int dim, ContextMapping kind);
  torch::Tensor forward(const torch::Tensor& z);
  void pack(Products p);
  ContextMapping kind;
  torch::nn::Linear fc1{nullptr}, fc2{nullptr};

 private:
  PackedLinear fc1_, fc2_;
};
TORCH_MODULE(ContextMap);

// AdaIN driven by the character feature: g = token mean of s; [gamma, beta] = MLP(g);
// x <- (1 + gamma) IN(x) + beta.
class AdaInImpl : public torch::nn::Module {
 public:
  explicit AdaInImpl(int dim);
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& s);
  void pack(Products p);
  torch::nn::Linear fc1{nullptr}, fc2{nullptr};

 private:
  PackedLinear fc1_, fc2_;
};
TORCH_MODULE(AdaIn);

class EncoderLayerImpl : public torch::nn::Module {
 public:
  EncoderLayerImpl(const GeneratorOptions& o);
  torch::Tensor forward(const torch::Tensor& x);
  Attention attn{nullptr};
  FeedForward ff{nullptr};
};
TORCH_MODULE(EncoderLayer);

class DecoderLayerImpl : public torch::nn::Module {
 public:
  DecoderLayerImpl(const GeneratorOptions& o);
  // x: source tokens, s: character tokens, f_s: context mapping of s (computed once per call).
  // keep > 0: only the last `keep` tokens of the output (the normalisations still see all of x).
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& s, const torch::Tensor& f_s, ContextMap& f,
                        int64_t keep = 0);
  AdaIn adain{nullptr};
  Attention attn{nullptr};
  FeedForward ff{nullptr};
};
TORCH_MODULE(DecoderLayer);

}  // namespace mocha::nn
