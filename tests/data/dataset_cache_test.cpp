#include "mocha/data/dataset_cache.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "data_fixtures.h"
#include "test_util.h"

namespace mocha {
namespace {

struct Built {
  std::string data, chars, cache;
  DatasetBuildOptions opt;
};

Built buildSmall() {
  Built b;
  b.data = test::makeBandaiLikeDataset("toy", {"walk", "run"}, {"normal", "proud"}, 3, 100);
  b.chars = test::tempDir("chars");
  writeFileAtomic(b.chars + "/proud.json",
                  R"({"format": "mocha-character", "version": 1, "name": "proud", "clips": {"dataset": "toy", "style": "proud"}})");
  writeFileAtomic(b.chars + "/longarms.json",
                  R"({"format": "mocha-character", "version": 1, "name": "longarms", "clips": {"dataset": "toy", "style": "proud"},
                      "bone_scale": {"joints": {"LeftForeArm": 2, "RightForeArm": 2}}})");
  b.cache = test::tempDir("cache") + "/toy.mdc";
  b.opt.sources = {b.data};
  b.opt.characters = b.chars;
  b.opt.features.fps = 30;
  b.opt.features.window = 30;
  b.opt.stats_stride = 10;
  b.opt.progress = false;
  return b;
}

TEST(DatasetCache, BuildWriteReadRoundTrip) {
  Built b = buildSmall();
  DatasetCache c = buildDatasetCache(b.opt);
  EXPECT_EQ(c.map.profile.name, "mocha24");
  // 12 clips; the 6 proud clips are in two characters; everything mirrored.
  EXPECT_EQ(c.entries.size(), size_t((6 + 6 * 2) * 2));
  EXPECT_EQ(c.characters.size(), 2u);
  EXPECT_GT(c.stats.windows, 0);
  writeDatasetCache(b.cache, c);
  DatasetCache r = readDatasetCache(b.cache);
  EXPECT_EQ(r.fingerprint, c.fingerprint);
  ASSERT_EQ(r.entries.size(), c.entries.size());
  for (size_t i = 0; i < c.entries.size(); ++i) {
    const auto &a = c.entries[i].frames, &z = r.entries[i].frames;
    EXPECT_EQ(r.entries[i].character, c.entries[i].character);
    EXPECT_EQ(r.entries[i].mirrored, c.entries[i].mirrored);
    ASSERT_EQ(a.frames, z.frames);
    for (size_t k = 0; k < a.pos.size(); ++k) {
      ASSERT_EQ(a.pos[k].x, z.pos[k].x);
      ASSERT_EQ(a.rot[k].w, z.rot[k].w);
      ASSERT_EQ(a.rot[k].x, z.rot[k].x);
      ASSERT_EQ(a.rot[k].y, z.rot[k].y);
      ASSERT_EQ(a.rot[k].z, z.rot[k].z);
      ASSERT_EQ(a.pos[k].y, z.pos[k].y);
      ASSERT_EQ(a.pos[k].z, z.pos[k].z);
      ASSERT_EQ(a.vel[k].y, z.vel[k].y);
      ASSERT_EQ(a.ang[k].x, z.ang[k].x) << k;
    }
    EXPECT_EQ(a.contacts, z.contacts);
  }
  EXPECT_EQ(r.stats.x_mean, c.stats.x_mean);
  EXPECT_EQ(r.stats.y_std, c.stats.y_std);
  EXPECT_EQ(r.mirror_frames.A.size(), size_t(24));
  // Identical windows from the cache.
  WindowFeatures w1, w2;
  computeWindow(c.entries[3].frames, 50, 30, w1);
  computeWindow(r.entries[3].frames, 50, 30, w2);
  for (size_t k = 0; k < w1.X.size(); ++k) ASSERT_EQ(w1.X[k], w2.X[k]) << "index " << k << " channel " << k % 15;
  // The long-armed character really has long forearms (Y carries the proportions).
  const CacheEntry* plain = nullptr;
  const CacheEntry* longer = nullptr;
  for (const auto& e : r.entries) {
    if (e.mirrored || e.clip.style != "proud") continue;
    if (e.character == "proud" && !plain) plain = &e;
    if (e.character == "longarms" && !longer) longer = &e;
  }
  ASSERT_TRUE(plain && longer);
  const int hand = r.map.skeleton.find("LeftHand") + 1;
  EXPECT_NEAR(length(longer->frames.pos[hand]), 2 * length(plain->frames.pos[hand]), 1e-5);
}

TEST(DatasetCache, StatisticsAreMeansOfTrainingWindows) {
  Built b = buildSmall();
  b.opt.mirror = false;
  DatasetCache c = buildDatasetCache(b.opt);
  double sum = 0;
  long long n = 0;
  WindowFeatures w;
  const int ch = 0 * 15 + 1;  // hips height
  for (const auto& e : c.entries) {
    if (e.clip.split != Split::Train) continue;
    for (int s : windowStarts(e.frames.frames, 30, 10)) {
      computeWindow(e.frames, s + 29, 30, w);
      for (int t = 0; t < 30; ++t, ++n) sum += w.X[size_t(t) * 24 * 15 + ch];
    }
  }
  EXPECT_NEAR(c.stats.x_mean[ch], sum / n, 1e-5);
  for (float s : c.stats.x_std) EXPECT_GT(s, 0.f);
}

// The floor a bundle records: the training clips' median lower-toe height, which follows the
// clips when they stand higher, and which needs the profile's toes.
TEST(DatasetCache, TheTrainingFloorFollowsTheTrainingClips) {
  Built b = buildSmall();
  b.opt.mirror = false;
  DatasetCache c = buildDatasetCache(b.opt);
  const double floor = trainingFloor(c);
  EXPECT_TRUE(std::isfinite(floor));
  EXPECT_LT(std::abs(floor), 0.5);
  DatasetCache raised = c;
  for (CacheEntry& e : raised.entries)
    for (int f = 0; f < e.frames.frames; ++f) e.frames.pos[e.frames.at(f, 0)].y += 0.1f;
  EXPECT_NEAR(trainingFloor(raised), floor + 0.1, 1e-5);
  // Only the test split higher: the training split's floor stays.
  DatasetCache test_only = c;
  for (CacheEntry& e : test_only.entries)
    if (e.clip.split != Split::Train)
      for (int f = 0; f < e.frames.frames; ++f) e.frames.pos[e.frames.at(f, 0)].y += 0.1f;
  EXPECT_NEAR(trainingFloor(test_only), floor, 1e-9);
  DatasetCache no_toes = c;
  no_toes.map.left_toe = -1;
  EXPECT_THROW(trainingFloor(no_toes), Error);
}

TEST(DatasetCache, CorruptTruncatedAndStaleFilesAreRejected) {
  Built b = buildSmall();
  b.opt.mirror = false;
  DatasetCache c = buildDatasetCache(b.opt);
  writeDatasetCache(b.cache, c);
  const std::string good = readFile(b.cache);
  auto expectError = [&](const std::string& bytes, const std::string& needle) {
    const std::string p = b.cache + ".bad";
    writeFileAtomic(p, bytes);
    try {
      readDatasetCache(p);
      ADD_FAILURE() << "accepted: " << needle;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(p), std::string::npos) << e.what();
    }
  };
  expectError(good.substr(0, good.size() / 2), "truncated");
  expectError(good.substr(0, 10), "not a mocha dataset cache");
  expectError("hello", "not a mocha dataset cache");
  std::string flipped = good;
  flipped[good.size() / 2] ^= 0x40;
  expectError(flipped, "checksum");
  std::string version = good;
  version[8] = 9;
  expectError(version, "version 9");
  // A header whose checksum is right but whose fingerprint is not a number (found by fuzzing).
  for (const std::string bad : {"x", "", "99999999999999999999999"}) {
    test::ContainerParts parts = test::containerParts(good);
    const size_t at = parts.header.find("\"fingerprint\":\"") + 15;
    parts.header = parts.header.substr(0, at) + bad + parts.header.substr(parts.header.find('"', at));
    expectError(test::containerBytes(parts), "fingerprint");
  }
  // A cache written before the container framing (version 1) reads the same.
  {
    const std::string old = b.cache + ".v1";
    writeFileAtomic(old, test::legacyFraming(test::containerParts(good), true));
    const DatasetCache v1 = readDatasetCache(old);
    const DatasetCache v2 = readDatasetCache(b.cache);
    ASSERT_EQ(v1.entries.size(), v2.entries.size());
    EXPECT_EQ(v1.fingerprint, v2.fingerprint);
    EXPECT_EQ(v1.entries.back().frames.rot.size(), v2.entries.back().frames.rot.size());
    EXPECT_EQ(v1.stats.x_mean, v2.stats.x_mean);
    std::string damaged = readFile(old);
    damaged[damaged.size() / 2] ^= 1;
    expectError(damaged, "checksum");
  }
  EXPECT_EQ(staleSources(readDatasetCache(b.cache)), 0);
  // Touch a source: the cache is stale, and the fingerprint changes.
  const std::string src = c.entries[0].clip.path;
  std::ofstream(src, std::ios::app) << "\n";
  EXPECT_EQ(staleSources(readDatasetCache(b.cache, {false, true})), 1);
  try {
    readDatasetCache(b.cache);
    ADD_FAILURE() << "stale cache accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("stale: 1 source file"), std::string::npos) << e.what();
  }
  DatasetIndex idx = indexDataset(b.data);
  EXPECT_NE(datasetFingerprint(b.opt, idx.clips), c.fingerprint);
}

TEST(DatasetCache, MixedSkeletonsAreRefused) {
  Built b = buildSmall();
  b.opt.profile = "bandai";
  try {
    buildDatasetCache(b.opt);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("does not fit profile 'bandai'"), std::string::npos) << e.what();
  }
}

TEST(DatasetCache, WindowStartsFollowTheReference) {
  EXPECT_EQ(windowStarts(100, 60, 20), (std::vector<int>{0, 20, 40}));
  EXPECT_EQ(windowStarts(59, 60, 20), std::vector<int>{});
  EXPECT_EQ(windowStarts(60, 60, 20), std::vector<int>{0});
}

}  // namespace
}  // namespace mocha
