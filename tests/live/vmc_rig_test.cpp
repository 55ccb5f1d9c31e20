#include "mocha/live/vmc_rig.h"

#include <gtest/gtest.h>

#include <algorithm>

#include "mocha/core/error.h"
#include "test_util.h"

namespace mocha::live {
namespace {

HumanoidRig tposeRig() {
  const Skeleton s = test::mochaSkeleton();  // T-pose, Y up, facing +Z
  return {s, mapHumanoid(s, "mocha24"), {}};
}

TEST(VmcRig, BonesAreUnitysNamesAndUnrotatedInTheTPose) {
  EXPECT_EQ(unityBoneName(HumanoidRole::LeftUpperArm), "LeftUpperArm");
  EXPECT_EQ(unityBoneName(HumanoidRole::Hips), "Hips");
  const HumanoidRig rig = tposeRig();
  Motion m;
  m.skeleton = rig.skeleton;
  m.resize(1);
  const VmcFrame f = VmcPoser(rig).frame(m, 0);
  EXPECT_EQ(f.bones.size(), size_t(kHumanoidRoles));
  for (const VmcBone& b : f.bones) EXPECT_LT(angleBetween(b.rotation, Quat()), 1e-9) << b.name;
  ASSERT_NE(f.bone("Hips"), nullptr);
  EXPECT_LT(length(f.bone("Hips")->position - Vec3{0, 0.95, 0}), 1e-9);
  EXPECT_NE(f.bone("LeftToes"), nullptr);
  EXPECT_NE(f.bone("Chest"), nullptr);
}

TEST(VmcRig, ALocalTurnComesOutOnItsBoneOnly) {
  const HumanoidRig rig = tposeRig();
  Motion m;
  m.skeleton = rig.skeleton;
  m.resize(1);
  const Quat elbow = quatFromAxisAngle({0, 1, 0}, 0.6), hips = quatFromAxisAngle({0, 1, 0}, 1.0);
  m.rotation(0, rig.skeleton.find("LeftForeArm")) = elbow;
  m.rotation(0, 0) = hips;
  const VmcFrame f = VmcPoser(rig).frame(m, 0);
  EXPECT_LT(angleBetween(f.bone("LeftLowerArm")->rotation, elbow), 1e-9);
  EXPECT_LT(angleBetween(f.bone("Hips")->rotation, hips), 1e-9);
  for (const char* other : {"LeftUpperArm", "LeftHand", "Spine", "RightLowerArm"})
    EXPECT_LT(angleBetween(f.bone(other)->rotation, Quat()), 1e-9) << other;
}

TEST(VmcRig, AMotionSentAndReceivedComesBackOnItsOwnRig) {
  // A rig's motion as VMC bones, the receiver's VMC rig built from them, retargeted back onto
  // the rig: the same world pose (the sender's and the receiver's conventions agree).
  const HumanoidRig rig = tposeRig();
  Motion m = test::syntheticMotion(rig.skeleton, 6, 30, 9);
  for (int f = 0; f < m.frames; ++f) m.position(f, 0) = Vec3{0.1 * f, 0.95, 0.05 * f};
  const VmcPoser poser(rig);
  // Over the wire: encoded, decoded.
  const std::string first = encodeVmcFrame(poser.frame(m, 0));
  VmcFrame received;
  VmcCounts counts;
  ASSERT_TRUE(readVmcDatagram(first.data(), first.size(), received, counts));
  const Skeleton vs = vmcSkeleton(received);
  EXPECT_EQ(vs.size(), kHumanoidRoles);
  const HumanoidRig vmc{vs, mapHumanoid(vs, "vmc"), {}};
  EXPECT_TRUE(restStands(vs, vmc.map));
  Motion got;
  got.skeleton = vs;
  got.frame_time = m.frame_time;
  got.resize(m.frames);
  for (int f = 0; f < m.frames; ++f) {
    const std::string d = encodeVmcFrame(poser.frame(m, f));
    ASSERT_TRUE(readVmcDatagram(d.data(), d.size(), received, counts));
    vmcPose(received, vs, &got.rotations[size_t(f) * vs.size()], &got.positions[size_t(f) * vs.size()]);
  }
  const Motion back = Retarget(vmc, rig).apply(got);
  double worst_deg = 0, worst_mm = 0;
  std::vector<Vec3> p0, p1;
  std::vector<Quat> q0, q1;
  for (int f = 0; f < m.frames; ++f) {
    forwardKinematics(m, f, p0, q0);
    forwardKinematics(back, f, p1, q1);
    for (int k = 0; k < kHumanoidRoles; ++k) {
      const int j = rig.map.joint[size_t(k)];
      worst_deg = std::max(worst_deg, radToDeg(angleBetween(q0[size_t(j)], q1[size_t(j)])));
      if (k == int(HumanoidRole::Hips)) worst_mm = std::max(worst_mm, 1000 * length(p0[size_t(j)] - p1[size_t(j)]));
    }
  }
  EXPECT_LT(worst_deg, 0.01);  // float32 on the wire
  EXPECT_LT(worst_mm, 0.1);
  // A stream without legs is no humanoid.
  VmcFrame legless = received;
  legless.bones.erase(std::remove_if(legless.bones.begin(), legless.bones.end(), [](const VmcBone& b) { return b.name.find("Leg") != std::string::npos; }),
                      legless.bones.end());
  EXPECT_THROW(vmcSkeleton(legless), Error);
}

}  // namespace
}  // namespace mocha::live
