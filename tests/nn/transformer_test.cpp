#include "mocha/nn/transformer.h"

#include <gtest/gtest.h>

#include <cmath>

namespace mocha::nn {
namespace {

TEST(Transformer, TokenInstanceNormUsesTheUnbiasedStd) {
  auto x = torch::tensor({1.f, 2.f, 3.f, 4.f}).view({1, 4, 1});
  auto y = tokenInstanceNorm(x);
  // mean 2.5, unbiased std sqrt(5/3).
  EXPECT_NEAR(y[0][0][0].item<float>(), -1.5 / (std::sqrt(5.0 / 3.0) + 1e-5), 1e-6);
}

}  // namespace
}  // namespace mocha::nn
