// Evaluation metrics that need no trained model (paper 6.3 and the evaluation issue): Frechet
// distance between feature sets, and physical plausibility of a motion.
//
// Motions are on a profile's network joints (joint 0 = hips), metres, seconds, Y up.
#pragma once

#include <vector>

#include "mocha/core/profile.h"

namespace mocha::eval {

// Frechet distance between Gaussians fitted to two feature sets (rows = samples, `dim` columns):
//   |mu_a - mu_b|^2 + tr(S_a + S_b - 2 (S_a^1/2 S_b S_a^1/2)^1/2)
// (S_a^1/2 S_b S_a^1/2 is symmetric, so both square roots come from symmetric eigendecompositions;
// negative eigenvalues from rounding are clamped to 0). Covariances are unbiased. Needs at least
// two rows in each set.
double frechetDistance(const std::vector<float>& a, const std::vector<float>& b, int dim);

struct PlausibilityOptions {
  double contact_height = 0.05;  // m above the clip's floor (the median over frames of the lower toe's height): the toe may be in contact
  double skate_speed = 0.30;     // m/s horizontal toe speed above which such a toe slides
};

struct Plausibility {
  double skate_ratio = 0;       // share of frames in which a toe low enough to be in contact slides
  double jerk = 0;              // mean |third time derivative| of global joint positions, m/s^3
  double bone_length_cm = 0;    // mean |bone length - the target skeleton's|, cm (when a target is given)
  double root_deviation_cm = 0; // mean horizontal distance of the hips to the reference's, both from their start, cm
};

// `m` is evaluated; `target` (optional) gives the bone lengths it should have, `reference`
// (optional, same frame count) the root trajectory it should follow.
Plausibility plausibility(const Motion& m, const SkeletonMap& map, const PlausibilityOptions& options = {},
                          const Skeleton* target = nullptr, const Motion* reference = nullptr);

// How much the joints move: for windows of `window` frames every `stride` frames (at least one),
// each joint's (hips excluded) RMS angle, in radians, between its local rotation and the window's
// mean rotation, averaged over the joints and the windows. The evaluation's amplitude is an
// output's value over its target character's real motion's: 1.0 is as lively as the target.
// `skip` (optional, per joint): joints left out (the calibration leaves out the legs, which the
// amplitude gain does not scale).
double rotationSpread(const Motion& m, int window, int stride, const std::vector<char>* skip = nullptr);

}  // namespace mocha::eval
