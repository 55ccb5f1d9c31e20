#include "mocha/runtime/motion_ops.h"

#include <gtest/gtest.h>

#include <cmath>

#include "mocha/runtime/error.h"
#include "test_util.h"

namespace mocha {
namespace {

SkeletonMap mochaMap(const Skeleton& sk) { return mapSkeleton(findProfile("mocha24"), sk, "test"); }

// The same motion on a skeleton whose rest frames are turned by C_j per joint (as Bandai's bones
// lie along local +X on the left and -X on the right): offsets C_p o, local rotations
// C_p q C_j^-1, root q C_0^-1, End Sites C_j e. Global positions are unchanged.
Motion reorientRest(const Motion& m, const std::vector<Quat>& C) {
  Motion out = m;
  for (int j = 1; j < m.joints(); ++j) out.skeleton.offsets[j] = C[m.skeleton.parents[j]].rotate(m.skeleton.offsets[j]);
  for (int j = 0; j < m.joints(); ++j) out.skeleton.end_sites[j] = C[j].rotate(m.skeleton.end_sites[j]);
  for (int f = 0; f < m.frames; ++f)
    for (int j = 0; j < m.joints(); ++j) {
      const int p = m.skeleton.parents[j];
      if (p < 0) {
        out.rotation(f, j) = m.rotation(f, j) * C[j].conjugate();
      } else {
        out.rotation(f, j) = C[p] * m.rotation(f, j) * C[j].conjugate();
        out.position(f, j) = C[p].rotate(m.position(f, j));
      }
    }
  return out;
}

Motion reorientRest(const Motion& m, const Quat& C) { return reorientRest(m, std::vector<Quat>(size_t(m.joints()), C)); }

// Per-joint rest frames like Bandai's: everything turned by C, right-side joints also by a half
// turn about Y so that their bones point the other way.
std::vector<Quat> bandaiLikeFrames(const Skeleton& sk) {
  const Quat C = quatFromAxisAngle({0, 0, 1}, -kPi / 2);
  std::vector<Quat> v;
  for (const auto& n : sk.names) v.push_back(n.rfind("Right", 0) == 0 ? C * quatFromAxisAngle({0, 1, 0}, kPi) : C);
  return v;
}

Motion concat(const Motion& a, const Motion& b) {
  Motion m = a;
  m.frames = a.frames + b.frames;
  m.rotations.insert(m.rotations.end(), b.rotations.begin(), b.rotations.end());
  m.positions.insert(m.positions.end(), b.positions.begin(), b.positions.end());
  return m;
}

double frobeniusL1(const Mat3& a, const Mat3& b) {
  double s = 0;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) s += std::abs(a.m[i][j] - b.m[i][j]);
  return s;
}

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

TEST(MotionOps, MirrorTwiceIsIdentityAndReflectsPositions) {
  Motion base = test::syntheticMotion(test::mochaSkeleton(), 40, 30);
  const Quat turn = quatFromAxisAngle({0, 0, 1}, kPi / 2), turn2 = quatFromAxisAngle({0, 1, 0}, kPi / 2) * turn;
  for (int variant = 0; variant < 4; ++variant) {
    Motion m = variant == 0 ? base
             : variant == 1 ? reorientRest(base, turn)
             : variant == 2 ? reorientRest(base, turn2)
                            : reorientRest(base, bandaiLikeFrames(base.skeleton));
    SkeletonMap map = mochaMap(m.skeleton);
    map.skeleton = m.skeleton;
    const MirrorFrames fr = detectMirrorFrames(map, {&m});
    for (int j = 0; j < m.joints(); ++j) EXPECT_NEAR(fr.A[j].determinant(), -1.0, 1e-12);
    Motion once = mirrorMotion(m, map, fr);
    Motion twice = mirrorMotion(once, map, fr);
    std::vector<Vec3> g, gm;
    std::vector<Quat> r, rm;
    for (int f = 0; f < m.frames; ++f) {
      for (int j = 0; j < m.joints(); ++j) {
        EXPECT_LT(angleBetween(twice.rotation(f, j), m.rotation(f, j)), 1e-9);
        EXPECT_LT(length(twice.position(f, j) - m.position(f, j)), 1e-12);
      }
      forwardKinematics(m, f, g, r);
      forwardKinematics(once, f, gm, rm);
      for (int j = 0; j < m.joints(); ++j) {
        Vec3 p = g[map.mirror_of[j]];
        p.x = -p.x;
        EXPECT_LT(length(gm[j] - p), 1e-9) << "variant " << variant << " joint " << j;
      }
    }
    // The mirrored skeleton is the skeleton (it is symmetric).
    for (int j = 1; j < m.joints(); ++j) EXPECT_LT(length(once.skeleton.offsets[j] - m.skeleton.offsets[j]), 1e-9) << j;
    // The mirrored facing is the x-negated facing.
    RootTrack a = computeReferenceFrames(m, map, {}), b = computeReferenceFrames(once, map, {});
    Vec3 fa = a.rot[5].rotate(Vec3{0, 0, 1}), fb = b.rot[5].rotate(Vec3{0, 0, 1});
    EXPECT_NEAR(fb.x, -fa.x, 1e-9);
    EXPECT_NEAR(fb.z, fa.z, 1e-9);
  }
}

TEST(MotionOps, MirrorFramesCommuteWithRestFrames) {
  // On the T-pose skeleton the mirror is the classic one (A = diag(-1, 1, 1) for every joint).
  // On a skeleton with Bandai-like rest frames, mirroring must give the same motion as mirroring
  // on the T-pose skeleton and then changing the rest frames: that pins down each bone's twist.
  Motion half = test::syntheticMotion(test::mochaSkeleton(), 60, 30, 9);
  SkeletonMap map = mochaMap(half.skeleton);
  const MirrorFrames classic = detectMirrorFrames(map, {&half});
  for (int j = 0; j < half.joints(); ++j) EXPECT_LT(frobeniusL1(classic.A[j], Mat3::diagonal(-1, 1, 1)), 1e-12) << j;
  // A clip whose left and right sides move alike (the motion followed by its mirror image).
  Motion sym = concat(half, mirrorMotion(half, map, classic));
  const std::vector<Quat> C = bandaiLikeFrames(sym.skeleton);
  Motion odd = reorientRest(sym, C);
  SkeletonMap odd_map = map;
  odd_map.skeleton = odd.skeleton;
  const MirrorFrames fr = detectMirrorFrames(odd_map, {&odd});
  Motion a = mirrorMotion(odd, odd_map, fr);
  Motion b = reorientRest(mirrorMotion(sym, map, classic), C);
  for (int f = 0; f < sym.frames; f += 7)
    for (int j = 0; j < sym.joints(); ++j) EXPECT_LT(angleBetween(a.rotation(f, j), b.rotation(f, j)), 1e-9) << "joint " << j;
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

TEST(MotionOps, BoneScaleLengthensOnlyTheChosenBones) {
  Motion m = test::syntheticMotion(test::mochaSkeleton(), 5, 30);
  SkeletonMap map = mochaMap(m.skeleton);
  BoneScale s;
  s.per_joint.assign(size_t(m.joints()), 1.0);
  const int hand = m.skeleton.find("LeftHand"), fore = m.skeleton.find("LeftForeArm");
  s.per_joint[fore] = 2.0;  // forearm twice as long, like the paper's Ogre
  Motion o = scaleBones(m, map, s);
  std::vector<Vec3> g, go;
  std::vector<Quat> r, ro;
  forwardKinematics(m, 3, g, r);
  forwardKinematics(o, 3, go, ro);
  EXPECT_NEAR(length(go[hand] - go[fore]), 2 * length(g[hand] - g[fore]), 1e-9);
  EXPECT_NEAR(length(go[10] - go[9]), length(g[10] - g[9]), 1e-9);
  EXPECT_NEAR(go[0].y, g[0].y, 1e-12);  // legs unchanged: hips height unchanged
  // Scaling everything by 1.5 scales the root trajectory too.
  Motion big = scaleBones(m, map, BoneScale{1.5, {}});
  EXPECT_NEAR(big.position(4, 0).z, 1.5 * m.position(4, 0).z, 1e-9);
}

}  // namespace
}  // namespace mocha
