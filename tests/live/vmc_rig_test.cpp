#include "mocha/live/vmc_rig.h"

#include <gtest/gtest.h>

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

}  // namespace
}  // namespace mocha::live
