#include "mocha/core/foot_ik.h"

#include <gtest/gtest.h>

#include <cmath>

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
  FootIkOptions o;
  o.contacts = FootContacts::Source;  // the pose's own toe stays low and still after the slide
  FootIk ik(map, o, 60.0);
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

// A leg whose toe the pose moves along x at `speed(f)` m/s, `height(f)` m above where it starts;
// the source's contacts always false. Returns the output toe's positions, frame by frame.
template <class Speed, class Height>
std::vector<Vec3> ownContactRun(FootContacts contacts, int frames, Speed speed, Height height, std::vector<bool>* locked = nullptr) {
  const Skeleton sk = test::mochaSkeleton();
  const SkeletonMap map = mapSkeleton(findProfile("mocha24"), sk, "t");
  FootIkOptions o;
  o.contacts = contacts;
  const double fps = 60;
  FootIk ik(map, o, fps);
  std::vector<Quat> rot(size_t(sk.size()));
  for (int s : {map.left_toe, map.right_toe}) rot[sk.parents[sk.parents[s]]] = quatFromAxisAngle(Vec3{1, 0, 0}, 0.6);
  std::vector<Vec3> out, gp;
  double x = 0;
  for (int f = 0; f < frames; ++f) {
    x += speed(f) / fps;
    std::vector<Quat> r = rot;
    std::vector<Vec3> p = sk.offsets;
    p[0].x += x;
    p[0].y += height(f);
    const bool source[2] = {false, false};
    ik.apply(r, p, source);
    globalPositions(sk, r, p, gp);
    out.push_back(gp[map.left_toe]);
    if (locked) locked->push_back(ik.locked(0));
  }
  return out;
}

TEST(FootIk, TheOutputsOwnLandingIsLockedWhileTheSourceSwings) {
  // The pose's foot comes down (5 cm -> 0) and slows from 1 m/s to a 0.2 m/s slide (a stride out
  // of phase with the source's), stays 40 frames, then lifts and swings away.
  auto speed = [](int f) { return f < 20 ? 1.0 - 0.04 * f : f < 60 ? 0.2 : 2.0; };
  auto height = [](int f) { return f < 20 ? 0.05 * (1.0 - f / 20.0) : f < 60 ? 0.0 : 0.004 * (f - 60); };
  std::vector<bool> locked;
  const std::vector<Vec3> own = ownContactRun(FootContacts::Output, 90, speed, height, &locked);
  const std::vector<Vec3> source = ownContactRun(FootContacts::Source, 90, speed, height);
  const std::vector<Vec3> either = ownContactRun(FootContacts::Either, 90, speed, height);
  // Planted: from frame 30 to 59 the output toe stays within 2 cm (the foot turns with the leg);
  // the source's contacts let it slide the 10 cm the pose does.
  EXPECT_TRUE(locked[30] && locked[59]);
  EXPECT_LT(length(own[59] - own[30]), 0.02);
  EXPECT_LT(length(either[59] - either[30]), 0.02);
  EXPECT_GT(source[59].x - source[30].x, 0.09);
  // Released when the pose lifts the foot and swings it.
  EXPECT_FALSE(locked[80]);
}

TEST(FootIk, ALowFastSwingIsNotLocked) {
  // A shuffle: the toe stays on the ground but moves at 1.5 m/s.
  std::vector<bool> locked;
  const std::vector<Vec3> own = ownContactRun(FootContacts::Output, 60, [](int) { return 1.5; }, [](int) { return 0.0; }, &locked);
  for (int f = 0; f < 60; ++f) EXPECT_FALSE(locked[size_t(f)]) << "frame " << f;
  EXPECT_NEAR(own[59].x - own[0].x, 1.5 * 59 / 60.0, 0.01);
}


TEST(FootIk, ANamedLegOfAZUpRigWithATwistBoneIsLocked) {
  // A user's rig: Z up, a thigh twist bone between the upper leg and the knee, the legs named.
  Skeleton sk;
  auto add = [&](const char* name, int parent, Vec3 offset) {
    sk.names.push_back(name);
    sk.parents.push_back(parent);
    sk.offsets.push_back(offset);
    return sk.size() - 1;
  };
  const int hips = add("hips", -1, {0, 0, 0.95});
  std::array<FootIkLeg, 2> legs;
  for (int s = 0; s < 2; ++s) {
    const double side = s == 0 ? 1 : -1;
    FootIkLeg& l = legs[size_t(s)];
    l.upper = add("upper", hips, {0, 0.1 * side, -0.05});
    const int twist = add("twist", l.upper, {0, 0, -0.2});
    l.lower = add("lower", twist, {0.02, 0, -0.22});
    l.ankle = add("ankle", l.lower, {-0.02, 0, -0.42});
    l.toe = add("toe", l.ankle, {0.12, 0, -0.06});
  }
  const int twist = sk.parents[legs[0].lower];
  FootIkOptions o;
  o.contacts = FootContacts::Source;
  o.foot_height = -1;  // the floor is not at height 0 here
  FootIk ik(sk.parents, legs, o, 60.0, Vec3{0, 0, 1});
  std::vector<Quat> rot(size_t(sk.size()));
  rot[size_t(legs[0].lower)] = rot[size_t(legs[1].lower)] = quatFromAxisAngle(Vec3{0, 1, 0}, -0.5);  // bent knees
  rot[size_t(twist)] = quatFromAxisAngle(Vec3{0, 0, 1}, 0.3);
  std::vector<Vec3> gp, free_gp;
  Vec3 lock;
  for (int f = 0; f < 30; ++f) {
    std::vector<Quat> r = rot;
    std::vector<Vec3> p = sk.offsets;
    p[0].x += 0.003 * f;  // the body glides 9 cm forward
    p[0].z -= 0.001 * f;  // and sinks 3 cm
    const bool contacts[2] = {true, false};
    ik.apply(r, p, contacts);
    globalPositions(sk, r, p, gp);
    globalPositions(sk, rot, p, free_gp);
    if (f == 0) lock = gp[size_t(legs[0].toe)];
    // Where it was locked along the floor (the foot keeps its world rotation), and as low as the
    // sinking pose puts it.
    const Vec3 toe = gp[size_t(legs[0].toe)];
    EXPECT_LT(std::hypot(toe.x - lock.x, toe.y - lock.y), 1e-3) << "frame " << f;
    EXPECT_NEAR(toe.z, free_gp[size_t(legs[0].toe)].z, 1e-3) << "frame " << f;
    // The twist bone and the free leg as the pose has them; the bones keep their lengths.
    EXPECT_LT(angleBetween(r[size_t(twist)], rot[size_t(twist)]), 1e-9);
    EXPECT_LT(length(gp[size_t(legs[1].toe)] - free_gp[size_t(legs[1].toe)]), 1e-6);
    EXPECT_NEAR(length(gp[size_t(legs[0].lower)] - gp[size_t(legs[0].upper)]), 0.42, 0.001);
  }
  // Without the lock the toe would have moved with the body.
  EXPECT_GT(length(free_gp[size_t(legs[0].toe)] - lock), 0.08);
  // A leg with a joint missing is left alone.
  std::array<FootIkLeg, 2> partial = legs;
  partial[0].ankle = -1;
  FootIk none(sk.parents, partial, o, 60.0, Vec3{0, 0, 1});
  std::vector<Quat> r = rot;
  std::vector<Vec3> p = sk.offsets;
  const bool contacts[2] = {true, false};
  none.apply(r, p, contacts);
  EXPECT_LT(angleBetween(r[size_t(legs[0].upper)], rot[size_t(legs[0].upper)]), 1e-12);
  EXPECT_FALSE(none.locked(0));
}

}  // namespace
}  // namespace mocha
