// The humanoid mapping (core/humanoid.h) on the real datasets' BVH skeletons: Bandai's, and the
// CMU skeleton of every Xia clip.
#include <gtest/gtest.h>

#include <filesystem>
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

}  // namespace
}  // namespace mocha
