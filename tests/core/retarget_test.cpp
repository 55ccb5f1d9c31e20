#include "mocha/core/retarget.h"

#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "mocha/core/error.h"
#include "test_util.h"

namespace mocha {
namespace {

// A Bandai-like skeleton (joint_Root above the hips, T-pose, Y up, metres, facing +Z).
Skeleton bandaiLike() {
  Skeleton s;
  auto add = [&](const std::string& n, const std::string& p, Vec3 o) { s.addJoint(n, p.empty() ? -1 : s.find(p), o); };
  add("joint_Root", "", {0, 0, 0});
  add("Hips", "joint_Root", {0, 0.95, 0});
  for (int side : {1, -1}) {
    const std::string x = side > 0 ? "_L" : "_R";
    add("UpperLeg" + x, "Hips", {0.09 * side, -0.05, 0});
    add("LowerLeg" + x, "UpperLeg" + x, {0, -0.42, 0});
    add("Foot" + x, "LowerLeg" + x, {0, -0.42, 0});
    add("Toes" + x, "Foot" + x, {0, -0.06, 0.12});
  }
  add("Spine", "Hips", {0, 0.1, 0});
  add("Chest", "Spine", {0, 0.3, 0});
  add("Neck", "Chest", {0, 0.14, 0});
  add("Head", "Neck", {0, 0.13, 0});
  for (int side : {1, -1}) {
    const std::string x = side > 0 ? "_L" : "_R";
    add("Shoulder" + x, "Chest", {0.04 * side, 0.1, 0});
    add("UpperArm" + x, "Shoulder" + x, {0.14 * side, 0, 0});
    add("LowerArm" + x, "UpperArm" + x, {0.28 * side, 0, 0});
    add("Hand" + x, "LowerArm" + x, {0.25 * side, 0, 0});
  }
  return s;
}

// The same body as a CMU-like rig: other names, an A-pose (arms 40 degrees down), Z up, facing
// -Y, 1.1x the size, an extra spine and neck joint, CMU's hip joints, forearm twist bones and
// fingers.
Skeleton cmuLike() {
  const double k = 1.1, a = 40 * kPi / 180;
  // Y-up offsets turned to Z up facing -Y: (x, y, z) -> (x, -z, y).
  auto zup = [&](Vec3 o) { return Vec3{o.x, -o.z, o.y} * k; };
  Skeleton s;
  auto add = [&](const std::string& n, const std::string& p, Vec3 o) { s.addJoint(n, p.empty() ? -1 : s.find(p), zup(o)); };
  add("Hips", "", {0, 0.95, 0});
  for (int side : {1, -1}) {
    const std::string x = side > 0 ? "Left" : "Right";
    add(std::string(side > 0 ? "L" : "R") + "HipJoint", "Hips", {0.045 * side, -0.025, 0});
    add(x + "UpLeg", std::string(side > 0 ? "L" : "R") + "HipJoint", {0.045 * side, -0.025, 0});
    add(x + "Leg", x + "UpLeg", {0, -0.42, 0});
    add(x + "Foot", x + "Leg", {0, -0.42, 0});
    add(x + "ToeBase", x + "Foot", {0, -0.06, 0.12});
  }
  add("LowerBack", "Hips", {0, 0.1, 0});
  add("Spine", "LowerBack", {0, 0.15, 0});
  add("Spine1", "Spine", {0, 0.15, 0});
  add("Neck", "Spine1", {0, 0.14, 0});
  add("Neck1", "Neck", {0, 0.06, 0});
  add("Head", "Neck1", {0, 0.07, 0});
  for (int side : {1, -1}) {
    const std::string x = side > 0 ? "Left" : "Right";
    auto arm = [&](double len) { return Vec3{side * len * std::cos(a), -len * std::sin(a), 0}; };
    add(x + "Shoulder", "Spine1", {0.04 * side, 0.1, 0});
    add(x + "Arm", x + "Shoulder", {0.14 * side, 0, 0});
    add(x + "ForeArm", x + "Arm", arm(0.14));
    add(x + "ForeArmTwist", x + "ForeArm", arm(0.14));  // a twist bone halfway down the forearm
    add(x + "Hand", x + "ForeArmTwist", arm(0.25));
    add(x + "HandIndex1", x + "Hand", arm(0.08));
  }
  return s;
}

// Motion with every joint turning (the roots still), hips travelling.
Motion moving(const Skeleton& s, int frames) {
  Motion m = test::syntheticMotion(s, frames, 30, 7);
  for (int f = 0; f < frames; ++f) {
    m.rotation(f, 0) = Quat();
    m.position(f, 0) = s.offsets[0];
  }
  return m;
}

// Frame f's world positions and rotations.
struct Global {
  std::vector<Vec3> p;
  std::vector<Quat> q;
};
Global global(const Motion& m, int f) {
  Global g;
  forwardKinematics(m, f, g.p, g.q);
  return g;
}

// The same rig with every joint's frame turned so that its first child's bone lies along its
// local +X, as in Bandai's BVH files: its rest pose is a line, and `standing` receives the local
// rotations that make it stand as `s` does at rest. A motion of `s` on it: alongX(m).
struct AlongX {
  Skeleton rig;
  std::vector<Quat> standing, turn;  // turn: joint -> B (its frame on `rig` is its frame on s times B)
  explicit AlongX(const Skeleton& s) : rig(s), standing(size_t(s.size())), turn(size_t(s.size())) {
    const auto children = s.children();
    for (int j = 0; j < s.size(); ++j)
      if (!children[size_t(j)].empty()) turn[size_t(j)] = quatBetween({1, 0, 0}, normalize(s.offsets[children[size_t(j)][0]]));
    for (int j = 0; j < s.size(); ++j) {
      const int p = s.parents[j];
      const Quat bp = p < 0 ? Quat() : turn[size_t(p)];
      rig.offsets[j] = bp.inverse().rotate(s.offsets[j]);
      standing[size_t(j)] = normalize(bp.inverse() * turn[size_t(j)]);
    }
  }
  // The rig's map, its posture judged on one frame of the standing pose.
  HumanoidMap map() const {
    Motion still;
    still.skeleton = rig;
    still.resize(1);
    for (int j = 0; j < rig.size(); ++j) still.rotation(0, j) = standing[size_t(j)];
    return mapHumanoid(rig, "along-x", {}, &still);
  }
  Motion on(const Motion& m) const {
    Motion out = m;
    out.skeleton = rig;
    for (int f = 0; f < m.frames; ++f)
      for (int j = 0; j < m.joints(); ++j) {
        const int p = rig.parents[j];
        const Quat bp = p < 0 ? Quat() : turn[size_t(p)];
        out.rotation(f, j) = normalize(bp.inverse() * m.rotation(f, j) * turn[size_t(j)]);
        out.position(f, j) = bp.inverse().rotate(m.position(f, j));
      }
    return out;
  }
};

TEST(Retarget, RestStandsTellsATPoseFromALine) {
  const Skeleton b = bandaiLike(), c = cmuLike();
  EXPECT_TRUE(restStands(b, mapHumanoid(b, "b")));
  EXPECT_TRUE(restStands(c, mapHumanoid(c, "c")));
  const AlongX x(b);
  EXPECT_THROW(mapHumanoid(x.rig, "x"), Error);  // a line: no posture without a motion
  EXPECT_FALSE(restStands(x.rig, x.map()));
}

TEST(Retarget, ARigWhoseRestIsALineRetargetsThroughItsStandingPose) {
  // The along-X rig standing as the T-pose rig does drives the CMU-like rig exactly as the T-pose
  // rig does: its bone frames differ, its standing pose does not.
  const Skeleton b = bandaiLike(), c = cmuLike();
  const AlongX x(b);
  const HumanoidMap mb = mapHumanoid(b, "b"), mc = mapHumanoid(c, "c"), mx = x.map();
  Motion m = moving(b, 12);
  for (int f = 0; f < m.frames; ++f) m.position(f, 1) = Vec3{0.02 * f, 0.95, 0.01 * f};
  const Motion want = Retarget({b, mb, {}}, {c, mc, {}}).apply(m);
  const Motion got = Retarget({x.rig, mx, x.standing}, {c, mc, {}}).apply(x.on(m));
  double worst_deg = 0, worst_mm = 0;
  for (int f = 0; f < m.frames; ++f) {
    const Global g0 = global(want, f), g1 = global(got, f);
    for (int j = 0; j < c.size(); ++j) {
      worst_deg = std::max(worst_deg, angleBetween(g0.q[size_t(j)], g1.q[size_t(j)]) * 180 / kPi);
      worst_mm = std::max(worst_mm, length(g0.p[size_t(j)] - g1.p[size_t(j)]) * 1000);
    }
  }
  EXPECT_LT(worst_deg, 1e-6);
  EXPECT_LT(worst_mm, 1e-6);
  // Through its rest pose instead (a line), the body would not stand: refused or wrong, never
  // the same; the standing pose is what makes it work.
  const Motion back = Retarget({c, mc, {}}, {x.rig, mx, x.standing}).apply(want);
  const Global g0 = global(x.on(m), 5), g1 = global(back, 5);
  for (int j = 1; j < b.size(); ++j) EXPECT_LT(length(g0.p[size_t(j)] - g1.p[size_t(j)]), 1e-6) << b.names[size_t(j)];
}

TEST(Retarget, ARigOntoItselfIsUnchanged) {
  const Skeleton b = bandaiLike();
  const AlongX x(b);
  const HumanoidMap mx = x.map();
  const Motion m = x.on(moving(b, 6));
  const Motion out = Retarget({x.rig, mx, x.standing}, {x.rig, mx, x.standing}).apply(m);
  for (int f = 0; f < m.frames; ++f)
    for (int j = 1; j < b.size(); ++j) EXPECT_LT(angleBetween(out.rotation(f, j), m.rotation(f, j)), 1e-9);
}

TEST(Retarget, MeanPoseAveragesEachJointAndKeepsTheRootsFirstFrame) {
  const Skeleton b = bandaiLike();
  Motion m;
  m.skeleton = b;
  m.resize(3);
  const int knee = b.find("LowerLeg_L");
  for (int f = 0; f < 3; ++f) {
    m.rotation(f, 0) = quatFromAxisAngle({0, 1, 0}, 0.5 * f);
    const Quat q = quatFromAxisAngle({1, 0, 0}, 0.2 + 0.1 * f);
    m.rotation(f, knee) = f == 1 ? -q : q;  // either sign
  }
  const auto mean = meanPose(m);
  EXPECT_LT(angleBetween(mean[0], m.rotation(0, 0)), 1e-12);
  EXPECT_LT(angleBetween(mean[size_t(knee)], quatFromAxisAngle({1, 0, 0}, 0.3)), 1e-9);
}

TEST(Retarget, RoundTripThroughAnotherRigIsExact) {
  const Skeleton b = bandaiLike(), c = cmuLike();
  const HumanoidMap mb = mapHumanoid(b, "bandai"), mc = mapHumanoid(c, "cmu");
  const Retarget there({b, mb, {}}, {c, mc, {}}), back({c, mc, {}}, {b, mb, {}});
  EXPECT_NEAR(there.rootScale(), 1.1, 1e-9);
  Motion m = moving(b, 40);
  // The hips walk forward and bob.
  for (int f = 0; f < m.frames; ++f) m.position(f, 1) = Vec3{0.01 * f, 0.95 + 0.02 * std::sin(f * 0.3), 0.03 * f};
  const Motion on_c = there.apply(m);
  ASSERT_EQ(on_c.joints(), c.size());
  const Motion r = back.apply(on_c);
  double worst_deg = 0, worst_mm = 0;
  for (int f = 0; f < m.frames; ++f) {
    const Global g0 = global(m, f), g1 = global(r, f);
    for (int j = 1; j < b.size(); ++j) {  // joint_Root has no role: it stays at rest
      worst_deg = std::max(worst_deg, angleBetween(g0.q[size_t(j)], g1.q[size_t(j)]) * 180 / kPi);
      worst_mm = std::max(worst_mm, length(g0.p[size_t(j)] - g1.p[size_t(j)]) * 1000);
    }
  }
  EXPECT_LT(worst_deg, 0.5);
  EXPECT_LT(worst_mm, 1.0);
  // On the way the CMU-like rig's hips travelled 1.1x as far, along its own forward (-Y, Z up).
  const Vec3 h0 = global(on_c, 0).p[0], h1 = global(on_c, m.frames - 1).p[0];
  EXPECT_NEAR(h1.y - h0.y, -1.1 * 0.03 * (m.frames - 1), 1e-9);
  EXPECT_NEAR(h1.x - h0.x, 1.1 * 0.01 * (m.frames - 1), 1e-9);
}

TEST(Retarget, RestPosesAreAlignedBoneByBone) {
  // The T-pose source at rest puts the A-pose target in its T-pose, arms out straight: its
  // forearm and hand bones point the way the source's do (in the target's world: +X is still
  // left, Z up).
  const Skeleton b = bandaiLike(), c = cmuLike();
  const Retarget t({b, mapHumanoid(b, "b"), {}}, {c, mapHumanoid(c, "c"), {}});
  Motion rest;
  rest.skeleton = b;
  rest.resize(1);
  const Motion out = t.apply(rest);
  const auto p = global(out, 0).p;
  const Vec3 forearm = normalize(p[size_t(c.find("LeftHand"))] - p[size_t(c.find("LeftForeArm"))]);
  EXPECT_NEAR(forearm.x, 1.0, 1e-6);
  const Vec3 shin = normalize(p[size_t(c.find("LeftFoot"))] - p[size_t(c.find("LeftLeg"))]);
  EXPECT_NEAR(shin.z, -1.0, 1e-6);
  // The joints without a role keep their rest rotation: the extra spine joint and the finger.
  EXPECT_LT(angleBetween(out.rotation(0, c.find("Spine")), Quat()), 1e-9);
  EXPECT_LT(angleBetween(out.rotation(0, c.find("LeftHandIndex1")), Quat()), 1e-9);
}

TEST(Retarget, JointsWithoutARoleTakeTheCarriedRotations) {
  const Skeleton b = bandaiLike(), c = cmuLike();
  const Retarget t({b, mapHumanoid(b, "b"), {}}, {c, mapHumanoid(c, "c"), {}});
  const Motion m = moving(b, 5);
  const Motion carry = moving(c, 5);
  const Motion out = t.apply(m, &carry);
  const int finger = c.find("LeftHandIndex1"), twist = c.find("LeftForeArmTwist"), hand = c.find("LeftHand");
  HumanoidRole role;
  EXPECT_FALSE(mapHumanoid(c, "c").roleOf(twist, role)) << "the twist bone took role " << humanoidRoleName(role);
  for (int f = 0; f < 5; ++f) {
    EXPECT_LT(angleBetween(out.rotation(f, finger), carry.rotation(f, finger)), 1e-9);
    EXPECT_LT(angleBetween(out.rotation(f, twist), carry.rotation(f, twist)), 1e-9);
    // A joint with a role is driven by the source, not carried.
    EXPECT_GT(angleBetween(out.rotation(f, hand), carry.rotation(f, hand)), 1e-6);
  }
  Motion short_carry = moving(c, 3);
  EXPECT_THROW(t.apply(m, &short_carry), Error);
  EXPECT_THROW(t.apply(moving(c, 2)), Error);
}

// A crouch on planted feet: the hips sink as the hip and knee bend (the thigh forward by theta,
// the shin back by it, the foot flat), the toes still on legs whose thigh and shin are as long.
Motion crouch(const Skeleton& s, int frames, double fps) {
  Motion m;
  m.skeleton = s;
  m.frame_time = 1.0 / fps;
  m.resize(frames);
  for (int f = 0; f < frames; ++f) {
    const double theta = 0.7 * (0.5 - 0.5 * std::cos(2 * kPi * f / (frames - 1)));  // down to 40 degrees and up again
    for (int j = 0; j < s.size(); ++j) {
      m.rotation(f, j) = Quat();
      m.position(f, j) = s.offsets[j];
    }
    for (const char* x : {"_L", "_R"}) {
      m.rotation(f, s.find(std::string("UpperLeg") + x)) = quatFromAxisAngle({1, 0, 0}, -theta);
      m.rotation(f, s.find(std::string("LowerLeg") + x)) = quatFromAxisAngle({1, 0, 0}, 2 * theta);
      m.rotation(f, s.find(std::string("Foot") + x)) = quatFromAxisAngle({1, 0, 0}, -theta);
    }
    m.position(f, 1) = Vec3{0, 0.95 - 0.84 * (1 - std::cos(theta)), 0};
  }
  return m;
}

// The furthest the left toe gets along the floor from where it was at the first frame (m).
double toeDrift(const Motion& m) {
  const int toe = m.skeleton.find("Toes_L");
  const Vec3 start = global(m, 0).p[size_t(toe)];
  double worst = 0;
  for (int f = 0; f < m.frames; ++f) {
    const Vec3 d = global(m, f).p[size_t(toe)] - start;
    worst = std::max(worst, std::hypot(d.x, d.z));
  }
  return worst;
}

TEST(ContactRetarget, ASourcesPlantedToeStaysOnLegsOfOtherProportions) {
  const Skeleton from = bandaiLike();
  Skeleton to = bandaiLike();  // as long a leg (the root's scale 1), a longer thigh on a shorter shin
  for (const char* x : {"_L", "_R"}) {
    to.offsets[to.find(std::string("LowerLeg") + x)] = {0, -0.50, 0};
    to.offsets[to.find(std::string("Foot") + x)] = {0, -0.34, 0};
  }
  const HumanoidRig a{from, mapHumanoid(from, "from"), {}}, b{to, mapHumanoid(to, "to"), {}};
  const Motion m = crouch(from, 61, 60);
  ASSERT_LT(toeDrift(m), 1e-9) << "the source's toe is planted";
  // The plain retarget bends the other legs as the source's: the ankle goes 0.16 sin(theta)
  // ahead of the hips (12 cm at 40 degrees), and the toe with it.
  const Retarget plain(a, b);
  ASSERT_NEAR(plain.rootScale(), 1.0, 1e-9);
  const Motion slid = plain.apply(m);
  EXPECT_GT(toeDrift(slid), 0.08);
  ContactRetarget keep(a, b, 60);
  const Motion kept = keep.apply(m);
  EXPECT_LT(toeDrift(kept), 0.01);
  EXPECT_TRUE(keep.planted(0) && keep.planted(1));
  // Only the legs change, and the toes keep the retarget's heights.
  const int toe = to.find("Toes_L"), chest = to.find("Chest");
  for (int f = 0; f < m.frames; ++f) {
    const Global g0 = global(slid, f), g1 = global(kept, f);
    EXPECT_NEAR(g1.p[size_t(toe)].y, g0.p[size_t(toe)].y, 0.002) << "frame " << f;
    EXPECT_LT(length(g1.p[size_t(chest)] - g0.p[size_t(chest)]), 1e-9);
  }
  // Again from a reset: the same motion; with no contact speed, the plain retarget.
  const Motion again = keep.apply(m);
  for (size_t i = 0; i < kept.rotations.size(); ++i) ASSERT_LT(angleBetween(again.rotations[i], kept.rotations[i]), 1e-9);
  ContactRetargetOptions none;
  none.contact_speed = 0;
  const Motion off = ContactRetarget(a, b, 60, none).apply(m);
  for (size_t i = 0; i < off.rotations.size(); ++i) ASSERT_LT(angleBetween(off.rotations[i], slid.rotations[i]), 1e-9);
  // A motion at another rate than the retarget's is refused.
  EXPECT_THROW(keep.apply(crouch(from, 31, 30)), Error);
}

TEST(ContactRetarget, AMovingToeIsNotHeld) {
  // The source's hips and feet glide forward together (every toe at 0.5 m/s: no contact).
  const Skeleton from = bandaiLike();
  Skeleton to = from;
  for (const char* x : {"_L", "_R"}) to.offsets[to.find(std::string("LowerLeg") + x)] = {0, -0.50, 0};
  const HumanoidRig a{from, mapHumanoid(from, "from"), {}}, b{to, mapHumanoid(to, "to"), {}};
  Motion m = crouch(from, 61, 60);
  for (int f = 0; f < m.frames; ++f) m.position(f, 0) = Vec3{0, 0, 0.5 * f / 60.0};
  ContactRetarget keep(a, b, 60);
  const Motion kept = keep.apply(m), plain = Retarget(a, b).apply(m);
  EXPECT_FALSE(keep.planted(0) || keep.planted(1));
  // (two-bone IK reaching the pose's own straight leg bends it by a few thousandths of a degree)
  for (int f = 0; f < m.frames; ++f) {
    const Global g0 = global(plain, f), g1 = global(kept, f);
    for (int j = 0; j < to.size(); ++j) ASSERT_LT(length(g1.p[size_t(j)] - g0.p[size_t(j)]), 1e-3) << "frame " << f << ", " << to.names[size_t(j)];
  }
}

TEST(ContactRetarget, ToeSpeedsSpanTheFramesTimesAndAGapBeginsAgain) {
  // Hips and feet creep forward at 0.15 m/s (under the contact speed): planted. A frame lost from
  // the stream leaves a gap its time spans; counted as one frame, the creep would read 0.3 m/s.
  const Skeleton from = bandaiLike();
  const HumanoidRig a{from, mapHumanoid(from, "from"), {}};
  Motion m = crouch(from, 31, 60);
  for (int f = 0; f < m.frames; ++f) m.position(f, 0) = Vec3{0, 0, 0.15 * f / 60.0};
  std::vector<Quat> r(size_t(from.size()));
  std::vector<Vec3> p(size_t(from.size()));
  auto frame = [&](ContactRetarget& c, int f, double time) {
    c.applyFrame(&m.rotations[size_t(f * from.size())], &m.positions[size_t(f * from.size())], r.data(), p.data(), time);
  };
  ContactRetarget timed(a, a, 60), counted(a, a, 60);
  for (int f = 0; f < m.frames; ++f) {
    if (f == 15) continue;  // lost
    frame(timed, f, f / 60.0);
    frame(counted, f, std::nan(""));
    if (f == 0) continue;  // no speed yet
    EXPECT_TRUE(timed.planted(0) && timed.planted(1)) << "frame " << f;
    if (f == 16) {
      EXPECT_FALSE(counted.planted(0)) << "the gap read as one frame";
    }
  }
  // A frame more than max_gap after the last one, or not after it, begins again: no speed yet.
  frame(timed, 30, 30 / 60.0 + 1.0);
  EXPECT_FALSE(timed.planted(0));
  frame(timed, 29, 30 / 60.0 + 1.0 + 1 / 60.0);
  EXPECT_TRUE(timed.planted(0));
  frame(timed, 28, 0.0);  // the clock went back
  EXPECT_FALSE(timed.planted(0));
}

}  // namespace
}  // namespace mocha
