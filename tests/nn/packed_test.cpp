#include "mocha/nn/packed.h"

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdio>

namespace mocha::nn {
namespace {

// Skips a test of bfloat16 products where this CPU has none, naming what is missing.
#define SKIP_WITHOUT_BFLOAT16()                                                                                         \
  do {                                                                                                                  \
    if (bfloat16Capability().support == BFloat16Support::None) {                                                        \
      GTEST_SKIP() << "needs bfloat16 matrix products (AVX-512 through oneDNN); this CPU's oneDNN instruction set is " \
                   << bfloat16Capability().isa;                                                                         \
    }                                                                                                                   \
  } while (0)

float maxRelative(const torch::Tensor& a, const torch::Tensor& b) {
  return (a - b).abs().max().item<float>() / (1e-6f + b.abs().max().item<float>());
}

TEST(PackedLinear, Float32EqualsLibtorchForEveryRowCountActivationAndBias) {
  if (!packedProductsAvailable()) std::printf("note: built without oneDNN: PackedLinear checks libtorch's fallback only\n");
  torch::manual_seed(3);
  torch::NoGradGuard ng;
  for (bool bias : {true, false}) {
    torch::nn::Linear l(torch::nn::LinearOptions(128, 96).bias(bias));
    for (Activation act : {Activation::None, Activation::Relu, Activation::Gelu}) {
      const PackedLinear p = packLinear(l, act, Products::Packed);
      EXPECT_EQ(p.packed(), packedProductsAvailable());
      // Row counts in a mixed order: each gets its own primitive, built once and reused.
      for (int64_t rows : {90, 7, 182, 90, 1}) {
        auto x = torch::randn({1, rows, 128});
        auto want = torch::nn::functional::linear(x, l->weight, l->bias);
        if (act == Activation::Relu) want = torch::relu(want);
        if (act == Activation::Gelu) want = torch::gelu(want);
        EXPECT_EQ(p.usable(l->weight, x), packedProductsAvailable());
        const auto got = runLinear(l, p, x, act);
        ASSERT_EQ(got.sizes(), want.sizes());
        EXPECT_LT(maxRelative(got, want), 1e-5f) << "rows " << rows << " bias " << bias << " activation " << int(act);
        EXPECT_LT(maxRelative(p.reference(x), want), 1e-6f);
      }
    }
  }
}

TEST(PackedLinear, BFloat16ProductsStayWithinBFloat16Rounding) {
  SKIP_WITHOUT_BFLOAT16();
  torch::manual_seed(4);
  torch::NoGradGuard ng;
  torch::nn::Linear l(256, 512);
  const PackedLinear p = packLinear(l, Activation::None, Products::PackedBFloat16);
  auto x = torch::randn({2, 90, 256});
  const auto want = l->forward(x);
  const float err = maxRelative(runLinear(l, p, x), want);
  // Inputs and weights rounded to 8 significant bits (relative 2^-9 each), float32 sums.
  EXPECT_LT(err, 2e-2f);
  if (packedProductsAvailable()) {
    EXPECT_GT(err, 1e-6f);  // it did round: not the float32 path
  }
}

// ProductOutput::ProductFormat: bfloat16 out of bfloat16 products (whichever path runs), float32
// out of float32 ones; a bfloat16 input goes straight in.
TEST(PackedLinear, ProductFormatOutputIsBFloat16ForBFloat16Products) {
  SKIP_WITHOUT_BFLOAT16();
  torch::manual_seed(8);
  torch::NoGradGuard ng;
  torch::nn::Linear l(128, 64);
  const PackedLinear half = packLinear(l, Activation::None, Products::PackedBFloat16, ProductOutput::ProductFormat);
  const PackedLinear full = packLinear(l, Activation::None, Products::Packed, ProductOutput::ProductFormat);
  auto x = torch::randn({90, 128});
  const auto want = l->forward(x);
  EXPECT_EQ(half.outputType(), torch::kBFloat16);
  EXPECT_EQ(full.outputType(), torch::kFloat32);
  const auto y = runLinear(l, half, x);
  EXPECT_EQ(y.scalar_type(), torch::kBFloat16);
  EXPECT_LT(maxRelative(y.to(torch::kFloat32), want), 2e-2f);
  EXPECT_TRUE(half.usable(l->weight, x.to(torch::kBFloat16)));
  EXPECT_FALSE(full.usable(l->weight, x.to(torch::kBFloat16)));
  EXPECT_LT(maxRelative(runLinear(l, half, x.to(torch::kBFloat16)).to(torch::kFloat32), want), 2e-2f);
  EXPECT_EQ(runLinear(l, full, x).scalar_type(), torch::kFloat32);
  // The fallback (weights changed since packing) keeps the declared output type.
  l->weight.mul_(2);
  EXPECT_FALSE(half.usable(l->weight, x));
  const auto fallback = runLinear(l, half, x);
  EXPECT_EQ(fallback.scalar_type(), torch::kBFloat16);
  EXPECT_LT(maxRelative(fallback.to(torch::kFloat32), l->forward(x)), 2e-2f);
}

TEST(PackedLinear, FallsBackWhenWeightsChangeAutogradRecordsOrTheInputDoesNotQualify) {
  torch::manual_seed(5);
  torch::nn::Linear l(64, 32);
  PackedLinear p;
  {
    torch::NoGradGuard ng;
    p = packLinear(l, Activation::None, Products::Packed);
  }
  auto x = torch::randn({10, 64});
  // Autograd recording (the parameters require grad): the module's path, gradients flow.
  EXPECT_FALSE(p.usable(l->weight, x));
  auto y = runLinear(l, p, x);
  y.sum().backward();
  ASSERT_TRUE(l->weight.grad().defined());
  EXPECT_GT(l->weight.grad().abs().sum().item<float>(), 0.f);
  torch::NoGradGuard ng;
  EXPECT_EQ(p.usable(l->weight, x), packedProductsAvailable());
  EXPECT_FALSE(p.usable(l->weight, x.to(torch::kFloat64)));
  EXPECT_FALSE(p.usable(l->weight, torch::randn({10, 63})));
  // An in-place update (an optimiser step) makes the packed copy stale: the new weights are used.
  l->weight.mul_(2);
  EXPECT_FALSE(p.usable(l->weight, x));
  EXPECT_LT(maxRelative(runLinear(l, p, x), l->forward(x)), 1e-6f);
  // Another tensor in the parameter's place: not the packed one.
  EXPECT_FALSE(p.usable(l->weight.clone(), x));
  // Libtorch products pack nothing.
  EXPECT_FALSE(packLinear(l, Activation::None, Products::Libtorch).packed());
  EXPECT_STREQ(productsName(Products::PackedBFloat16), "packed-bf16");
}

// The probe of bfloat16 support agrees with the instruction set it names, and a layer packed for
// bfloat16 products where there are none is left to libtorch's float32 path.
TEST(PackedLinear, BFloat16SupportIsProbedNotAssumed) {
  const BFloat16Capability& c = bfloat16Capability();
  EXPECT_FALSE(c.isa.empty());
  std::printf("note: oneDNN instruction set %s, bfloat16 products %s\n", c.isa.c_str(),
              c.support == BFloat16Support::Native ? "native" : c.support == BFloat16Support::Emulated ? "emulated" : "unavailable");
  if (c.isa == "AVX512_CORE_AMX" || c.isa == "AVX512_CORE_BF16") {
    EXPECT_EQ(c.support, BFloat16Support::Native);
  }
  if (c.isa == "AVX512_CORE" || c.isa == "AVX512_CORE_VNNI") {
    EXPECT_EQ(c.support, BFloat16Support::Emulated);
  }
  torch::NoGradGuard ng;
  torch::nn::Linear l(32, 16);
  const PackedLinear p = packLinear(l, Activation::None, Products::PackedBFloat16);
  EXPECT_EQ(p.packed(), c.support != BFloat16Support::None);
  auto x = torch::randn({4, 32});
  EXPECT_LT(maxRelative(runLinear(l, p, x), l->forward(x)), 2e-2f);
}

// The attention core on strided views (k and v halves of one projection, as the matcher's
// self-attention makes them), for several shapes, against libtorch's batched products.
TEST(PackedAttention, EqualsLibtorchOnStridedViews) {
  torch::manual_seed(6);
  torch::NoGradGuard ng;
  struct Case { int64_t B, Lq, Lk, heads, d; };
  for (Case c : {Case{1, 90, 90, 4, 32}, Case{1, 90, 181, 4, 64}, Case{2, 2, 182, 4, 16}, Case{1, 7, 5, 1, 8}}) {
    auto q = torch::randn({c.B, c.Lq, c.heads * c.d});
    auto kv = torch::randn({c.B, c.Lk, 2 * c.heads * c.d});
    auto parts = kv.chunk(2, -1);
    const double scale = 1.0 / std::sqrt(double(c.d));
    EXPECT_EQ(packedAttentionUsable(q, parts[0], parts[1]), packedProductsAvailable());
    const auto got = attention(q, parts[0], parts[1], c.heads, scale);
    const auto want = attentionReference(q, parts[0].contiguous(), parts[1].contiguous(), c.heads, scale);
    ASSERT_EQ(got.sizes(), want.sizes());
    EXPECT_TRUE(got.is_contiguous());
    EXPECT_LT((got - want).abs().max().item<float>(), 1e-5f) << "Lq " << c.Lq << " Lk " << c.Lk << " d " << c.d;
    // The reference itself: each head's softmax(q k^T scale) v, head by head.
    const int64_t h = c.heads - 1;
    auto qh = q.narrow(2, h * c.d, c.d), kh = parts[0].narrow(2, h * c.d, c.d), vh = parts[1].narrow(2, h * c.d, c.d);
    auto one = torch::softmax(torch::matmul(qh, kh.transpose(1, 2)) * scale, -1).matmul(vh);
    EXPECT_LT((want.narrow(2, h * c.d, c.d) - one).abs().max().item<float>(), 1e-5f);
  }
  // bfloat16 inputs: the products on bfloat16 (probabilities rounded too), float32 sums; the
  // output bfloat16, within its rounding of the float32 result.
  if (bfloat16Capability().support == BFloat16Support::None) {
    std::printf("note: no bfloat16 products on this CPU (oneDNN: %s): the bfloat16 attention was not checked\n", bfloat16Capability().isa.c_str());
  } else {
    auto q = torch::randn({1, 90, 4 * 32}), kv = torch::randn({1, 182, 2 * 4 * 32});
    auto parts = kv.chunk(2, -1);
    const auto want = attentionReference(q, parts[0], parts[1], 4, 1.0 / std::sqrt(32.0));
    const auto b16 = [](const torch::Tensor& t) { return t.to(torch::kBFloat16); };
    // Both the separate and the strided (chunked) layouts.
    for (bool chunked : {false, true}) {
      auto k = chunked ? b16(kv).chunk(2, -1)[0] : b16(parts[0]), v = chunked ? b16(kv).chunk(2, -1)[1] : b16(parts[1]);
      EXPECT_EQ(packedAttentionUsable(b16(q), k, v), packedProductsAvailable());
      const auto got = attention(b16(q), k, v, 4, 1.0 / std::sqrt(32.0));
      ASSERT_EQ(got.scalar_type(), torch::kBFloat16);
      const float err = (got.to(torch::kFloat32) - want).abs().max().item<float>() / want.abs().max().item<float>();
      EXPECT_LT(err, 3e-2f) << "chunked " << chunked;
      if (packedProductsAvailable()) {
        EXPECT_GT(err, 1e-6f);  // it did round
      }
    }
    EXPECT_FALSE(packedAttentionUsable(b16(q), parts[0], parts[1]));  // mixed dtypes: libtorch's
  }
  // Autograd recording: not usable (no backward), the reference is.
  torch::AutoGradMode grad(true);
  auto q = torch::randn({1, 4, 8}, torch::requires_grad());
  EXPECT_FALSE(packedAttentionUsable(q, q, q));
}

TEST(PackedMixNodes, EqualsTheBroadcastProduct) {
  torch::manual_seed(7);
  torch::NoGradGuard ng;
  for (auto [N, R, V, C] : {std::array<int64_t, 4>{15, 12, 6, 256}, std::array<int64_t, 4>{60, 18, 21, 64}, std::array<int64_t, 4>{1, 3, 2, 5}}) {
    auto M = torch::randn({R, V}), y = torch::randn({N, V, C});
    const auto got = mixNodes(M, y);
    ASSERT_EQ(got.sizes(), (std::vector<int64_t>{N, R, C}));
    EXPECT_LT(maxRelative(got, torch::matmul(M, y)), 1e-5f) << N << " " << R << " " << V << " " << C;
  }
}

// Weights made under inference mode (the bench loads models there) have no version counter:
// packing and running them works.
TEST(PackedLinear, PacksInferenceTensors) {
  c10::InferenceMode inference;
  torch::nn::Linear l(32, 16);
  const PackedLinear p = packLinear(l, Activation::Relu, Products::Packed);
  auto x = torch::randn({5, 32});
  EXPECT_EQ(p.usable(l->weight, x), packedProductsAvailable());
  EXPECT_LT(maxRelative(runLinear(l, p, x, Activation::Relu), torch::relu(l->forward(x))), 1e-5f);
}

}  // namespace
}  // namespace mocha::nn
