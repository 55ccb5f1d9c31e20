#include "mocha/data/augment.h"

#include <gtest/gtest.h>

#include <cmath>

#include "mocha/core/error.h"
#include "mocha/core/features.h"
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

struct FeatureFixture {
  Motion motion = test::syntheticMotion(test::mochaSkeleton(), 150, 60);
  SkeletonMap map = mapSkeleton(findProfile("mocha24"), motion.skeleton, "test");
  FeatureOptions opt;
};

TEST(Augment, MirrorTwiceIsIdentityAndReflectsPositions) {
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

TEST(Augment, MirrorFramesCommuteWithRestFrames) {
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

TEST(Augment, BoneScaleLengthensOnlyTheChosenBones) {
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

TEST(Augment, MirroredFeaturesMirrorBack) {
  FeatureFixture fx;
  const MirrorFrames fr = detectMirrorFrames(fx.map, {&fx.motion});
  Motion twice = mirrorMotion(mirrorMotion(fx.motion, fx.map, fr), fx.map, fr);
  WindowFeatures a, b;
  computeWindow(buildClipFrames(fx.motion, fx.map, fx.opt), 90, 60, a);
  computeWindow(buildClipFrames(twice, fx.map, fx.opt), 90, 60, b);
  for (size_t i = 0; i < a.X.size(); ++i) ASSERT_NEAR(a.X[i], b.X[i], 1e-5);
}

}  // namespace
}  // namespace mocha
