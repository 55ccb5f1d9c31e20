#include "mocha/eval/metrics.h"

#include <gtest/gtest.h>

#include <random>

#include "mocha/core/error.h"
#include "test_util.h"

namespace mocha::eval {
namespace {

std::vector<float> gaussianSamples(int n, int dim, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> g;
  std::vector<float> v(size_t(n) * dim);
  for (auto& x : v) x = g(rng);
  return v;
}

TEST(Metrics, FrechetDistanceOfIdenticalSetsIsZero) {
  const auto a = gaussianSamples(500, 8, 1);
  EXPECT_NEAR(frechetDistance(a, a, 8), 0.0, 1e-6);
}

TEST(Metrics, FrechetDistanceOfShiftedAndScaledSetsHasTheClosedForm) {
  const int n = 400, dim = 6;
  const auto a = gaussianSamples(n, dim, 2);
  // A shift moves only the means: the distance is |shift|^2.
  std::vector<float> b = a;
  for (int i = 0; i < n; ++i)
    for (int d = 0; d < dim; ++d) b[size_t(i) * dim + d] += float(0.5 * (d + 1));
  double shift2 = 0;
  for (int d = 0; d < dim; ++d) shift2 += 0.25 * (d + 1) * (d + 1);
  EXPECT_NEAR(frechetDistance(a, b, dim), shift2, 1e-4);
  // Doubling: S_b = 4 S_a, so the trace term is tr(S_a) and the mean term |mu_a|^2.
  std::vector<float> c = a;
  for (auto& x : c) x *= 2;
  double mean2 = 0, trace = 0;
  for (int d = 0; d < dim; ++d) {
    double m = 0, s = 0;
    for (int i = 0; i < n; ++i) m += a[size_t(i) * dim + d];
    m /= n;
    for (int i = 0; i < n; ++i) s += (a[size_t(i) * dim + d] - m) * (a[size_t(i) * dim + d] - m);
    mean2 += m * m;
    trace += s / (n - 1);
  }
  EXPECT_NEAR(frechetDistance(a, c, dim), mean2 + trace, 1e-4);
  EXPECT_THROW(frechetDistance(std::vector<float>(6), a, dim), Error);  // one sample
}

Motion standing(int frames, double speed) {
  Motion m = test::syntheticMotion(test::mochaSkeleton(), frames, 60, 1);
  for (int f = 0; f < frames; ++f) {
    for (int j = 0; j < m.joints(); ++j) m.rotation(f, j) = Quat{};
    m.position(f, 0) = Vec3{0, m.skeleton.offsets[0].y, speed * f / 60.0};
  }
  return m;
}

TEST(Metrics, SlidingFeetCountAsSkatingAndStandingFeetDoNot) {
  const SkeletonMap map = mapSkeleton(findProfile("mocha24"), test::mochaSkeleton(), "t");
  EXPECT_NEAR(plausibility(standing(60, 1.0), map).skate_ratio, 1.0, 1e-12);  // the whole body glides at 1 m/s
  EXPECT_EQ(plausibility(standing(60, 0.0), map).skate_ratio, 0.0);
  EXPECT_EQ(plausibility(standing(60, 0.1), map).skate_ratio, 0.0);  // slower than the threshold
}

TEST(Metrics, OneFrameBelowTheFloorDoesNotMoveTheFloor) {
  // A glide at 1 m/s whose body drops 6 cm for one frame: the floor is the median lower toe, so
  // every frame still slides (with the lowest toe as the floor, only the dip would).
  const SkeletonMap map = mapSkeleton(findProfile("mocha24"), test::mochaSkeleton(), "t");
  Motion m = standing(60, 1.0);
  m.position(30, 0).y -= 0.06;
  EXPECT_NEAR(plausibility(m, map).skate_ratio, 1.0, 1e-12);
  // Lifted 6 cm for the last third, the toes are off the floor there: only the moves that end on
  // it count (39 of the 59).
  Motion lifted = standing(60, 1.0);
  for (int f = 40; f < 60; ++f) lifted.position(f, 0).y += 0.06;
  EXPECT_NEAR(plausibility(lifted, map).skate_ratio, 39.0 / 59.0, 1e-12);
}

TEST(Metrics, JerkBoneLengthAndRootDeviation) {
  const SkeletonMap map = mapSkeleton(findProfile("mocha24"), test::mochaSkeleton(), "t");
  // Constant velocity: no jerk. Position t^3 (m): jerk 6 m/s^3 at every joint.
  EXPECT_NEAR(plausibility(standing(30, 1.0), map).jerk, 0.0, 1e-6);
  Motion cubic = standing(30, 0.0);
  for (int f = 0; f < cubic.frames; ++f) {
    const double t = f / 60.0;
    cubic.position(f, 0).x = t * t * t;
  }
  EXPECT_NEAR(plausibility(cubic, map).jerk, 6.0, 1e-3);
  // Bones on the target skeleton: no error; a 1.1x target: 10 % of the mean bone length.
  Skeleton bigger = cubic.skeleton;
  double mean_bone = 0;
  for (int j = 1; j < bigger.size(); ++j) {
    mean_bone += length(bigger.offsets[j]);
    bigger.offsets[j] = bigger.offsets[j] * 1.1;
  }
  mean_bone /= bigger.size() - 1;
  EXPECT_NEAR(plausibility(cubic, map, {}, &cubic.skeleton).bone_length_cm, 0.0, 1e-6);
  EXPECT_NEAR(plausibility(cubic, map, {}, &bigger).bone_length_cm, 10.0 * mean_bone, 1e-6);
  // Root deviation: the same path gives 0; a path shifted sideways by 2 cm more each frame grows.
  const Motion a = standing(20, 1.0);
  EXPECT_NEAR(plausibility(a, map, {}, nullptr, &a).root_deviation_cm, 0.0, 1e-9);
  Motion b = a;
  for (int f = 0; f < b.frames; ++f) b.position(f, 0).x += 0.02 * f;
  EXPECT_NEAR(plausibility(b, map, {}, nullptr, &a).root_deviation_cm, 2.0 * (b.frames - 1) / 2.0, 1e-6);
}

}  // namespace
}  // namespace mocha::eval
