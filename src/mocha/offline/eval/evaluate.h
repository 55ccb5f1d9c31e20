// The evaluation protocol (paper 6.3, Table 1) on a dataset cache.
//
// Sources: `normal`-style test-split takes (unmirrored, one copy per clip), at most `max_clips`
// spread evenly. Targets: every character of the model that the cache knows. For each method
// (MOCHA with its Neural Context Matcher, the nearest-neighbour baseline, and the same for every
// ablation model given), every source clip is characterized into every target through the
// streaming characterizer; windows of the output (every `window_stride` frames) are classified:
//   SRA top-1/5: the style classifier against the target character's style
//   CRA top-1/5: the content classifier against the source clip's content
//   FMD: Frechet distance between the style classifier's features of the generated windows and of
//        the target character's real test-split windows, averaged over targets
//   skate, jerk, bone-length error (against the character's skeleton), root deviation (from the
//   source's root path), averaged over outputs.
// The "Ground truth" row applies the classifiers to the real test-split windows.
#pragma once

#include <string>
#include <vector>

#include "mocha/offline/dataset_cache.h"
#include "mocha/offline/eval/classifier.h"
#include "mocha/offline/eval/metrics.h"
#include "mocha/runtime/characterizer.h"

namespace mocha::eval {

struct EvalModel {
  std::string name;  // row label, e.g. "MOCHA" or "without AdaIN"
  std::string path;  // model bundle
  bool nearest_neighbour_row = false;  // also a row with the nearest-neighbour baseline
};

struct EvalOptions {
  std::vector<EvalModel> models;
  std::string source_style = "normal";
  int max_clips = 12;
  int window_stride = 30;
  uint64_t seed = 1777;
  PlausibilityOptions plausibility;
  bool progress = true;
};

struct EvalRow {
  std::string method;
  double fmd = 0, sra1 = 0, sra5 = 0, cra1 = 0, cra5 = 0;
  double skate = 0, jerk = 0, bone_cm = 0, root_cm = 0;
  long long windows = 0, outputs = 0;
  bool plausibility = true;  // false for the ground-truth row's bone/root columns
};

struct EvalReport {
  std::vector<EvalRow> rows;
  std::vector<std::string> characters, source_clips;
  double seconds = 0;
};

// A cache entry as a motion on the network joints (hips in world space).
Motion motionFromClipFrames(const ClipFrames& frames, const Skeleton& skeleton);

EvalReport evaluate(const DatasetCache& cache, Classifier& style, Classifier& content, const EvalOptions& options);

// report.md (a table and the protocol) and report.json.
void writeReport(const std::string& dir, const EvalReport& report, const EvalOptions& options, const std::string& command);

}  // namespace mocha::eval
