// The evaluation protocol (paper 6.3, Table 1) on a dataset cache.
//
// Sources: `normal`-style test-split takes (unmirrored, one copy per clip), at most `max_clips`
// spread evenly. Targets: EvalOptions::characters, by default every character of the first model
// that the cache knows; every model is evaluated on the same targets. For each method
// (MOCHA with its Neural Context Matcher, the nearest-neighbour baseline, and the same for every
// ablation model given), every source clip is characterized into every target through the
// streaming characterizer; windows of the output (every `window_stride` frames) are classified:
//   SRA top-1/5: the style classifier against the target character's style
//   CRA top-1/5: the content classifier against the source clip's content
//   FMD: Frechet distance between the style classifier's features of the generated windows and of
//        the target character's real test-split windows, averaged over targets
//   skate, jerk, bone-length error (against the character's skeleton), root deviation (from the
//   source's root path), averaged over outputs.
// The rows form a ladder that says where a target's style is lost, on the same targets:
//   (a) Ground truth: the classifiers on the targets' real test-split windows;
//   (b) Reconstruction: each target's own test clips (at most `max_clips`) through the stage-1
//       networks with themselves as the character (MatchMethod::Oracle): the decoder's ceiling;
//   (c) Oracle: every source into every target with a real test clip of the target of the same
//       content as the character (MatchMethod::Oracle): the characterizer's ceiling without matching;
//   (d) the nearest-neighbour baseline, (e) the Neural Context Matcher (then the ablation models).
// Every rung runs through the streaming characterizer (the newest frame of each window, as a user
// gets it). A model of another frame rate than the cache's gets its input resampled to its rate
// and its output resampled back, as `mocha characterize` does with a file. Amplitude: the output's rotationSpread (metrics.h) over its target's real test clips'
// (1.0 = as lively as the target), averaged over outputs.
// The context plot: the first model's context features f(E(x)) of real test windows of every
// character, of one source window, of its nearest real window of the first target character (the
// match), and of MOCHA's output window for that source and target, by t-SNE.
#pragma once

#include <cmath>
#include <string>
#include <vector>

#include "mocha/data/dataset_cache.h"
#include "mocha/eval/classifier.h"
#include "mocha/eval/metrics.h"
#include "mocha/eval/tsne.h"
#include "mocha/runtime/characterizer.h"

namespace mocha::eval {

// What the nearest-neighbour baseline searches (EvalOptions::nn_databases: one row each).
enum class NnDatabase {
  Training,   // each target's whole training split: its unmirrored training clips, windows
              // ending every EvalOptions::nn_database_stride frames
  Bundle,     // the bundle's small database, what `mocha characterize --method nn` searches
  Reference,  // per source, only the target's training clips of the source's content: the paper's
              // comparison, whose baseline is given "a reference from each target character
              // performing the most similar action" (MOCHA needs none)
};
const char* nnDatabaseName(NnDatabase d);  // "training", "bundle", "reference"
bool parseNnDatabase(const std::string& name, NnDatabase& out);

struct EvalModel {
  std::string name;  // row label, e.g. "MOCHA" or "without AdaIN"
  std::string path;  // model bundle
  bool nearest_neighbour_row = false;  // also a row with the nearest-neighbour baseline
};

struct EvalOptions {
  std::vector<EvalModel> models;
  // Target characters; empty: every character of the first model that the cache knows. Every
  // model must hold every target (ablation models trained for a subset: name that subset).
  std::vector<std::string> characters;
  std::string source_style = "normal";
  // Sources from BVH files instead of the cache's `source_style` test clips: "[CONTENT=]FILE",
  // any humanoid skeleton, put on the first model's network joints as `mocha characterize` does
  // (retargeted where the profile does not fit) at the cache's rate. CONTENT (one of the content
  // classifier's classes) gives the CRA its label; without it the file counts for the SRA only.
  // File sources have no oracle rung (it needs a same-content test clip of the cache).
  std::vector<std::string> source_files;
  int max_clips = 12;
  int window_stride = 30;
  uint64_t seed = 1777;
  bool deterministic = CharacterizerOptions{}.deterministic;  // the matcher decodes the prior's mean (CharacterizerOptions)
  PoseFilterOptions smoothing;    // the characterizer's output smoothing (CharacterizerOptions)
  RootScaling root = CharacterizerOptions{}.root;  // how every characterized row's root moves (CharacterizerOptions)
  bool foot_ik = CharacterizerOptions{}.foot_ik;  // lock the feet in contact (every row but the ground truth)
  FootIkOptions foot;                               // which feet are in contact (CharacterizerOptions::foot)
  // The matching rows' amplitude gain (CharacterizerOptions::amplitude_gain): 0, each character's
  // calibrated one, as `mocha characterize` by default; 1, none. The ladder's oracle rungs take none.
  double amplitude_gain = CharacterizerOptions{}.amplitude_gain;
  // The matching rows' stride gain (CharacterizerOptions::stride_gain): 0, each character's
  // calibrated one; 1, none. The ladder's oracle rungs take none.
  double stride_gain = CharacterizerOptions{}.stride_gain;
  // The matching rows' style strength (CharacterizerOptions::style_strength: by default each
  // character's own for the method, recorded in the model); the ladder's reconstruction and oracle rungs take 1.
  double style_strength = CharacterizerOptions{}.style_strength;
  PlausibilityOptions plausibility;
  // Context-space plot (paper Figure 8 b): at most this many real test windows per character
  // (every window_stride frames, thinned evenly), projected by t-SNE; 0 = no plot.
  int context_points = 150;
  // Which rungs run (the ground truth always does). Without the matching rungs (NN, the matcher,
  // the ablations) the first model need hold no character: a stage-1 model's reconstruction and
  // oracle rungs, while it trains; its targets are then EvalOptions::characters, by default every
  // character of the cache.
  bool reconstruction_rung = true, oracle_rung = true, matching_rungs = true;
  // The nearest-neighbour rung: one row per database searched (NnDatabase), named "Nearest
  // neighbour" when there is one, "Nearest neighbour (<database>)" when there are several. The
  // matcher's first frame always searches the bundle's, as a user's does.
  std::vector<NnDatabase> nn_databases = {NnDatabase::Training};
  int nn_database_stride = CharacterizerOptions{}.database_stride;
  bool progress = true;
};

// Style recognition of one target: SRA top-1 on its windows and the style the classifier reads
// most often in them (with that style's share): what the output looks like to the classifier.
struct TargetScore {
  std::string target, read_as;
  double sra1 = 0, read_as_share = 0;
  double amplitude = 0;  // mean over this target's outputs (NaN without a reference)
  long long windows = 0;
};

struct EvalRow {
  std::vector<TargetScore> per_target;  // by target character (ground truth: by real character)
  std::string method;
  double fmd = 0, sra1 = 0, sra5 = 0, cra1 = 0, cra5 = 0;
  double skate = 0, jerk = 0, bone_cm = 0, root_cm = 0;
  double amplitude = 0;  // mean over outputs
  long long windows = 0, outputs = 0;
  bool plausibility = true;  // false for the ground-truth row's bone/root columns
};

struct ContextPlot {
  std::vector<double> xy;                  // 2-D t-SNE positions
  std::vector<int> group;                  // index into groups, per point
  std::vector<std::string> groups;         // character names
  std::vector<ScatterHighlight> highlights;  // source window, its matched target window, MOCHA's output
};

struct EvalReport {
  std::vector<EvalRow> rows;
  // Per model (EvalOptions::models order): how it was trained, from the bundle's metadata
  // (stage-1 settings and steps, per character the stage-2 settings and steps).
  std::vector<std::string> model_training;
  std::vector<std::string> characters, source_clips;
  ContextPlot context;  // empty without a plot
  double seconds = 0;
  // The first model's stage-1 step and hours trained, from a training snapshot's metadata
  // (`mocha train stage1 --snapshots`); NaN for other models.
  double model_step = std::nan(""), model_hours = std::nan("");
};

EvalReport evaluate(const DatasetCache& cache, Classifier& style, Classifier& content, const EvalOptions& options);

// The report's line on how a bundle was trained, from its metadata: "NAME (`PATH`): stage 1 cpu,
// 8000 of 16000 steps at batch 16 (2 ranks of 8); stage 2 9000 steps at batch 16: feminine"
// (a snapshot's own step of the run's planned steps; the global batch of a data-parallel run).
std::string trainingSummary(const std::string& name, const std::string& path, const ModelBundle& bundle);

// report.md (a table and the protocol), report.json and, with a context plot, context.svg.
void writeReport(const std::string& dir, const EvalReport& report, const EvalOptions& options, const std::string& command);

// Appends one row to a quality-curve CSV (written with a header when new): step, hours, then per
// row of the ladder <rung>_sra1, _cra1, _amplitude, _skate, _jerk, _fmd, rungs named truth,
// reconstruction, oracle, nn, mocha (other rows by their method). The rows must be the ones the
// file's header has; throws mocha::Error naming the file otherwise.
void appendQualityCurve(const std::string& csv_path, const EvalReport& report);

}  // namespace mocha::eval
