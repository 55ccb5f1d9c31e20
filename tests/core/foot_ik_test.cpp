#include "mocha/core/foot_ik.h"

#include "mocha/core/error.h"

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

TEST(FootIk, TwoBoneIkLeavesALegStraighterThanTheBufferAsThePoseHasIt) {
  // A leg 5 mm short of straight, the target where its heel is: the 1.5 cm buffer does not bend it
  // (it bent every such leg to 22 degrees at the knee); a target further away stops at the pose's
  // own length, and a bent leg still stops at the buffer.
  const double l = 0.45, bend = std::acos((2 * l - 0.005) / (2 * l));
  const Vec3 a{0, 1, 0}, b = a + Vec3{0, -l * std::cos(bend), l * std::sin(bend)}, c = a + Vec3{0, -(2 * l - 0.005), 0};
  auto heelAfter = [&](const Vec3& target) {
    Quat a_lr, b_lr;
    twoBoneIk(a, b, c, target, Vec3{0, 0, 1}, Quat{}, Quat{}, a_lr, b_lr, 0.015);
    return a + a_lr.rotate(b - a) + (a_lr * b_lr).rotate(c - b);
  };
  EXPECT_LT(length(heelAfter(c) - c), 1e-6);
  EXPECT_NEAR(length(heelAfter(c + Vec3{0, -0.05, 0}) - a), 2 * l - 0.005, 1e-6);
  const Vec3 b2 = a + Vec3{0, -0.4, 0.2}, c2 = b2 + Vec3{0, -0.4, -0.2};
  Quat a_lr, b_lr;
  twoBoneIk(a, b2, c2, a + Vec3{0, -1, 0}, Vec3{0, 0, 1}, Quat{}, Quat{}, a_lr, b_lr, 0.015);
  const Vec3 heel = a + a_lr.rotate(b2 - a) + (a_lr * b_lr).rotate(c2 - b2);
  EXPECT_NEAR(length(heel - a), length(b2 - a) + length(c2 - b2) - 0.015, 1e-6);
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

// While the source's foot is planted its toe holds against a pose that drifts further than
// unlock_radius (a Xia punch into `feminine`: the network's foot wandered 0.28 m off the
// source's planted one, and slid along the floor after it); a toe let go of while still in
// contact locks again once it has reached the pose's toe (it stayed free for the rest of the
// stance before).
TEST(FootIk, ASourcePlantedToeHoldsFurtherAndOneLetGoOfLocksAgain) {
  const Skeleton sk = test::mochaSkeleton();
  const SkeletonMap map = mapSkeleton(findProfile("mocha24"), sk, "t");
  std::vector<Quat> rot(size_t(sk.size()));
  // Knees bent enough for the leg to reach a toe 0.25 m from the pose's.
  for (int s : {map.left_toe, map.right_toe}) rot[size_t(sk.parents[sk.parents[s]])] = quatFromAxisAngle(Vec3{1, 0, 0}, 1.0);
  std::vector<Vec3> gp;
  globalPositions(sk, rot, sk.offsets, gp);
  const double lift = 0.05 - gp[map.left_toe].y;  // the toes above the foot height
  // The body slides `slide` m back over 30 frames, then stands for 60; the source's left foot
  // is planted throughout. Returns the left toe's largest distance from where it locked over the
  // first 30 frames, and whether it is locked at the end.
  auto run = [&](const FootIkOptions& o, double slide) {
    FootIk ik(map, o, 60.0);
    Vec3 lock;
    double drift = 0;
    for (int f = 0; f < 90; ++f) {
      std::vector<Quat> r = rot;
      std::vector<Vec3> p = sk.offsets;
      p[0].z -= slide * std::min(f, 30) / 30.0;  // toward the toe, which the bent knee puts behind
      p[0].y += lift;
      const bool contacts[2] = {true, false};
      ik.apply(r, p, contacts);
      globalPositions(sk, r, p, gp);
      if (f == 0) lock = gp[map.left_toe];
      if (f < 30) drift = std::max(drift, length(gp[map.left_toe] - lock));
    }
    return std::pair{drift, ik.locked(0)};
  };
  FootIkOptions o;
  o.contacts = FootContacts::Source;
  EXPECT_GT(o.source_unlock_radius, 0.25);
  const auto [held, held_locked] = run(o, 0.25);  // past unlock_radius (0.2), within the source's
  EXPECT_LT(held, 0.01);
  EXPECT_TRUE(held_locked);
  o.source_unlock_radius = 0.1;
  const auto [let_go, relocked] = run(o, 0.15);
  EXPECT_GT(let_go, 0.02);  // let go of at 0.1 m
  EXPECT_TRUE(relocked);    // and locked again where the pose stands
  o.relock_offset = -1;     // never: free for the rest of the stance
  EXPECT_FALSE(run(o, 0.15).second);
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

TEST(FootIk, ALockedToeStopsWhereItLandsAndRisesWithThePose) {
  // The pose's toe lands at 1.5 m/s and comes to a stop over 6 frames (its own contact begins
  // while it still moves), stands, then rises 4 cm in place (push-off) before it swings.
  auto speed = [](int f) { return f < 10 ? 1.5 : f < 16 ? 1.5 - 0.25 * (f - 9) : f < 70 ? 0.0 : 2.0; };
  auto height = [](int f) { return f < 10 ? 0.03 * (1.0 - f / 10.0) : f < 50 ? 0.0 : f < 70 ? 0.002 * (f - 50) : 0.04; };
  std::vector<bool> locked;
  const std::vector<Vec3> toe = ownContactRun(FootContacts::Output, 90, speed, height, &locked);
  int first = -1;
  for (int f = 0; f < 90 && first < 0; ++f)
    if (locked[size_t(f)]) first = f;
  ASSERT_GE(first, 0);
  // Stopped on landing: no more than 1 cm on after the lock (the toe's velocity carried it on).
  EXPECT_LT(std::abs(toe[49].x - toe[size_t(first)].x), 0.01);
  // Rising in place: locked along the floor, the height the pose's (the leg is not pulled down).
  EXPECT_TRUE(locked[65]);
  EXPECT_LT(std::abs(toe[65].x - toe[49].x), 2e-3);
  EXPECT_NEAR(toe[66].y - toe[60].y, 6 * 0.002, 2e-4);
  EXPECT_GT(toe[65].y - toe[49].y, 0.02);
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

// PlantedRoot: toes relative to the root, the root at height 0; the left `left` m high, moving
// back under the body at `stride` m/s, the right `right` m high; the source's step `source` m/s
// forward, at 60 fps, its slower toe at `source_toe_speed`.
std::vector<double> plantedRun(PlantedRootOptions o, double stride, double left, double right, double source, int frames,
                               double* left_travel = nullptr, double source_toe_speed = 0) {
  PlantedRoot root(o, 60.0);
  std::vector<double> speeds;
  Vec3 at{};
  const double start_x = 0.3;
  double world_first = 0;
  for (int f = 0; f < frames; ++f) {
    const Vec3 toes[2] = {Vec3{start_x - stride * f / 60.0, left, 0.1}, Vec3{0, right, -0.1}};
    const Vec3 step = root.step(toes, at, Vec3{source / 60.0, 0, 0}, source_toe_speed);
    if (f > 0) {
      at = at + step;
      speeds.push_back(step.x * 60.0);
    }
    if (f == 1) world_first = at.x + toes[0].x;
    if (f == frames - 1 && left_travel) *left_travel = at.x + toes[0].x - world_first;
  }
  return speeds;
}

TEST(PlantedRoot, APlantedFootCarriesTheBodyAndInTheAirTheSourceDoes) {
  PlantedRootOptions o;
  o.floor = 0.04;
  double travel = 0;
  // The legs stride at 1.1 m/s, the source's root says 1.5: the body goes at 1.1, the foot stays.
  const std::vector<double> v = plantedRun(o, 1.1, 0.04, 0.24, 1.5, 40, &travel);
  EXPECT_NEAR(v.back(), 1.1, 1e-3);
  EXPECT_LT(std::abs(travel), 0.01);
  // Both feet 20 cm up (a run's flight): the source's step.
  EXPECT_NEAR(plantedRun(o, 1.1, 0.24, 0.24, 1.5, 40).back(), 1.5, 1e-9);
  // Half-way between low and high: half each.
  EXPECT_NEAR(plantedRun(o, 1.1, 0.04 + (o.low + o.high) / 2, 0.24, 1.5, 40).back(), 1.3, 1e-3);
  // A source that glides (its toes as fast as its root): the source's step; half-way, half each.
  EXPECT_NEAR(plantedRun(o, 1.1, 0.04, 0.24, 1.5, 40, nullptr, 1.5).back(), 1.5, 1e-9);
  EXPECT_NEAR(plantedRun(o, 1.1, 0.04, 0.24, 1.5, 40, nullptr, 0.75).back(), 1.3, 1e-3);
  // Without smoothing the first step is the legs' at once; with it, it gets there in a few frames.
  o.halflife = 0;
  EXPECT_NEAR(plantedRun(o, 1.1, 0.04, 0.24, 1.5, 3)[0], 1.1, 1e-9);
  o.halflife = 0.02;
  const std::vector<double> smooth = plantedRun(o, 1.1, 0.04, 0.24, 1.5, 12);
  EXPECT_GT(smooth[0], 1.2);
  EXPECT_NEAR(smooth.back(), 1.1, 0.01);
  o.high = o.low;
  EXPECT_THROW(PlantedRoot(o, 60.0), Error);
}

TEST(PlantedRoot, OfTwoFeetDownTheOneThatWouldSlideLeastCarries) {
  // Double support: the left moves back under the body at 1.2 m/s (planted), the right forward at
  // 0.5 m/s (a low swing): the left carries, as the source's 1.3 m/s is near it.
  PlantedRootOptions o;
  o.halflife = 0;
  PlantedRoot root(o, 60.0);
  Vec3 at{}, step;
  for (int f = 0; f < 10; ++f) {
    const Vec3 toes[2] = {Vec3{0.3 - 1.2 * f / 60.0, o.floor, 0.1}, Vec3{-0.3 + 0.5 * f / 60.0, o.floor, -0.1}};
    step = root.step(toes, at, Vec3{1.3 / 60.0, 0, 0}, 0.0);
    at = at + step;
  }
  EXPECT_NEAR(step.x * 60.0, 1.2, 0.01);
  // Reset: the next frame is the source's step.
  root.reset();
  const Vec3 toes[2] = {Vec3{0, o.floor, 0.1}, Vec3{0, o.floor, -0.1}};
  EXPECT_NEAR(root.step(toes, at, Vec3{1.3 / 60.0, 0, 0}, 0.0).x * 60.0, 1.3, 1e-9);
}

}  // namespace
}  // namespace mocha
