// The humanoid mapping (core/humanoid.h) on the real datasets' BVH skeletons: Bandai's, and the
// CMU skeleton of every Xia clip.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <map>
#include <random>
#include <string>

#include "mocha/core/error.h"
#include "mocha/core/humanoid.h"
#include "mocha/core/retarget.h"
#include "mocha/format/bvh.h"
#include "test_util.h"

namespace mocha {
namespace {

TEST(HumanoidBvh, RealDatasetSkeletonsMapFully) {
  const std::string root = test::datasetsDir();
  if (root.empty()) GTEST_SKIP() << "no ../shared/datasets: real skeletons not checked";
  int clips = 0;
  const std::string bandai = root + "/bandai-namco-1/data/dataset-1_walk_normal_001.bvh";
  if (std::filesystem::exists(bandai)) {
    ++clips;
    const Motion motion = readBvh(bandai).motion;
    const Skeleton& s = motion.skeleton;
    // Bandai's rest pose is a line (every bone along its local X): the posture is the motion's.
    EXPECT_THROW(mapHumanoid(s, bandai), Error);
    const HumanoidMap m = mapHumanoid(s, bandai, {}, &motion);
    EXPECT_FALSE(restStands(s, m));
    for (int r = 0; r < kHumanoidRoles; ++r) EXPECT_GE(m.joint[size_t(r)], 0) << humanoidRoleName(HumanoidRole(r));
    EXPECT_EQ(s.names[size_t(m[HumanoidRole::Hips])], "Hips");
    EXPECT_EQ(s.names[size_t(m[HumanoidRole::LeftShoulder])], "Shoulder_L");
  }
  const std::string xia = root + "/xia-subset/data";
  for (const auto& e : std::filesystem::directory_iterator(std::filesystem::exists(xia) ? xia : root)) {
    if (e.path().extension() != ".bvh") continue;
    const std::string f = e.path().string();
    ++clips;
    const Skeleton s = readBvh(f).motion.skeleton;
    const HumanoidMap m = mapHumanoid(s, f);
    EXPECT_TRUE(restStands(s, m)) << f;
    for (int r = 0; r < kHumanoidRoles; ++r) ASSERT_GE(m.joint[size_t(r)], 0) << f << ": " << humanoidRoleName(HumanoidRole(r));
    EXPECT_EQ(s.names[size_t(m[HumanoidRole::LeftUpperLeg])], "LeftUpLeg") << f;
    EXPECT_EQ(s.names[size_t(m[HumanoidRole::Chest])], "Spine1") << f;
    EXPECT_EQ(s.names[size_t(m[HumanoidRole::Spine])], "LowerBack") << f;
  }
  EXPECT_GE(clips, 2);
}

// A real Bandai clip on another rig, built here: CMU names, every joint's frame turned by a random
// rotation (other bone axes, so another rest pose), Z up instead of Y, centimetres, ZXY Euler
// channels, written to a BVH file and read back. The rig meets Bandai's only through the roles and
// the standing poses found in each file's own motion.
TEST(HumanoidBvh, ABandaiClipOnACmuLikeRigComesBackExactly) {
  const std::string root = test::datasetsDir();
  const std::string bandai = root + "/bandai-namco-1/data/dataset-1_walk_normal_001.bvh";
  if (root.empty() || !std::filesystem::exists(bandai)) GTEST_SKIP() << "no ../shared/datasets/bandai-namco-1: skipped";
  const Motion m = readBvh(bandai).motion;
  const Skeleton& s = m.skeleton;
  const std::map<std::string, std::string> cmu = {
      {"joint_Root", "Root"},          {"Hips", "Hips"},            {"Spine", "LowerBack"},     {"Chest", "Spine1"},
      {"Neck", "Neck"},                {"Head", "Head"},            {"Shoulder_L", "LeftShoulder"}, {"UpperArm_L", "LeftArm"},
      {"LowerArm_L", "LeftForeArm"},   {"Hand_L", "LeftHand"},      {"Shoulder_R", "RightShoulder"}, {"UpperArm_R", "RightArm"},
      {"LowerArm_R", "RightForeArm"},  {"Hand_R", "RightHand"},     {"UpperLeg_L", "LeftUpLeg"}, {"LowerLeg_L", "LeftLeg"},
      {"Foot_L", "LeftFoot"},          {"Toes_L", "LeftToeBase"},   {"UpperLeg_R", "RightUpLeg"}, {"LowerLeg_R", "RightLeg"},
      {"Foot_R", "RightFoot"},         {"Toes_R", "RightToeBase"}};
  std::mt19937 rng(19);
  std::vector<Quat> turn(size_t(s.size()));
  for (auto& q : turn) q = test::randomQuat(rng);
  const Quat zup = quatFromAxisAngle({1, 0, 0}, kPi / 2);  // Y up -> Z up
  Motion c = m;
  for (int j = 0; j < s.size(); ++j) {
    const int p = s.parents[j];
    ASSERT_TRUE(cmu.count(s.names[size_t(j)])) << s.names[size_t(j)];
    c.skeleton.names[size_t(j)] = cmu.at(s.names[size_t(j)]);
    const Quat bp = p < 0 ? zup.inverse() : turn[size_t(p)];
    c.skeleton.offsets[j] = bp.inverse().rotate(s.offsets[j]);
  }
  for (int f = 0; f < m.frames; ++f)
    for (int j = 0; j < s.size(); ++j) {
      const int p = s.parents[j];
      const Quat bp = p < 0 ? zup.inverse() : turn[size_t(p)];
      c.rotation(f, j) = normalize(bp.inverse() * m.rotation(f, j) * turn[size_t(j)]);
      c.position(f, j) = bp.inverse().rotate(m.position(f, j));
    }
  const std::string file = test::tempDir("cmu-like") + "/walk.bvh";
  EulerOrder zxy;
  ASSERT_TRUE(EulerOrder::parse("ZXY", zxy));
  std::vector<BvhChannels> layout(size_t(s.size()), BvhChannels::rotationOnly(zxy));
  layout[0] = layout[1] = BvhChannels::positionAndRotation(zxy);
  writeBvh(file, c, &layout, {0.01, 9});
  const BvhClip back = readBvh(file);
  EXPECT_NEAR(back.units.metres_per_unit, 0.01, 1e-12);  // detected
  const Motion& on_c = back.motion;

  // Each file found by its roles, standing in its own motion's mean pose.
  auto rigOf = [](const Motion& x, const std::string& name) {
    HumanoidRig r{x.skeleton, mapHumanoid(x.skeleton, name, {}, &x), {}};
    if (!restStands(r.skeleton, r.map)) r.standing = meanPose(x);
    return r;
  };
  const HumanoidRig rb = rigOf(m, bandai), rc = rigOf(on_c, file);
  EXPECT_FALSE(restStands(rc.skeleton, rc.map));
  // Bandai onto the CMU-like rig is the conversion the test made; and back is Bandai's own.
  const Retarget there(rb, rc), home(rc, rb);
  EXPECT_NEAR(there.rootScale(), 1.0, 1e-6);
  const Motion got = there.apply(m), round = home.apply(got);
  double there_deg = 0, there_mm = 0, round_deg = 0, round_mm = 0;
  std::vector<Vec3> p0, p1, p2, p3;
  std::vector<Quat> q0, q1, q2, q3;
  for (int f = 0; f < m.frames; f += 7) {
    forwardKinematics(on_c, f, p0, q0);
    forwardKinematics(got, f, p1, q1);
    forwardKinematics(m, f, p2, q2);
    forwardKinematics(round, f, p3, q3);
    for (int j = 1; j < s.size(); ++j) {  // joint_Root has no role: it stays at rest
      there_deg = std::max(there_deg, radToDeg(angleBetween(q0[size_t(j)], q1[size_t(j)])));
      there_mm = std::max(there_mm, 1000 * length(p0[size_t(j)] - p1[size_t(j)]));
      round_deg = std::max(round_deg, radToDeg(angleBetween(q2[size_t(j)], q3[size_t(j)])));
      round_mm = std::max(round_mm, 1000 * length(p2[size_t(j)] - p3[size_t(j)]));
    }
  }
  std::printf("onto the CMU-like rig: %.2g deg, %.2g mm from the conversion; back: %.2g deg, %.2g mm\n", there_deg, there_mm, round_deg, round_mm);
  EXPECT_LT(there_deg, 0.5);
  EXPECT_LT(there_mm, 1.0);
  EXPECT_LT(round_deg, 0.5);
  EXPECT_LT(round_mm, 1.0);
}

}  // namespace
}  // namespace mocha
