// How long a long clip takes to open and play in the viewer page (issue 17: a 10-minute clip at
// 120 fps must open and play without stutter). A BVH clip (default: a Bandai walk) resampled to
// --fps and repeated to --minutes is written, read by mocha's reader, made into a page, and opened
// in headless Chromium, which reports when its script started and when the motions were read,
// then times posing (the script's work per displayed frame) and drawing (software WebGL here, a
// GPU's in a user's browser) at frames spread over the clip.
//
//   build/bench/viewer_load_bench [CLIP.bvh] [--minutes 10] [--fps 120] [--frames 200]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/core/motion_ops.h"
#include "mocha/data/dataset.h"
#include "mocha/format/bvh.h"
#include "mocha/view/page.h"
#include "mocha/view/render.h"

using namespace mocha;

namespace {

double msSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, size_t(p * double(v.size() - 1) + 0.5))];
}

// `m` repeated until it has `frames` frames (each repeat continues from where the last ended).
Motion repeatTo(const Motion& m, int frames) {
  Motion o;
  o.skeleton = m.skeleton;
  o.frame_time = m.frame_time;
  o.resize(frames);
  Vec3 shift{0, 0, 0};
  for (int f = 0; f < frames; ++f) {
    const int g = f % m.frames;
    if (g == 0 && f > 0) {
      const Vec3 d = m.position(m.frames - 1, 0) - m.position(0, 0);
      shift = shift + Vec3{d.x, 0, d.z};
    }
    for (int j = 0; j < m.joints(); ++j) {
      o.rotation(f, j) = m.rotation(g, j);
      o.position(f, j) = m.position(g, j) + (j == 0 ? shift : Vec3{0, 0, 0});
    }
  }
  return o;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    std::string clip;
    double minutes = 10, fps = 120;
    int timed = 200;
    for (int i = 1; i < argc; ++i) {
      auto value = [&](const char* flag) {
        if (i + 1 >= argc) fail(std::string(flag) + " needs a value");
        return std::string(argv[++i]);
      };
      if (!std::strcmp(argv[i], "--minutes")) minutes = std::atof(value("--minutes").c_str());
      else if (!std::strcmp(argv[i], "--fps")) fps = std::atof(value("--fps").c_str());
      else if (!std::strcmp(argv[i], "--frames")) timed = std::atoi(value("--frames").c_str());
      else if (argv[i][0] == '-') fail(std::string("unknown option ") + argv[i]);
      else clip = argv[i];
    }
    if (!(minutes > 0 && minutes <= 60) || !(fps >= 1 && fps <= 1000) || timed < 1) fail("--minutes 0-60, --fps 1-1000, --frames >= 1");
    if (clip.empty()) clip = resolveDatasetPath("bandai-namco-1") + "/data/dataset-1_walk_normal_001.bvh";
    if (findBrowser().empty()) {
      std::printf("viewer_load_bench: no Chromium on PATH (scripts/setup.sh installs it): nothing measured\n");
      return 0;
    }
    const BvhClip in = readBvh(clip);
    const int frames = int(minutes * 60 * fps + 0.5);
    const Motion longer = repeatTo(resampleMotion(in.motion, fps), frames);
    const std::string dir = (std::filesystem::temp_directory_path() / "mocha-viewer-bench").string();
    std::filesystem::create_directories(dir);
    const std::string path = dir + "/long.bvh";
    writeBvh(path, longer, &in.channels, {in.units.metres_per_unit, 4});
    const double mb = double(std::filesystem::file_size(path)) / 1e6;

    auto t0 = std::chrono::steady_clock::now();
    const ViewerMotion vm = loadViewerMotion(path, "long");
    const double read_ms = msSince(t0);
    ViewerOptions o;
    o.capture.width = 800;
    o.capture.height = 450;
    o.capture.fps = 0;
    o.capture.timing = timed;
    t0 = std::chrono::steady_clock::now();
    const std::string page = viewerPage({vm}, o);
    const double page_ms = msSince(t0);
    t0 = std::chrono::steady_clock::now();
    const CaptureResult r = capturePage({vm}, o);
    const double browser_ms = msSince(t0);
    const nlohmann::json t = nlohmann::json::parse(r.report)["timing"];
    const std::vector<double> pose = t["pose"], draw = t["draw"];
    std::printf("viewer_load_bench: %s as %.4g min at %.4g fps: %d frames, %d joints, BVH %.1f MB, page %.1f MB\n", clip.c_str(), minutes, fps, frames,
                longer.joints(), mb, double(page.size()) / 1e6);
    std::printf("  mocha: read the BVH %.0f ms, make the page %.0f ms\n", read_ms, page_ms);
    std::printf("  browser: script started %.0f ms after the page was asked for, motions read at %.0f ms, page ready at %.0f ms "
                "(headless Chromium start to exit: %.0f ms)\n",
                double(t["started"]), double(t["loaded"]), double(t["ready"]), browser_ms);
    std::printf("  per displayed frame over %d frames: pose median %.3f ms, p99 %.3f, max %.3f; draw (software WebGL) median %.2f ms, p99 %.2f\n",
                timed, percentile(pose, 0.5), percentile(pose, 0.99), percentile(pose, 1.0), percentile(draw, 0.5), percentile(draw, 0.99));
    std::printf("  pose p99 against a 60 Hz display's 16.7 ms budget: %.1f%%\n", 100 * percentile(pose, 0.99) / (1000.0 / 60));
    std::filesystem::remove_all(dir);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "viewer_load_bench: %s\n", e.what());
    return 1;
  }
}
