#include "mocha/runtime/nn/packed_linear.h"

#include <gtest/gtest.h>

#include <cstdio>

namespace mocha::nn {
namespace {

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
