// Inference-only matrix products through oneDNN: dense layers (PackedLinear) and the attention
// core (attention()).
//
// Dense layers: y = act(x W^T + b) with the weights reordered once
// into the matrix-product kernel's own layout (one primitive per row count, built on first use
// and kept). On this machine's CPU (AVX-512) oneDNN's float32 products ran 1.4-3x faster than
// libtorch's (OpenBLAS) on the networks' shapes (90 or 182 rows, 128-1024 wide); bench/
// characterizer_latency_bench measures the frame with and without them.
//
// Where oneDNN is missing (MOCHA_HAVE_ONEDNN undefined) or the input does not qualify (not a CPU
// float32 tensor, autograd recording, weights changed since packing), run() falls back to the
// plain libtorch expression, so callers need no second code path. Float32 packing is exact up
// to summation order (parity tests: within 1e-4 of the reference outputs).
#pragma once

#include <torch/torch.h>

#include <memory>
#include <string>

namespace mocha::nn {

// The matrix products' arithmetic: Float32 (exact up to summation order) or BFloat16 (inputs
// and weights rounded to bfloat16, accumulation and output in float32; the CPU's AMX or
// AVX512-BF16 units where present).
enum class ProductPrecision { Float32, BFloat16 };

// How a frozen network runs its dense layers' products (GeneratorImpl::freeze, the matcher's).
enum class Products {
  Libtorch,        // torch::nn::Linear as trained (OpenBLAS here)
  Packed,          // oneDNN, float32, weights packed once (libtorch where oneDNN is missing)
  PackedBFloat16,  // oneDNN, ProductPrecision::BFloat16
};
const char* productsName(Products p);

enum class Activation { None, Relu, Gelu /* erf form, as torch::gelu */ };

// What a packed layer's run() returns: float32, or the products' own format (bfloat16 for
// bfloat16 products, float32 otherwise) for a layer whose output only goes into another product
// that would round it anyway (the attention's q, k and v projections): one conversion less.
enum class ProductOutput { Float32, ProductFormat };

// True when this build has oneDNN (packing does something).
bool packedProductsAvailable();

// What this CPU does with bfloat16 matrix products through oneDNN, read from oneDNN's effective
// instruction set (which the environment variable ONEDNN_MAX_CPU_ISA can lower) and checked by
// building one small bfloat16 product.
enum class BFloat16Support {
  Native,    // AMX or AVX512-BF16 units: faster than float32
  Emulated,  // AVX-512 without them: oneDNN converts in software, slower than float32
  None,      // no AVX-512 (or no oneDNN in this build): oneDNN has no bfloat16 product here
};
struct BFloat16Capability {
  BFloat16Support support = BFloat16Support::None;
  std::string isa;  // oneDNN's name for the instruction set in use, e.g. "AVX512_CORE_AMX", "AVX2"
};
const BFloat16Capability& bfloat16Capability();  // probed once per process

class PackedLinear {
 public:
  PackedLinear() = default;
  // Packs weight (N, K) and bias (N) or undefined. `owner` is the parameter they are (views
  // of): the weight itself by default. A reference to it is kept, so usable() can tell whether
  // it is still the same tensor at the same version (no in-place update since packing; the bias
  // is assumed to change with it). Inference tensors (c10::InferenceMode) have no version: an
  // in-place change to them under inference mode goes unnoticed, so pack after loading.
  PackedLinear(const torch::Tensor& weight, const torch::Tensor& bias, Activation act = Activation::None,
               ProductPrecision precision = ProductPrecision::Float32, const torch::Tensor& owner = {},
               ProductOutput output = ProductOutput::Float32);
  // Whether run(x) takes the packed path: packed, `owner` is the tensor packed and unchanged
  // since, x is a CPU float32 tensor (or bfloat16 for bfloat16 products) of the right width, and
  // autograd is not recording (the packed path has no backward). Callers fall back to their
  // libtorch expression otherwise.
  bool usable(const torch::Tensor& owner, const torch::Tensor& x) const;
  // Packed, and `owner` is the tensor packed, unchanged since (the first half of usable()).
  bool current(const torch::Tensor& owner) const;
  // act(x W^T + b) for x (..., K), as outputType(); through libtorch (reference()) where the
  // packed path does not apply to x.
  torch::Tensor run(const torch::Tensor& x) const;
  // The same through libtorch in float32 (x converted), without autograd through the weights
  // (the check on run()).
  torch::Tensor reference(const torch::Tensor& x) const;
  bool packed() const { return impl_ != nullptr; }
  Activation activation() const { return act_; }
  // x's dtype and device are ones the packed path takes (float32, or bfloat16 for bfloat16 products).
  bool inputQualifies(const torch::Tensor& x) const;
  // The dtype run() returns (whichever path it takes).
  torch::ScalarType outputType() const { return out_type_; }

 private:
  struct Impl;
  std::shared_ptr<Impl> impl_;
  torch::Tensor weight_, bias_, owner_;
  Activation act_ = Activation::None;
  ProductPrecision precision_ = ProductPrecision::Float32;
  torch::ScalarType out_type_ = torch::kFloat32;
  int64_t version_ = 0;
};

// ProductPrecision of a packed Products value.
ProductPrecision productPrecision(Products p);

// Packs l for `products` (an empty PackedLinear for Products::Libtorch or a null l).
PackedLinear packLinear(const torch::nn::Linear& l, Activation act, Products products, ProductOutput output = ProductOutput::Float32);

// act(l(x)) through p when p packs l's current weights and autograd is not recording (as
// p.outputType()); else through the module (x converted to the module's dtype).
torch::Tensor runLinear(const torch::nn::Linear& l, const PackedLinear& p, const torch::Tensor& x,
                        Activation act = Activation::None);

// The attention core softmax(q k^T * scale) v per head, for q (B, Lq, H d) and k, v (B, Lk, H d)
// whose last dimension is contiguous (any row stride: views of the projections' outputs); returns
// (B, Lq, H d) contiguous, heads side by side, in the inputs' dtype. Through oneDNN where built
// and the inputs qualify (CPU, all float32 or all bfloat16, autograd not recording): the strided
// views read in place, the scale fused into the first product, the softmax oneDNN's, the second
// product writing straight into the (B, Lq, H d) layout. With bfloat16 inputs the scores and the
// softmax are float32 and the probabilities are rounded to bfloat16 for the second product
// (float32 sums). libtorch's batched products otherwise (attentionReference()).
torch::Tensor attention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v, int64_t heads, double scale);
torch::Tensor attentionReference(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v, int64_t heads, double scale);
bool packedAttentionUsable(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v);

// Node mixing out[n] = M y[n] for M (R, V) and y (N, V, C) contiguous: (N, R, C). Through one
// oneDNN product with M broadcast over n where built (libtorch's broadcast matmul runs N tiny
// products); torch::matmul otherwise or when autograd records.
torch::Tensor mixNodes(const torch::Tensor& M, const torch::Tensor& y);

}  // namespace mocha::nn
