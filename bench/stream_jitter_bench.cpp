// Where the streamed output's jitter comes from (docs/eval/README.md, "Output smoothing"): target
// test clips of a 60 fps dataset cache characterized into their own character (the evaluation's
// reconstruction rung: the clip is source and character), streamed at the cache's rate and, for
// comparison, at the model's (the clip resampled). For each clip and their mean:
//   jerk (m/s^3, world joint positions, metrics.h) of the real clip and the 60 Hz output; of the
//   real clip's and the output's even frames and of its odd frames, each as a stream at half the
//   rate; of the model-rate output; then the same with the hips held in place (the root's share);
//   the model-rate output resampled to 60 Hz; the 60 Hz output's joint error against the clip (cm,
//   hips at the origin) and its amplitude (rotationSpread, output over clip).
// --per-joint adds each joint's mean angular speed (rad/s) in the clip and both outputs.
//
//   build/bench/stream_jitter_bench CACHE.mdc MODEL.mocha [--clips N] [--smooth SECONDS] [--per-joint]
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <string>

#include "mocha/core/error.h"
#include "mocha/core/motion_ops.h"
#include "mocha/data/dataset_cache.h"
#include "mocha/eval/evaluate.h"
#include "mocha/eval/metrics.h"
#include "mocha/format/model_bundle.h"
#include "mocha/runtime/characterizer.h"

using namespace mocha;

namespace {

Motion everyOther(const Motion& m, int phase) {
  Motion o;
  o.skeleton = m.skeleton;
  o.frame_time = m.frame_time * 2;
  const int n = (m.frames - phase + 1) / 2;
  o.resize(n);
  for (int f = 0; f < n; ++f)
    for (int j = 0; j < m.joints(); ++j) {
      o.rotation(f, j) = m.rotation(2 * f + phase, j);
      o.position(f, j) = m.position(2 * f + phase, j);
    }
  return o;
}

Motion hipsHeld(const Motion& m) {
  Motion o = m;
  for (int f = 0; f < m.frames; ++f) o.position(f, 0) = m.position(0, 0);
  return o;
}

// Mean joint distance, cm, with both hips at the origin.
double jointError(const Motion& a, const Motion& b) {
  std::vector<Vec3> ga, gb;
  std::vector<Quat> ra, rb;
  Motion a0 = a, b0 = b;
  double sum = 0;
  long long n = 0;
  for (int f = 0; f < std::min(a.frames, b.frames); ++f) {
    a0.position(f, 0) = b0.position(f, 0) = {};
    forwardKinematics(a0, f, ga, ra);
    forwardKinematics(b0, f, gb, rb);
    for (int j = 0; j < a.joints(); ++j, ++n) sum += length(ga[j] - gb[j]);
  }
  return 100 * sum / double(n);
}

double angularSpeed(const Motion& m, int j) {
  double s = 0;
  for (int f = 1; f < m.frames; ++f) s += length(toRotationVector(m.rotation(f, j) * m.rotation(f - 1, j).conjugate()));
  return s * m.fps() / std::max(1, m.frames - 1);
}

int run(int argc, char** argv) {
  if (argc < 3) fail("usage: stream_jitter_bench CACHE.mdc MODEL.mocha [--clips N] [--smooth SECONDS] [--per-joint]");
  int clips = 6;
  bool per_joint = false;
  PoseFilterOptions smoothing;
  for (int i = 3; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--clips") && i + 1 < argc) clips = std::max(1, std::atoi(argv[++i]));
    else if (!std::strcmp(argv[i], "--smooth") && i + 1 < argc) smoothing.halflife = std::atof(argv[++i]);
    else if (!std::strcmp(argv[i], "--per-joint")) per_joint = true;
    else fail(std::string("stream_jitter_bench: unknown argument '") + argv[i] + "'");
  }
  const DatasetCache cache = readDatasetCache(argv[1]);
  const ModelBundle bundle = readModelBundle(argv[2]);
  std::vector<int> own;
  for (size_t e = 0; e < cache.entries.size(); ++e) {
    const CacheEntry& en = cache.entries[e];
    if (!en.mirrored && en.clip.split == Split::Test && !en.character.empty()) own.push_back(int(e));
  }
  if (own.empty()) fail(std::string(argv[1]) + ": no test clips of a character");
  clips = std::min<int>(clips, int(own.size()));
  std::printf("%s, %s, smoothing half-life %.3f s\n", argv[2], argv[1], smoothing.halflife);
  std::printf("%-44s %7s %7s %7s %7s %7s %7s | %7s %7s %7s | %7s %7s %7s\n", "clip (character)", "real", "60Hz", "r-even", "even", "odd",
              "model", "real", "60Hz", "model", "m->60", "err cm", "amp");
  double sums[12] = {0};
  for (int c = 0; c < clips; ++c) {
    const CacheEntry& en = cache.entries[size_t(own[size_t(c) * own.size() / size_t(clips)])];
    const Motion src = motionFromClipFrames(en.frames, cache.map.skeleton);
    CharacterizerOptions co;
    co.character = en.character;
    co.method = MatchMethod::Oracle;
    co.smoothing = smoothing;
    co.oracle = std::make_shared<const Motion>(resampleMotion(src, bundle.features.fps));
    co.stream_fps = src.fps();
    const Motion out = Characterizer(bundle, co).run(src);
    co.stream_fps = 0;
    const Motion at_model = Characterizer(bundle, co).run(*co.oracle);
    SkeletonMap map = cache.map;
    map.skeleton = out.skeleton;
    auto jerk = [&](const Motion& m) { return eval::plausibility(m, map).jerk; };
    const double v[12] = {jerk(src), jerk(out), jerk(everyOther(src, 0)), jerk(everyOther(out, 0)), jerk(everyOther(out, 1)), jerk(at_model),
                          jerk(hipsHeld(src)), jerk(hipsHeld(out)), jerk(hipsHeld(at_model)), jerk(resampleMotion(at_model, src.fps())),
                          jointError(out, src), eval::rotationSpread(out, 60, 30) / eval::rotationSpread(src, 60, 30)};
    if (per_joint)
      for (int j = 0; j < src.joints(); ++j)
        std::printf("  %-16s clip %6.2f  60 Hz %6.2f  model rate %6.2f rad/s\n", src.skeleton.names[size_t(j)].c_str(), angularSpeed(src, j),
                    angularSpeed(out, j), angularSpeed(at_model, j));
    std::printf("%-44s", (en.clip.name.substr(0, 30) + " (" + en.character + ")").c_str());
    for (int k = 0; k < 12; ++k) std::printf(k == 6 || k == 9 ? " | %7.0f" : k < 10 ? " %7.0f" : " %7.3f", v[k]), sums[k] += v[k];
    std::printf("\n");
  }
  std::printf("%-44s", "mean");
  for (int k = 0; k < 12; ++k) std::printf(k == 6 || k == 9 ? " | %7.0f" : k < 10 ? " %7.0f" : " %7.3f", sums[k] / clips);
  std::printf("\ncolumns: jerk of the real clip and the 60 Hz output; even frames of the clip, of the output; odd frames of the output;\n"
              "the model-rate output | the same with the hips held: clip, 60 Hz, model rate | the model-rate output resampled to\n"
              "60 Hz; the 60 Hz output's joint error (cm) and amplitude\n");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const Error& e) {
    std::fprintf(stderr, "stream_jitter_bench: %s\n", e.what());
    return 1;
  }
}
