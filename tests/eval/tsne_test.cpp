#include "mocha/eval/tsne.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <random>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "test_util.h"

namespace mocha::eval {
namespace {

// Three Gaussian blobs in 40-D, 40 points each, centres 6 standard deviations apart.
std::vector<float> blobs(std::vector<int>& label) {
  std::mt19937 rng(3);
  std::normal_distribution<float> g;
  const int dims = 40;
  std::vector<float> v;
  for (int b = 0; b < 3; ++b)
    for (int i = 0; i < 40; ++i) {
      for (int c = 0; c < dims; ++c) v.push_back(g(rng) + (c == b ? 6.f : 0.f));
      label.push_back(b);
    }
  return v;
}

TEST(Tsne, KeepsSeparatedClustersApartAndIsDeterministic) {
  std::vector<int> label;
  const auto x = blobs(label);
  TsneOptions o;
  o.iterations = 500;
  const auto y = tsne(x, 40, o);
  ASSERT_EQ(y.size(), label.size() * 2);
  // Every point's nearest neighbour in the plane belongs to its own cluster.
  int agree = 0;
  for (size_t i = 0; i < label.size(); ++i) {
    double best = INFINITY;
    size_t nn = i;
    for (size_t j = 0; j < label.size(); ++j) {
      if (j == i) continue;
      const double d = std::hypot(y[2 * i] - y[2 * j], y[2 * i + 1] - y[2 * j + 1]);
      if (d < best) best = d, nn = j;
    }
    agree += label[nn] == label[i];
  }
  EXPECT_EQ(agree, int(label.size()));
  EXPECT_EQ(tsne(x, 40, o), y);
}

TEST(Tsne, BadInputIsRefused) {
  EXPECT_THROW(tsne(std::vector<float>(9, 1.f), 4), Error);  // not rows of 4
  EXPECT_THROW(tsne(std::vector<float>(6, 1.f), 2), Error);  // 3 points
  std::vector<float> x(40, 1.f);
  x[5] = NAN;
  EXPECT_THROW(tsne(x, 4), Error);
}

TEST(Tsne, ScatterPlotHasEveryPointTheLegendAndTheHighlights) {
  const std::string dir = test::tempDir("tsne");
  const std::vector<double> xy = {0, 0, 1, 0, 0, 1, 1, 1};
  writeScatterSvg(dir + "/s.svg", xy, {0, 0, 1, 1}, {"ogre", "elderly"}, {{2, "source"}, {3, "output"}}, "context <space>");
  const std::string svg = readFile(dir + "/s.svg");
  size_t circles = 0;
  for (size_t at = svg.find("<circle"); at != std::string::npos; at = svg.find("<circle", at + 1)) ++circles;
  EXPECT_EQ(circles, 4u + 2u + 2u);  // points, highlight rings, legend marks
  EXPECT_NE(svg.find(">source<"), std::string::npos);
  EXPECT_NE(svg.find(">elderly<"), std::string::npos);
  EXPECT_NE(svg.find("context &lt;space&gt;"), std::string::npos);
  EXPECT_THROW(writeScatterSvg(dir + "/t.svg", xy, {0, 1}, {"a"}, {}, "x"), Error);
  EXPECT_THROW(writeScatterSvg(dir + "/t.svg", xy, {0, 0, 0, 0}, {"a"}, {{9, "x"}}, "x"), Error);
  EXPECT_FALSE(std::filesystem::exists(dir + "/t.svg"));
}

}  // namespace
}  // namespace mocha::eval
