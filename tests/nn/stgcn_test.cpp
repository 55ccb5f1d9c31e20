#include "mocha/nn/stgcn.h"

#include <gtest/gtest.h>

#include "mocha/core/error.h"

namespace mocha::nn {
namespace {

TEST(Stgcn, ReflectPaddingAndNodeMixingOrderMatchLibtorch) {
  torch::NoGradGuard ng;
  auto x = torch::randn({2, 3, 7, 4});
  for (int p : {1, 2, 3})
    EXPECT_TRUE(torch::equal(reflectPadTime(x, p), torch::reflection_pad2d(x, {0, 0, p, p})));
  EXPECT_THROW(reflectPadTime(x, 7), Error);
  // The graph conv gives the same function whichever side it mixes the nodes on (Cin < Cout
  // mixes first): both against "nkctv,kvw->nctw" written out.
  GraphSlices g;
  g.slices = 2;
  g.nodes = 4;
  g.A.resize(2 * 4 * 4);
  for (size_t i = 0; i < g.A.size(); ++i) g.A[i] = float((i * 7) % 5) / 5.f;
  for (auto [cin, cout] : {std::pair{3, 5}, std::pair{5, 3}}) {
    SpatialConv conv(cin, cout, g);
    auto in = torch::randn({2, cin, 7, 4});
    auto y = torch::conv2d(in, conv->conv->weight, conv->conv->bias).view({2, 2, cout, 7, 4});
    auto want = torch::einsum("nkctv,kvw->nctw", {y, conv->A});
    EXPECT_LT((conv->forward(in) - want).abs().max().item<float>(), 1e-5f) << cin << " -> " << cout;
  }
}

}  // namespace
}  // namespace mocha::nn
