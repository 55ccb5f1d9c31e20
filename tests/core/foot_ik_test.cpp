#include "mocha/core/foot_ik.h"

#include <gtest/gtest.h>

#include "test_util.h"

namespace mocha {
namespace {

void globalPositions(const Skeleton& sk, const std::vector<Quat>& rot, const std::vector<Vec3>& pos, std::vector<Vec3>& gp) {
  std::vector<Quat> gr(sk.size());
  gp.resize(sk.size());
  for (int j = 0; j < sk.size(); ++j) {
    const int p = sk.parents[j];
    gr[j] = p < 0 ? rot[j] : gr[p] * rot[j];
    gp[j] = p < 0 ? pos[j] : gr[p].rotate(pos[j]) + gp[p];
  }
}

TEST(FootIk, TwoBoneIkReachesAReachableTarget) {
  // Hip -> knee -> heel, a slightly bent leg.
  const Vec3 a{0, 1, 0}, b{0, 0.5, 0.05}, c{0, 0, 0};
  Quat a_lr, b_lr;  // identity: local = global here
  const Vec3 target{0.1, 0.15, 0.1};
  twoBoneIk(a, b, c, target, Vec3{0, 0, 1}, Quat{}, Quat{}, a_lr, b_lr, 0.0);
  // FK of the chain with the new rotations.
  const Vec3 knee = a + a_lr.rotate(b - a);
  const Vec3 heel = knee + (a_lr * b_lr).rotate(c - b);
  EXPECT_LT(length(heel - target), 1e-6);
  EXPECT_NEAR(length(knee - a), length(b - a), 1e-9);  // bone lengths kept
}

TEST(FootIk, ALockedToeStaysPutWhileTheBodySlidesAndIsReleasedAfter) {
  const Skeleton sk = test::mochaSkeleton();
  const SkeletonMap map = mapSkeleton(findProfile("mocha24"), sk, "t");
  FootIk ik(map, FootIkOptions{}, 60.0);
  std::vector<Quat> rot(size_t(sk.size()));
  std::vector<Vec3> pos = sk.offsets;
  // Slightly bent knees so the leg can reach.
  for (int s : {map.left_toe, map.right_toe}) {
    const int knee = sk.parents[sk.parents[s]];
    rot[knee] = quatFromAxisAngle(Vec3{1, 0, 0}, 0.6);
  }
  std::vector<Vec3> gp;
  globalPositions(sk, rot, pos, gp);
  const double ground = gp[map.left_toe].y;
  for (int j = 0; j < sk.size(); ++j) pos[0].y = sk.offsets[0].y - ground + 0.02;  // toes at the foot height
  Vec3 lock;
  for (int f = 0; f < 30; ++f) {
    std::vector<Quat> r = rot;
    std::vector<Vec3> p = pos;
    p[0].x += 0.002 * f;  // the body slides 6 cm sideways
    const bool contacts[2] = {true, false};
    ik.apply(r, p, contacts);
    globalPositions(sk, r, p, gp);
    if (f == 0) lock = gp[map.left_toe];
    // (the foot turns with the leg, so the toe moves a little: LMM-style IK places the heel)
    EXPECT_LT(length(gp[map.left_toe] - lock), 0.01) << "frame " << f;
  }
  // Released: the toe blends back to where the pose puts it.
  std::vector<Vec3> free_gp;
  for (int f = 30; f < 120; ++f) {
    std::vector<Quat> r = rot;
    std::vector<Vec3> p = pos;
    p[0].x += 0.06;
    const bool contacts[2] = {false, false};
    ik.apply(r, p, contacts);
    globalPositions(sk, r, p, gp);
    globalPositions(sk, rot, p, free_gp);
  }
  EXPECT_LT(length(gp[map.left_toe] - free_gp[map.left_toe]), 0.002);
}

}  // namespace
}  // namespace mocha
