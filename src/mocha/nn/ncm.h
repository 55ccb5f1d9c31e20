// The Neural Context Matcher (paper 4.2; reference spec 8.1): a transformer conditional VAE, one per
// target character, that predicts the character feature z_cha^i (N tokens x C, normalised) from
// the condition c = [f(z_src^i) ; z_cha^(i-1)] (normalised source context and the previous
// character feature, 2N tokens; N tokens without autoregression).
//
//   prior p(s | c):       [mu_tok, logvar_tok, c]      + PE -> encoder -> (token 0, token 1)
//   posterior E_v(s|c,x): [mu_tok, logvar_tok, c, x]   + PE -> encoder -> (token 0, token 1)
//   decoder D_v(s, c):    queries PE(0) (N tokens), memory [s ; c] without PE -> z (N x C)
// Layers are post-norm (LayerNorm after each residual), ReLU feed-forward, batch first, as
// PyTorch's nn.TransformerEncoderLayer / DecoderLayer; the positional encoding is sinusoidal
// (sin on even channels, cos on odd, base 10000) followed by dropout. The latent s is one token of
// C channels. Parameter names follow the reference's state_dict (reference_names.h).
#pragma once

#include <torch/torch.h>

#include "mocha/nn/packed.h"

#include <string>

namespace mocha::nn {

struct GeneratorOptions;

struct NcmOptions {
  int channels = 256;       // d_model and latent size (= the generator's C)
  int tokens = 90;          // N, the generator's tokens per window
  int heads = 4;
  int feedforward = 512;    // reference: 2 C
  int depth = 2;
  double dropout = 0.1;
  // Ablations (paper 6.3): prior = false samples s ~ N(0, I) instead of the prior net;
  // autoregressive = false drops z_cha^(i-1) from the condition.
  bool prior = true;
  bool autoregressive = true;

  static NcmOptions forGenerator(const GeneratorOptions& g);  // C, N, 2C from the generator
  int conditionTokens() const { return autoregressive ? 2 * tokens : tokens; }
  void validate() const;
  // JSON (core/json.h; stored with each character); fromJson also validates.
  std::string toJson() const;
  static NcmOptions fromJson(const std::string& text, const std::string& source);
};

// nn.MultiheadAttention (batch first): packed in_proj_weight (3C x C) and in_proj_bias, out_proj.
class MultiheadAttentionImpl : public torch::nn::Module {
 public:
  MultiheadAttentionImpl(int dim, int heads, double dropout);
  torch::Tensor forward(const torch::Tensor& q, const torch::Tensor& kv);
  void pack(Products p);  // the projections through packed products (inference)
  torch::Tensor in_proj_weight, in_proj_bias;
  torch::nn::Linear out_proj{nullptr};
  int heads;
  double dropout;

 private:
  PackedLinear q_, k_, v_, out_;
};
TORCH_MODULE(MultiheadAttention);

class PostNormEncoderLayerImpl : public torch::nn::Module {
 public:
  PostNormEncoderLayerImpl(const NcmOptions& o);
  // outputs = 0: every token; otherwise only the first `outputs` tokens are computed (queries
  // restricted, keys and values all of x): the same values for those tokens.
  torch::Tensor forward(const torch::Tensor& x, int64_t outputs = 0);
  void pack(Products p);
  MultiheadAttention self_attn{nullptr};
  torch::nn::Linear linear1{nullptr}, linear2{nullptr};
  torch::nn::LayerNorm norm1{nullptr}, norm2{nullptr};
  double dropout;

 private:
  PackedLinear linear1_, linear2_;
};
TORCH_MODULE(PostNormEncoderLayer);

class PostNormDecoderLayerImpl : public torch::nn::Module {
 public:
  PostNormDecoderLayerImpl(const NcmOptions& o);
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& memory);
  // The self-attention block alone (norm1(x + self_attn(x))), and the rest of the layer after it.
  torch::Tensor selfBlock(const torch::Tensor& x);
  torch::Tensor crossBlock(const torch::Tensor& x, const torch::Tensor& memory);
  void pack(Products p);
  MultiheadAttention self_attn{nullptr}, multihead_attn{nullptr};
  torch::nn::Linear linear1{nullptr}, linear2{nullptr};
  torch::nn::LayerNorm norm1{nullptr}, norm2{nullptr}, norm3{nullptr};
  double dropout;

 private:
  PackedLinear linear1_, linear2_;
};
TORCH_MODULE(PostNormDecoderLayer);

// Prior net or posterior encoder: two learnable tokens read out mu and log-variance.
class LatentEncoderImpl : public torch::nn::Module {
 public:
  LatentEncoderImpl(const NcmOptions& o);
  // tokens (B, L, C) without the two read-out tokens; returns (mu, logvar), each (B, C).
  std::pair<torch::Tensor, torch::Tensor> forward(const torch::Tensor& tokens, const torch::Tensor& pe);
  torch::Tensor mu_token, logvar_token;
  torch::nn::ModuleList layers{nullptr};
  double dropout;
};
TORCH_MODULE(LatentEncoder);

class NeuralContextMatcherImpl : public torch::nn::Module {
 public:
  explicit NeuralContextMatcherImpl(const NcmOptions& options);
  // c (B, conditionTokens, C) -> prior (mu, logvar), each (B, C). Without the prior net: zeros.
  std::pair<torch::Tensor, torch::Tensor> prior(const torch::Tensor& c);
  // c and the normalised true feature x (B, N, C) -> posterior (mu, logvar).
  std::pair<torch::Tensor, torch::Tensor> posterior(const torch::Tensor& c, const torch::Tensor& x);
  // Latent s (B, C) and condition -> predicted normalised character feature (B, N, C).
  torch::Tensor decode(const torch::Tensor& s, const torch::Tensor& c);
  // Inference: s = mu (deterministic) or mu + exp(logvar / 2) * eps with eps drawn from `gen`.
  torch::Tensor sample(const torch::Tensor& c, bool deterministic, torch::Generator* gen = nullptr);
  // sample() of a batch whose row b draws from gens[b] (the draws of sample() on that row alone).
  torch::Tensor sampleRows(const torch::Tensor& c, bool deterministic, const std::vector<torch::Generator*>& gens);
  // For inference with fixed weights: precomputes the decoder's first self-attention block,
  // whose input is the positional encoding alone (the same for every frame). Call after the
  // weights are loaded; train() drops it, and it is not used on another device than the input.
  // Also packs the dense layers for `products` (used under no-grad/inference mode).
  void freeze(Products products = Products::Packed);
  void train(bool on = true) override;

  NcmOptions options;
  LatentEncoder prior_net{nullptr}, posterior_net{nullptr};
  torch::nn::ModuleList decoder{nullptr};
  torch::Tensor pe;  // (max tokens, C) sinusoidal positional encoding (buffer)

 private:
  torch::Tensor frozen_first_;  // (1, N, C) decoder layer 0's self-attention block, see freeze()
};
TORCH_MODULE(NeuralContextMatcher);

// Multiply-adds of one runtime step (prior net + decoder; the posterior is for training only).
long long ncmFrameCost(const NcmOptions& o);

// Sinusoidal positional encoding (rows = positions).
torch::Tensor sinusoidalEncoding(int positions, int channels);

// KL(N(mu_q, var_q) || N(mu_p, var_p)) summed over channels, per batch element.
torch::Tensor gaussianKl(const torch::Tensor& mu_q, const torch::Tensor& logvar_q, const torch::Tensor& mu_p,
                         const torch::Tensor& logvar_p);

}  // namespace mocha::nn
