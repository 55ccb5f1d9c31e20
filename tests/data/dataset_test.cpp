#include "mocha/data/dataset.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "mocha/core/error.h"
#include "mocha/format/bvh.h"
#include "data_fixtures.h"
#include "test_util.h"

namespace mocha {
namespace {

TEST(Dataset, IndexesABandaiStyleFolder) {
  const std::string dir = test::makeBandaiLikeDataset("bn", {"walk", "run"}, {"normal", "proud"}, 3);
  DatasetIndex idx = indexDataset(dir);
  ASSERT_EQ(idx.clips.size(), 12u);
  auto by_content = idx.countBy("content");
  EXPECT_EQ(by_content["walk"], 6);
  EXPECT_EQ(idx.countBy("style")["proud"], 6);
  const ClipInfo& c = idx.clips.front();
  EXPECT_EQ(c.dataset, "bn");
  EXPECT_TRUE(std::filesystem::path(c.path).is_absolute()) << c.path;
  EXPECT_EQ(c.take, 1);
}

TEST(Dataset, SplitIsDeterministicAndAboutTenPercent) {
  std::vector<ClipInfo> clips;
  for (int g = 0; g < 20; ++g)
    for (int t = 1; t <= 30; ++t) clips.push_back({"p" + std::to_string(g) + "_" + std::to_string(t), "n", "d", "c" + std::to_string(g), "s", t, Split::Train});
  std::vector<ClipInfo> a = clips, b = clips;
  std::reverse(b.begin(), b.end());
  assignSplit(a);
  assignSplit(b);
  int test = 0;
  for (const auto& c : a) test += c.split == Split::Test;
  EXPECT_EQ(test, 60);  // every tenth take of each group
  // The order clips are given in does not matter.
  for (const auto& x : a)
    for (const auto& y : b) {
      if (x.path == y.path) {
        EXPECT_EQ(x.split, y.split);
      }
    }
  // Single-take groups: about one in ten is held out.
  std::vector<ClipInfo> singles;
  for (int g = 0; g < 500; ++g) singles.push_back({"q" + std::to_string(g), "n", "d", "c" + std::to_string(g), "s", 1, Split::Train});
  assignSplit(singles);
  int held = 0;
  for (const auto& c : singles) held += c.split == Split::Test;
  EXPECT_GT(held, 25);
  EXPECT_LT(held, 80);
}

TEST(Dataset, IndexesXiaNames) {
  const std::string dir = test::tempDir("xia");
  Motion m = test::syntheticMotion(test::mochaSkeleton(), 20, 120);
  for (const char* n : {"angry_01_000", "proud_13_000", "sexy_18_001"}) writeBvh(dir + "/" + n + ".bvh", m, nullptr, {});
  DatasetIndex idx = indexDataset(dir);
  ASSERT_EQ(idx.clips.size(), 3u);
  EXPECT_EQ(idx.clips[0].dataset, "xia");
  EXPECT_EQ(idx.clips[0].style, "angry");
  EXPECT_EQ(idx.clips[0].content, "walk");
  EXPECT_EQ(idx.clips[1].content, "run");
  EXPECT_EQ(idx.clips[2].take, 1);
}

TEST(Dataset, ErrorsNameThePath) {
  EXPECT_THROW(indexDataset("/nonexistent/mocha-data"), Error);
  const std::string dir = test::makeBandaiLikeDataset("bad", {"walk"}, {"normal"}, 1);
  std::ofstream(dir + "/data/bad_walk_normal_001.json") << "{\"content\": 7, \"style\": 0}";
  try {
    indexDataset(dir);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("bad_walk_normal_001.json: content 7"), std::string::npos) << e.what();
  }
  const std::string empty = test::tempDir("empty");
  EXPECT_THROW(indexDataset(empty), Error);
}

TEST(Dataset, RealDatasetsIndex) {
  const std::string root = test::datasetsDir();
  if (root.empty()) GTEST_SKIP() << "../shared/datasets not found: real-data test skipped";
  DatasetIndex b1 = indexDataset(root + "/bandai-namco-1");
  EXPECT_EQ(b1.clips.size(), 174u);
  EXPECT_EQ(b1.countBy("style").size(), 15u);
  EXPECT_EQ(b1.countBy("content").size(), 17u - 1);  // dance-long is absent from the published set
  DatasetIndex x = indexDataset(root + "/xia-subset");
  EXPECT_EQ(x.clips.size(), 32u);
  EXPECT_EQ(x.countBy("style").size(), 8u);
  EXPECT_EQ(x.countBy("content").size(), 4u);
}

}  // namespace
}  // namespace mocha
