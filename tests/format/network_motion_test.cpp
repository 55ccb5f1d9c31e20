// Real BVH files onto the network joints: every clip of the datasets is recognised as its profile,
// and loadNetworkMotion refuses what it cannot use, naming the file.
#include "mocha/format/network_motion.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "mocha/core/error.h"
#include "mocha/format/bvh.h"
#include "test_util.h"

namespace mocha {
namespace {

TEST(NetworkMotion, RealDataMapsToItsProfile) {
  const std::string root = test::datasetsDir();
  if (root.empty()) GTEST_SKIP() << "../shared/datasets not found: real-data test skipped";
  for (auto [sub, name] : {std::pair{"bandai-namco-1/data", "bandai"}, std::pair{"xia-subset", "cmu31"}}) {
    int files = 0;
    for (auto& e : std::filesystem::recursive_directory_iterator(root + "/" + sub)) {
      if (e.path().extension() != ".bvh") continue;
      BvhClip c = readBvh(e.path().string());
      SkeletonMap map;
      ASSERT_GE(detectProfile(c.motion.skeleton, &map), 0) << e.path();
      EXPECT_EQ(map.profile.name, name);
      ++files;
    }
    EXPECT_GT(files, 30);
  }
}

TEST(NetworkMotion, LoadsOntoTheProfileAtTheAskedRate) {
  const std::string dir = test::tempDir("network-motion");
  const Motion m = test::syntheticMotion(test::mochaSkeleton(), 61, 60);
  writeBvh(dir + "/walk.bvh", m, nullptr, {});
  SkeletonMap map;
  const Motion net = loadNetworkMotion(dir + "/walk.bvh", findProfile("mocha24"), 30, map);
  EXPECT_EQ(map.profile.name, "mocha24");
  EXPECT_EQ(net.joints(), map.joints());
  EXPECT_NEAR(net.fps(), 30.0, 1e-9);
  EXPECT_EQ(net.frames, 31);
  std::ofstream(dir + "/one.bvh") << "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
                                     "  End Site\n  {\n    OFFSET 0 1 0\n  }\n}\nMOTION\nFrames: 1\nFrame Time: 0.0166667\n0 0 0 0 0 0\n";
  try {
    loadNetworkMotion(dir + "/one.bvh", findProfile("mocha24"), 30, map);
    FAIL() << "a one-frame clip was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(dir + "/one.bvh"), std::string::npos) << e.what();
  }
}

// The floor a bundle records (where retargeted inputs' toes go): read back as written, NaN where
// none, refused where it is not a height.
TEST(NetworkMotion, TheModelsFloorIsRecordedInItsMetadata) {
  ModelBundle b;
  EXPECT_TRUE(std::isnan(modelFloor(b)));
  setModelFloor(b, 0.042);
  EXPECT_EQ(modelFloor(b), 0.042);
  EXPECT_THROW(setModelFloor(b, std::nan("")), Error);
  b.metadata_json = R"({"floor_m": "low"})";
  try {
    modelFloor(b);
    FAIL() << "a floor that is not a number was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("floor_m"), std::string::npos) << e.what();
  }
  b.metadata_json = R"({"floor_m": 3})";
  EXPECT_THROW(modelFloor(b), Error);
}

}  // namespace
}  // namespace mocha
