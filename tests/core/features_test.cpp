#include "mocha/core/features.h"

#include <gtest/gtest.h>

#include <cmath>

#include "test_util.h"

namespace mocha {
namespace {

struct Fixture {
  Motion motion = test::syntheticMotion(test::mochaSkeleton(), 150, 60);
  SkeletonMap map = mapSkeleton(findProfile("mocha24"), motion.skeleton, "test");
  FeatureOptions opt;
};

TEST(Features, ShapesAndChannelLayout) {
  Fixture fx;
  ClipFrames c = buildClipFrames(fx.motion, fx.map, fx.opt);
  EXPECT_EQ(c.bones, 25);
  EXPECT_EQ(c.parents[1], 0);
  EXPECT_EQ(c.parents[2], 1);
  WindowFeatures w;
  computeWindow(c, 100, 60, w);
  EXPECT_EQ(w.X.size(), size_t(60 * 24 * 15));
  EXPECT_EQ(w.Y.size(), w.X.size());
  EXPECT_EQ(w.root.size(), size_t(60 * 6));
  for (float v : w.X) ASSERT_TRUE(std::isfinite(v));
  for (float v : w.Y) ASSERT_TRUE(std::isfinite(v));
  // Pelvis reference frame: at the current frame the hips sit above the root, facing +Z.
  const float* hips = &w.X[(59 * 24 + 0) * 15];
  EXPECT_NEAR(hips[0], 0.0, 1e-5);
  EXPECT_NEAR(hips[2], 0.0, 1e-5);
  EXPECT_NEAR(hips[1], fx.motion.position(100, 0).y, 1e-5);
  // Y of a non-hip joint carries the bone offset.
  const float* knee = &w.Y[(10 * 24 + 2) * 15];
  EXPECT_NEAR(knee[1], -0.42, 1e-6);
  // Hips in Y equal hips in X.
  for (int ch = 0; ch < 9; ++ch) EXPECT_NEAR(w.Y[(30 * 24) * 15 + ch], w.X[(30 * 24) * 15 + ch], 1e-6);
}

TEST(Features, YThroughForwardKinematicsReproducesX) {
  Fixture fx;
  for (ReferenceMode mode : {ReferenceMode::Pelvis, ReferenceMode::Smoothed}) {
    fx.opt.reference.mode = mode;
    ClipFrames c = buildClipFrames(fx.motion, fx.map, fx.opt);
    WindowFeatures w;
    computeWindow(c, 120, 60, w);
    std::vector<float> x(w.X.size());
    xFromY(w.Y.data(), 60, networkParents(c), x.data());
    double worst = 0;
    for (int t = 0; t < 60; ++t)
      for (int j = 0; j < 24; ++j)
        for (int ch = 0; ch < 9; ++ch) {
          size_t i = (size_t(t) * 24 + j) * 15 + ch;
          worst = std::max(worst, double(std::abs(x[i] - w.X[i])));
        }
    EXPECT_LT(worst, 1e-4);
  }
}

TEST(Features, VelocitiesAgreeWithFiniteDifferences) {
  Fixture fx;
  ClipFrames c = buildClipFrames(fx.motion, fx.map, fx.opt);
  WindowFeatures w;
  computeWindow(c, 120, 60, w);
  const double fps = 60;
  double worst_x = 0, worst_y = 0, fastest = 0;
  for (int t = 2; t < 58; ++t)
    for (int j = 0; j < 24; ++j)
      for (int a = 0; a < 3; ++a) {
        auto at = [&](const std::vector<float>& A, int tt, int ch) { return A[(size_t(tt) * 24 + j) * 15 + ch]; };
        double fdx = (at(w.X, t + 1, a) - at(w.X, t - 1, a)) * fps / 2;
        double fdy = (at(w.Y, t + 1, a) - at(w.Y, t - 1, a)) * fps / 2;
        worst_x = std::max(worst_x, std::abs(fdx - at(w.X, t, 9 + a)));
        worst_y = std::max(worst_y, std::abs(fdy - at(w.Y, t, 9 + a)));
        fastest = std::max(fastest, std::abs(fdx));
      }
  EXPECT_GT(fastest, 0.5);
  EXPECT_LT(worst_x, 0.03 * fastest);
  EXPECT_LT(worst_y, 1e-3);  // recomputed inside the window by exactly this rule
}

TEST(Features, RootVelocityOfAStraightWalk) {
  Fixture fx;
  Motion m = fx.motion;
  for (int f = 0; f < m.frames; ++f) {
    m.position(f, 0) = {0, 0.9, 1.5 * f / 60.0};
    m.rotation(f, 0) = Quat{};
  }
  ClipFrames c = buildClipFrames(m, fx.map, fx.opt);
  WindowFeatures w;
  computeWindow(c, 80, 60, w);
  for (int t = 0; t < 60; t += 13) {
    EXPECT_NEAR(w.root[t * 6 + 2], 1.5, 1e-4);  // forward speed in the root's frame
    EXPECT_NEAR(w.root[t * 6 + 0], 0.0, 1e-4);
    EXPECT_NEAR(w.root[t * 6 + 4], 0.0, 1e-4);  // no turning
  }
  // Earlier frames are behind the current root: negative z.
  EXPECT_LT(w.X[(0 * 24) * 15 + 2], -0.9);
}

TEST(Features, PaddingRepeatsTheFirstFrame) {
  Fixture fx;
  ClipFrames c = buildClipFrames(fx.motion, fx.map, fx.opt);
  WindowFeatures w;
  computeWindow(c, 5, 60, w);
  // Frames 0..54 of the window are all clip frame 0.
  for (int ch = 0; ch < 15; ++ch) EXPECT_EQ(w.X[(0 * 24 + 3) * 15 + ch], w.X[(54 * 24 + 3) * 15 + ch]);
  EXPECT_NE(w.X[(54 * 24 + 3) * 15], w.X[(59 * 24 + 3) * 15]);
}

TEST(Features, PlantedFootIsInContact) {
  Fixture fx;
  Motion m = fx.motion;
  // Freeze everything: both toes still.
  for (int f = 0; f < m.frames; ++f)
    for (int j = 0; j < m.joints(); ++j) {
      m.rotation(f, j) = fx.motion.rotation(0, j);
      m.position(f, j) = fx.motion.position(0, j);
    }
  // Then slide the whole body sideways fast during frames 60..90.
  for (int f = 60; f < m.frames; ++f) m.position(f, 0).x += 2.0 * (std::min(f, 90) - 60) / 60.0;
  ClipFrames c = buildClipFrames(m, fx.map, fx.opt);
  EXPECT_EQ(c.contacts[20 * 2], 1);
  EXPECT_EQ(c.contacts[20 * 2 + 1], 1);
  EXPECT_EQ(c.contacts[75 * 2], 0);
  EXPECT_EQ(c.contacts[120 * 2 + 1], 1);
}

}  // namespace
}  // namespace mocha
