#include "mocha/core/motion_ops.h"

#include <gtest/gtest.h>

#include <cmath>

#include "mocha/core/error.h"
#include "test_util.h"

namespace mocha {
namespace {

SkeletonMap mochaMap(const Skeleton& sk) { return mapSkeleton(findProfile("mocha24"), sk, "test"); }

TEST(MotionOps, FkVelocitiesMatchFiniteDifferences) {
  Motion m = test::syntheticMotion(test::mochaSkeleton(), 120, 60);
  const int J = m.joints(), n = m.frames;
  const double dt = m.frame_time;
  std::vector<Vec3> lvel(size_t(n) * J), lang(size_t(n) * J);
  for (int j = 0; j < J; ++j) {
    centralVelocities(m.positions.data() + j, n, J, dt, lvel.data() + j);
    centralAngularVelocities(m.rotations.data() + j, n, J, dt, lang.data() + j);
  }
  std::vector<Vec3> gp0, gp1, gp2;
  std::vector<Quat> gr0, gr1, gr2;
  PoseVel pv;
  double worst_v = 0, worst_w = 0, scale = 0;
  for (int f = 10; f < n - 10; f += 5) {
    forwardKinematics(m, f - 1, gp0, gr0);
    forwardKinematics(m, f, gp1, gr1);
    forwardKinematics(m, f + 1, gp2, gr2);
    forwardKinematicsVel(m.skeleton.parents, &m.positions[size_t(f) * J], &m.rotations[size_t(f) * J],
                         &lvel[size_t(f) * J], &lang[size_t(f) * J], pv);
    for (int j = 0; j < J; ++j) {
      EXPECT_LT(length(pv.pos[j] - gp1[j]), 1e-12);
      Vec3 fd = (gp2[j] - gp0[j]) / (2 * dt);
      Vec3 fw = (toRotationVector(gr2[j] * gr1[j].conjugate()) + toRotationVector(gr1[j] * gr0[j].conjugate())) / (2 * dt);
      worst_v = std::max(worst_v, length(pv.vel[j] - fd));
      worst_w = std::max(worst_w, length(pv.ang[j] - fw));
      scale = std::max(scale, length(fd));
    }
  }
  EXPECT_GT(scale, 0.5);        // the motion really moves
  // Both are second-order accurate: they agree to a few percent of the fastest joint's speed.
  EXPECT_LT(worst_v, 0.03 * scale) << "fastest joint " << scale << " m/s";
  EXPECT_LT(worst_w, 0.05);
}

TEST(MotionOps, VelocityEndpointsExtrapolate) {
  std::vector<Vec3> p, v(6);
  for (int t = 0; t < 6; ++t) p.push_back({double(t * t), 0, 0});
  centralVelocities(p.data(), 6, 1, 1.0, v.data());
  EXPECT_NEAR(v[2].x, 4.0, 1e-12);                  // (9 - 1) / 2
  EXPECT_NEAR(v[0].x, v[1].x - (v[3].x - v[2].x), 1e-12);
  EXPECT_NEAR(v[5].x, 2 * v[4].x - v[3].x, 1e-12);
}

TEST(MotionOps, SavitzkyGolayKeepsCubicsAndKnownWeights) {
  // Window 5, order 2: (-3, 12, 17, 12, -3) / 35.
  auto w = savgolWeights(5, 2, 2);
  const double expect[5] = {-3, 12, 17, 12, -3};
  for (int i = 0; i < 5; ++i) EXPECT_NEAR(w[i], expect[i] / 35.0, 1e-12);
  std::vector<Vec3> v;
  for (int t = 0; t < 50; ++t) {
    double x = t * 0.1;
    v.push_back({1 + x - 2 * x * x + 0.5 * x * x * x, std::sin(0.0 * x), 3.0});
  }
  std::vector<Vec3> s = v;
  savgolFilter(s, 15, 3);
  for (int t = 0; t < 50; ++t) EXPECT_NEAR(s[t].x, v[t].x, 1e-9) << t;  // edges included ('interp')
  // Noise is reduced.
  std::vector<Vec3> noisy;
  for (int t = 0; t < 200; ++t) noisy.push_back({(t % 2) ? 1.0 : -1.0, 0, 0});
  savgolFilter(noisy, 31, 3);
  EXPECT_LT(std::abs(noisy[100].x), 0.1);
}

TEST(MotionOps, PelvisReferenceFrameFollowsHipsAndFacing) {
  Motion m = test::syntheticMotion(test::mochaSkeleton(), 60, 60);
  // Turn the whole motion by 90 degrees: the facing turns with it.
  const Quat turn = quatFromAxisAngle({0, 1, 0}, kPi / 2);
  Motion t = m;
  for (int f = 0; f < m.frames; ++f) {
    t.rotation(f, 0) = turn * m.rotation(f, 0);
    t.position(f, 0) = turn.rotate(m.position(f, 0));
  }
  SkeletonMap map = mochaMap(m.skeleton);
  RootTrack a = computeReferenceFrames(m, map, {});
  RootTrack b = computeReferenceFrames(t, map, {});
  for (int f = 0; f < m.frames; f += 11) {
    EXPECT_NEAR(a.pos[f].x, m.position(f, 0).x, 1e-12);
    EXPECT_NEAR(a.pos[f].y, 0.0, 1e-12);
    EXPECT_LT(angleBetween(b.rot[f], turn * a.rot[f]), 1e-9);
    // Pure yaw.
    Vec3 up = a.rot[f].rotate(Vec3{0, 1, 0});
    EXPECT_NEAR(up.y, 1.0, 1e-12);
  }
  // Rest pose faces +Z: identity root.
  Motion rest = m;
  rest.resize(3);
  RootTrack r = computeReferenceFrames(rest, map, {});
  EXPECT_LT(angleBetween(r.rot[0], Quat{}), 1e-12);
}

TEST(MotionOps, CausalReferenceFrameIsCausalAndMatchesStreaming) {
  Motion m = test::syntheticMotion(test::mochaSkeleton(), 90, 60);
  SkeletonMap map = mochaMap(m.skeleton);
  ReferenceOptions opt;
  opt.mode = ReferenceMode::Smoothed;
  opt.causal = true;
  RootTrack full = computeReferenceFrames(m, map, opt);
  Motion cut = m;
  cut.frames = 50;
  cut.rotations.resize(size_t(50) * m.joints());
  cut.positions.resize(size_t(50) * m.joints());
  RootTrack part = computeReferenceFrames(cut, map, opt);
  for (int f = 0; f < 50; ++f) {
    EXPECT_LT(length(full.pos[f] - part.pos[f]), 1e-12);
    EXPECT_LT(angleBetween(full.rot[f], part.rot[f]), 1e-12);
  }
  CausalReferenceFrame live(map, opt, m.fps());
  std::vector<Vec3> gp;
  std::vector<Quat> gr;
  for (int f = 0; f < m.frames; ++f) {
    forwardKinematics(m, f, gp, gr);
    Vec3 p;
    Quat q;
    live.push(gp, p, q);
    EXPECT_LT(length(p - full.pos[f]), 1e-12);
    EXPECT_LT(angleBetween(q, full.rot[f]), 1e-12);
  }
  // The non-causal smoothed frames stay close to the causal ones on smooth motion.
  opt.causal = false;
  RootTrack smooth = computeReferenceFrames(m, map, opt);
  EXPECT_LT(length(smooth.pos[45] - full.pos[45]), 0.05);
}

TEST(MotionOps, ResampleKeepsDurationAndSamples) {
  Motion m = test::syntheticMotion(test::mochaSkeleton(), 31, 30);
  Motion r = resampleMotion(m, 60);
  EXPECT_EQ(r.frames, 61);
  EXPECT_NEAR(r.duration(), m.duration(), 1e-9);
  for (int f = 0; f < m.frames; ++f)
    for (int j = 0; j < m.joints(); ++j) {
      EXPECT_LT(angleBetween(r.rotation(2 * f, j), m.rotation(f, j)), 1e-9);
      EXPECT_LT(length(r.position(2 * f, j) - m.position(f, j)), 1e-12);
    }
  // Midpoints are slerps.
  EXPECT_LT(angleBetween(r.rotation(3, 5), slerp(m.rotation(1, 5), m.rotation(2, 5), 0.5)), 1e-9);
  Motion d = resampleMotion(m, 10);
  EXPECT_EQ(d.frames, 11);
  EXPECT_THROW(resampleMotion(m, 0), Error);
}

}  // namespace
}  // namespace mocha
