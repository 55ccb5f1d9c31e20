// The viewer page in a real browser (headless Chromium; skipped without one): what it loads, where
// it draws the joints, and that its pictures are not blank.
#include "mocha/view/render.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/core/skeleton.h"
#include "mocha/format/bvh.h"
#include "test_util.h"

namespace mocha {
namespace {

#define SKIP_WITHOUT_BROWSER()                                                                                        \
  if (findBrowser().empty()) GTEST_SKIP() << "no Chromium on PATH (scripts/setup.sh installs Debian's chromium): "  \
                                             "the browser tests were skipped"

bool isPng(const std::string& bytes) { return bytes.size() > 8 && bytes.compare(0, 8, "\x89PNG\r\n\x1a\n") == 0; }

TEST(ViewerInBrowser, DrawsEveryJointWhereTheFilesOwnKinematicsPutIt) {
  SKIP_WITHOUT_BROWSER();
  const std::string dir = test::tempDir("render");
  // Two skeletons' worth of differences: rates, units, lengths.
  const Motion a = test::syntheticMotion(test::mochaSkeleton(), 40, 30, 3);
  const Motion b = test::syntheticMotion(test::mochaSkeleton(), 50, 60, 5);
  writeBvh(dir + "/a.bvh", a, nullptr);
  writeBvh(dir + "/b.bvh", b, nullptr, {0.001, 6});
  const std::vector<ViewerMotion> motions = {loadViewerMotion(dir + "/a.bvh", "walk"), loadViewerMotion(dir + "/b.bvh", "fast")};
  ViewerOptions o;
  o.capture.width = 320;
  o.capture.height = 200;
  o.capture.fps = 0;  // the report alone
  const int frame_a = 17;
  const double t = frame_a * motions[0].frame_time;
  o.capture.probe_times = {t};
  const CaptureResult r = capturePage(motions, o);
  const nlohmann::json rep = nlohmann::json::parse(r.report);
  // Every motion loaded, with its frame count.
  ASSERT_EQ(rep["motions"].size(), 2u);
  EXPECT_EQ(rep["motions"][0]["name"], "walk");
  EXPECT_EQ(rep["motions"][0]["frames"], 40);
  EXPECT_EQ(rep["motions"][1]["frames"], 50);
  EXPECT_TRUE(r.frames.empty());
  // The camera's matrix (column-major), to project our own forward kinematics.
  std::vector<double> cam = rep["camera"].get<std::vector<double>>();
  ASSERT_EQ(cam.size(), 16u);
  auto project = [&](const Vec3& p) {
    const double x = cam[0] * p.x + cam[4] * p.y + cam[8] * p.z + cam[12];
    const double y = cam[1] * p.x + cam[5] * p.y + cam[9] * p.z + cam[13];
    const double w = cam[3] * p.x + cam[7] * p.y + cam[11] * p.z + cam[15];
    return std::pair<double, double>{(x / w * 0.5 + 0.5) * 320, (-y / w * 0.5 + 0.5) * 200};
  };
  const nlohmann::json& at = rep["joints"][0];
  const Motion* files[2] = {&a, &b};
  for (int k = 0; k < 2; ++k) {
    const Motion& m = *files[k];
    const nlohmann::json& drawn = at[k];
    const int frame = drawn["frame"];
    EXPECT_EQ(frame, int(std::lround(t * m.fps())));
    std::vector<Vec3> gpos;
    std::vector<Quat> grot;
    forwardKinematics(m, frame, gpos, grot);
    const std::vector<std::string> names = rep["motions"][k]["joints"];
    const double lane_x = drawn["lane"][0], lane_z = drawn["lane"][1];
    int compared = 0;
    for (size_t i = 0; i < names.size(); ++i) {
      const int j = m.skeleton.find(names[i]);
      if (j < 0) continue;  // the page's end-site nodes
      const Vec3 expect = gpos[size_t(j)] + Vec3{lane_x, 0, lane_z};
      const auto& w = drawn["world"][i];
      EXPECT_NEAR(double(w[0]), expect.x, 1e-4) << names[i];
      EXPECT_NEAR(double(w[1]), expect.y, 1e-4) << names[i];
      EXPECT_NEAR(double(w[2]), expect.z, 1e-4) << names[i];
      const auto [sx, sy] = project(expect);
      EXPECT_NEAR(double(drawn["screen"][i][0]), sx, 0.05) << names[i];
      EXPECT_NEAR(double(drawn["screen"][i][1]), sy, 0.05) << names[i];
      EXPECT_GT(sx, 0);
      EXPECT_LT(sx, 320);  // in the picture
      ++compared;
    }
    EXPECT_EQ(compared, m.joints());
  }
}

TEST(ViewerInBrowser, PicturesAreNotBlankAndComeOutAsAskedFor) {
  SKIP_WITHOUT_BROWSER();
  const std::string dir = test::tempDir("render");
  writeBvh(dir + "/a.bvh", test::syntheticMotion(test::mochaSkeleton(), 30, 30, 7), nullptr);
  const std::vector<ViewerMotion> motions = {loadViewerMotion(dir + "/a.bvh")};
  ViewerOptions o;
  o.capture.width = 160;
  o.capture.height = 120;
  o.capture.start = 0;
  o.capture.end = 9.0 / 30;
  o.capture.fps = 30;
  const CaptureResult r = capturePage(motions, o);
  ASSERT_EQ(r.frames.size(), 10u);
  const nlohmann::json rep = nlohmann::json::parse(r.report);
  ASSERT_EQ(rep["filled"].size(), 10u);
  for (size_t i = 0; i < r.frames.size(); ++i) {
    EXPECT_TRUE(isPng(r.frames[i])) << i;
    EXPECT_GT(double(rep["filled"][i]), 0.005) << "frame " << i << " is nearly all background";
  }
  RenderOptions ro;
  ro.width = 160;
  ro.height = 120;
  EXPECT_EQ(renderMotions(dir + "/one.png", motions, ro), 1);
  EXPECT_TRUE(isPng(readFile(dir + "/one.png")));
  if (!findProgram("ffmpeg").empty()) {
    ro.first_frame = 5;
    ro.last_frame = 14;
    EXPECT_EQ(renderMotions(dir + "/clip.gif", motions, ro), 10);
    EXPECT_EQ(readFile(dir + "/clip.gif").compare(0, 6, "GIF89a"), 0);
  } else {
    std::printf("no ffmpeg on PATH: the GIF part was skipped\n");
  }
}

TEST(Render, BadRequestsAreRefusedByName) {
  const std::string dir = test::tempDir("render");
  writeBvh(dir + "/a.bvh", test::syntheticMotion(test::mochaSkeleton(), 30, 30, 7), nullptr);
  const std::vector<ViewerMotion> motions = {loadViewerMotion(dir + "/a.bvh")};
  RenderOptions ro;
  auto message = [&](const std::string& path, const RenderOptions& opt) {
    try {
      renderMotions(path, motions, opt);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message(dir + "/clip.avi", ro).find(".png, .gif or .mp4"), std::string::npos);
  RenderOptions frames = ro;
  frames.first_frame = 10;
  frames.last_frame = 40;
  EXPECT_NE(message(dir + "/clip.png", frames).find("0:29"), std::string::npos);
  RenderOptions size = ro;
  size.width = 5;
  EXPECT_NE(message(dir + "/clip.png", size).find("--size"), std::string::npos);
  RenderOptions browser = ro;
  browser.browser = dir + "/no-such-browser";
  EXPECT_NE(message(dir + "/clip.png", browser).find("no Chromium"), std::string::npos);
  EXPECT_FALSE(std::ifstream(dir + "/clip.png").good());  // nothing half-written
}

TEST(Render, TimelineIsTheFinestRateToTheLongestEnd) {
  ViewerMotion a, b;
  a.frame_time = 1.0 / 30;
  a.frames = 31;  // 1 s
  b.frame_time = 1.0 / 120;
  b.frames = 121;  // 1 s
  const Timeline t = viewerTimeline({a, b});
  EXPECT_NEAR(t.frame_time, 1.0 / 120, 1e-12);
  EXPECT_EQ(t.frames, 121);
  a.frames = 61;  // 2 s
  EXPECT_EQ(viewerTimeline({a, b}).frames, 241);
}

}  // namespace
}  // namespace mocha
