// Every clip of the real datasets (when ../shared/datasets is there): parses, round-trips through
// the writer, maps to its skeleton profile and yields finite features.
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <mutex>
#include <thread>

#include "mocha/core/error.h"
#include "mocha/core/features.h"
#include "mocha/data/augment.h"
#include "mocha/data/dataset.h"
#include "mocha/format/bvh.h"
#include "test_util.h"

namespace mocha {
namespace {

struct Outcome {
  std::mutex mu;
  std::vector<std::string> problems;
  std::atomic<long long> frames{0};
  void add(const std::string& p) {
    std::lock_guard<std::mutex> lock(mu);
    if (problems.size() < 20) problems.push_back(p);
  }
};

void checkClip(const ClipInfo& clip, const std::string& profile_name, Outcome& out) {
  BvhClip c = readBvh(clip.path);
  out.frames += c.motion.frames;
  // Round trip in the file's own units and layout.
  BvhWriteOptions wo;
  wo.metres_per_unit = c.units.metres_per_unit;
  BvhClip back = parseBvh(formatBvh(c.motion, &c.channels, wo), clip.path + " (rewritten)", {c.units.metres_per_unit});
  double worst_rot = 0, worst_pos = 0;
  for (size_t i = 0; i < c.motion.rotations.size(); ++i) {
    worst_rot = std::max(worst_rot, radToDeg(angleBetween(c.motion.rotations[i], back.motion.rotations[i])));
    Vec3 d = c.motion.positions[i] - back.motion.positions[i];
    worst_pos = std::max({worst_pos, std::abs(d.x), std::abs(d.y), std::abs(d.z)});
  }
  if (worst_rot > 1e-4 || worst_pos > 1e-6)
    out.add(clip.path + ": round trip off by " + std::to_string(worst_rot) + " deg, " + std::to_string(worst_pos) + " m");
  SkeletonMap map;
  if (detectProfile(c.motion.skeleton, &map) < 0 || map.profile.name != profile_name) {
    out.add(clip.path + ": does not map to profile " + profile_name);
    return;
  }
  FeatureOptions fo;
  Motion net = resampleMotion(extractMotion(c.motion, map), fo.fps);
  ClipFrames cf = buildClipFrames(net, map, fo);
  WindowFeatures w;
  for (int end = 0; end < cf.frames; end += 45) {
    computeWindow(cf, end, fo.window, w);
    for (const auto* v : {&w.X, &w.Y, &w.root})
      for (float x : *v)
        if (!std::isfinite(x)) {
          out.add(clip.path + ": non-finite feature at frame " + std::to_string(end));
          return;
        }
  }
}

void checkDataset(const std::string& name, const std::string& profile, size_t expect_clips, long long expect_frames) {
  const std::string root = test::datasetsDir();
  if (root.empty()) GTEST_SKIP() << "../shared/datasets not found: real-data test skipped";
  DatasetOptions o;
  o.cache_dir = MOCHA_TEST_CACHE_DIR;
  o.quiet = true;
  DatasetIndex idx = indexDataset(root + "/" + name, o);
  ASSERT_EQ(idx.clips.size(), expect_clips);
  Outcome out;
  std::atomic<size_t> next{0};
  auto worker = [&] {
    for (size_t i; (i = next++) < idx.clips.size();) {
      try {
        checkClip(idx.clips[i], profile, out);
      } catch (const Error& e) {
        out.add(e.what());
      }
    }
  };
  std::thread t(worker);
  worker();
  t.join();
  EXPECT_EQ(out.frames.load(), expect_frames);
  for (const auto& p : out.problems) ADD_FAILURE() << p;
}

TEST(RealData, BandaiDataset1) { checkDataset("bandai-namco-1", "bandai", 174, 31914); }
TEST(RealData, BandaiDataset2) { checkDataset("bandai-namco-2.tar.xz", "bandai", 2832, 373986); }
TEST(RealData, XiaSubset) { checkDataset("xia-subset", "cmu31", 32, 5606); }

}  // namespace
}  // namespace mocha

namespace mocha {
namespace {

// Mirrored Bandai data must look like Bandai data: every joint's mean local rotation over the
// whole of dataset 1 is (nearly) the same before and after mirroring (distances 0.02 to 0.16).
// A wrong bone twist shows up as a large distance: the reference code's fixed LMM sign pattern
// gives 1.4 to 2.8 on Bandai's spine, shoulders and legs.
TEST(RealData, MirroredBandaiKeepsEachJointsRotationStatistics) {
  const std::string root = test::datasetsDir();
  if (root.empty()) GTEST_SKIP() << "../shared/datasets not found: real-data test skipped";
  DatasetIndex idx = indexDataset(root + "/bandai-namco-1");
  const SkeletonProfile profile = findProfile("bandai");
  std::vector<Motion> motions;
  SkeletonMap map;
  for (const auto& c : idx.clips) {
    BvhClip clip = readBvh(c.path);
    map = mapSkeleton(profile, clip.motion.skeleton, c.path);
    motions.push_back(extractMotion(clip.motion, map));
  }
  std::vector<const Motion*> first;
  for (size_t i = 0; i < 16; ++i) first.push_back(&motions[i]);
  const MirrorFrames fr = detectMirrorFrames(map, first);
  const int J = map.joints();
  std::vector<Mat3> a(J, Mat3::diagonal(0, 0, 0)), b = a;
  long long n = 0;
  for (const auto& m : motions) {
    Motion mm = mirrorMotion(m, map, fr);
    for (int f = 0; f < m.frames; ++f, ++n)
      for (int j = 0; j < J; ++j) {
        Mat3 x = matrixFromQuat(m.rotation(f, j)), y = matrixFromQuat(mm.rotation(f, j));
        for (int r = 0; r < 3; ++r)
          for (int c = 0; c < 3; ++c) {
            a[j].m[r][c] += x.m[r][c];
            b[j].m[r][c] += y.m[r][c];
          }
      }
  }
  for (int j = 1; j < J; ++j) {
    double d = 0;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) d += std::pow((a[j].m[r][c] - b[j].m[r][c]) / n, 2);
    EXPECT_LT(std::sqrt(d), 0.3) << map.skeleton.names[j];
    std::printf("  %-12s mean local rotation distance after mirroring %.3f\n", map.skeleton.names[j].c_str(), std::sqrt(d));
  }
}

}  // namespace
}  // namespace mocha
