#include "mocha/nn/character_model.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace mocha::nn {
namespace {

// The nearest key by brute force, against the search with and without precomputed key norms.
TEST(NearestRows, FindsTheNearestKeyWithOrWithoutPrecomputedNorms) {
  torch::manual_seed(3);
  const auto keys = torch::randn({500, 64});
  const auto queries = torch::randn({20, 64});
  const auto norms = squaredRowNorms(keys);
  ASSERT_EQ(norms.size(0), 500);
  const auto a = nearestRows(keys, queries), b = nearestRows(keys, norms, queries);
  for (int64_t q = 0; q < queries.size(0); ++q) {
    const int64_t truth = (keys - queries[q]).pow(2).sum(1).argmin().item<int64_t>();
    EXPECT_EQ(a[q].item<int64_t>(), truth);
    EXPECT_EQ(b[q].item<int64_t>(), truth);
  }
  // A query equal to a key finds that key.
  EXPECT_EQ(nearestRows(keys, norms, keys.narrow(0, 123, 1))[0].item<int64_t>(), 123);
}

}  // namespace
}  // namespace mocha::nn
