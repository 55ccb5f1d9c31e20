// Amplitude calibration (not in the paper or the reference): per character and method, the gain
// (core/pose_filter.h: AmplitudeGain) under which the characterizer's output moves as much as the
// character's real motion, fitted on the training split.
//
// The translated output keeps much of the neutral source's liveliness: on the shipped model the
// matcher's output moves 0.71x as much as `active`'s real motion and 1.56x as much as `elderly`'s
// (docs/eval/report.md, the amplitude column). The fit characterizes the training split's
// `source_style` clips into each character, measures the output's rotation spread
// (eval/metrics.h: rotationSpread) of the joints the gain scales (all but the hips and the legs)
// against that of the character's own training clips, and
// searches the gain (secant steps on log gain against log amplitude) until the two agree within
// `tolerance`. Nothing of the test split is used: `mocha eval` then measures the effect.
//
// The stride gain (CharacterizerOptions::stride_gain, on the legs alone) is fitted alongside, in
// the same characterizations, on the legs' spread against that of the character's clips: with
// the root on the planted feet the legs' swing sets the pace (the network's legs stride short).
// The two gains scale disjoint joints and foot IK moves only the legs, so the fits do not
// interact: each takes its own secant steps and stops at its own tolerance.
//
// The gain is fitted at a style strength (CharacterizerOptions::style_strength), which the fit
// records beside it as the character's own for that method: the strength changes how much the
// output moves, so the two go together.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "mocha/data/dataset_cache.h"
#include "mocha/format/model_bundle.h"
#include "mocha/runtime/characterizer.h"

namespace mocha::eval {

struct AmplitudeCalibrationOptions {
  std::vector<std::string> characters;  // empty: every character of the bundle that the cache knows
  std::vector<MatchMethod> methods = {MatchMethod::Ncm, MatchMethod::NearestNeighbour};
  std::string source_style = "normal";  // training-split clips of this style are the sources
  int max_clips = 12;                   // sources at most (spread evenly over the clips found)
  int iterations = 4;                   // characterizations per character and method, at most
  bool strides = true;                  // also fit the legs' stride gain (false: leave the model's as it is)
  double tolerance = 0.03;              // |amplitude - 1| at which the search stops
  // The style strength each method's gain is fitted at, recorded in the model as the character's
  // default for that method (0 to 3). A method not named keeps the one the model records
  // (calibratedStyleStrength: 1 where none).
  std::map<MatchMethod, double> style_strength;
  int window_stride = 30;               // frames between the windows whose spread is measured
  // As the runtime's defaults (CharacterizerOptions): the output the gain is fitted for.
  uint64_t seed = CharacterizerOptions{}.seed;
  PoseFilterOptions smoothing;
  bool foot_ik = CharacterizerOptions{}.foot_ik;
  bool progress = true;
};

struct AmplitudeCalibration {
  std::string character;
  MatchMethod method = MatchMethod::Ncm;
  double gain = 1.0;    // the fitted gain (0.25 to 4)
  double style_strength = 1.0;  // the strength it was fitted at
  double before = 0;    // the output's amplitude at gain 1 (1.0 = as lively as the character's training clips)
  double after = 0;     // at `gain`
  // The legs' stride gain and their amplitude at 1 and at it (when AmplitudeCalibrationOptions::strides).
  bool stride_fitted = false;
  double stride_gain = 1.0, stride_before = 0, stride_after = 0;
  int characterizations = 0;
  int sources = 0;
};

std::vector<AmplitudeCalibration> calibrateAmplitude(const DatasetCache& cache, const ModelBundle& bundle,
                                                     const AmplitudeCalibrationOptions& options);

// The gains and the strengths they were fitted at into the characters' metadata ("amplitude_gain":
// {"ncm": g, "nn": g}, "stride_gain" likewise where fitted, "style_strength": {"ncm": s, "nn": s},
// read by the characterizer: runtime/characterizer.h, calibratedAmplitudeGain, calibratedStrideGain
// and calibratedStyleStrength) and a record of the fit
// (`data`: the cache it was fitted on) into each character's "amplitude_calibration".
void storeAmplitudeGains(ModelBundle& bundle, const std::vector<AmplitudeCalibration>& fits, const std::string& data);

}  // namespace mocha::eval
