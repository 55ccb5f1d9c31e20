// Time to parse and build features for all of Bandai Namco dataset 2 (about 374,000 frames).
//
//   build/bench/dataset_features_bench [--data PATH] [--threads N]
//
// Phases, each over every clip: (1) parse the BVH files; (2) map to the profile, resample to
// 60 fps and build the per-frame database (reference frames, velocities, contacts); (3) compute
// X / Y / root features of every window (T = 60, stride 20, as the training windows); then
// (4) the whole `mocha dataset build` pipeline (mirroring and the proportion-changed
// characters included, so it converts about 2.5x the frames). Prints seconds and frames/s.
#include <chrono>
#include <cstdio>
#include <cstring>
#include <string>

#include "mocha/core/error.h"
#include "mocha/data/dataset_cache.h"
#include "mocha/data/parallel.h"
#include "mocha/format/bvh.h"
#include "mocha/format/network_motion.h"

using namespace mocha;

namespace {
double now() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }
}  // namespace

int main(int argc, char** argv) {
  std::string data = "bandai-namco-2";
  int threads = 0;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--data") && i + 1 < argc) data = argv[++i];
    else if (!std::strcmp(argv[i], "--threads") && i + 1 < argc) threads = std::atoi(argv[++i]);
    else {
      std::fprintf(stderr, "usage: %s [--data PATH] [--threads N]\n", argv[0]);
      return 2;
    }
  }
  try {
    const int T = threadCount(threads);
    double t0 = now();
    DatasetOptions dopt;
    dopt.quiet = true;
    DatasetIndex idx = indexDataset(data, dopt);
    const int n = int(idx.clips.size());
    std::printf("dataset %s: %d clips, %d threads (index and unpack: %.1f s)\n", data.c_str(), n, T, now() - t0);

    std::vector<long long> frames(n);
    double t = now();
    parallelFor(n, T, [&](int i) { frames[i] = readBvh(idx.clips[i].path).motion.frames; });
    const double parse_s = now() - t;
    long long total = 0;
    for (long long f : frames) total += f;
    std::printf("1 parse BVH            %7.2f s  %9.0f frames/s  (%lld frames)\n", parse_s, total / parse_s, total);

    const SkeletonProfile profile = findProfile("bandai");
    FeatureOptions fo;
    std::vector<ClipFrames> clips(n);
    SkeletonMap map;
    t = now();
    parallelFor(n, T, [&](int i) {
      SkeletonMap m;
      Motion net = loadNetworkMotion(idx.clips[i].path, profile, fo.fps, m);
      clips[i] = buildClipFrames(net, m, fo);
      if (i == 0) map = m;
    });
    const double convert_s = now() - t;
    long long frames60 = 0;
    for (const auto& c : clips) frames60 += c.frames;
    std::printf("2 parse + database     %7.2f s  %9.0f frames/s  (%lld frames at 60 fps)\n", convert_s, total / convert_s, frames60);

    std::vector<long long> windows(n);
    t = now();
    parallelFor(n, T, [&](int i) {
      WindowFeatures w;
      for (int s : windowStarts(clips[i].frames, fo.window, 20)) {
        computeWindow(clips[i], s + fo.window - 1, fo.window, w);
        ++windows[i];
      }
    });
    const double window_s = now() - t;
    long long nw = 0;
    for (long long w : windows) nw += w;
    std::printf("3 window features      %7.2f s  %9.0f windows/s  (%lld windows of %d frames)\n", window_s, nw / window_s, nw, fo.window);
    std::printf("  parse + features     %7.2f s  for %lld source frames  (target: under 60 s)\n", convert_s + window_s, total);
    clips.clear();

    DatasetBuildOptions bo;
    bo.sources = {data};
    bo.threads = threads;
    bo.progress = false;
    bo.dataset.quiet = true;
    t = now();
    DatasetCache cache = buildDatasetCache(bo);
    const double build_s = now() - t;
    std::printf("4 mocha dataset build  %7.2f s  (%zu entries, %lld frames at 60 fps, mirror on, %zu characters)\n", build_s,
                cache.entries.size(), cache.totalFrames(), cache.characters.size());
  } catch (const Error& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
  return 0;
}
