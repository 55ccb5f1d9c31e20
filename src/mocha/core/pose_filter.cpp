#include "mocha/core/pose_filter.h"

#include <cmath>
#include <utility>

#include "mocha/core/error.h"

namespace mocha {

PoseFilter::PoseFilter(const PoseFilterOptions& options, double fps) : dt_(1.0 / fps) {
  if (!(options.halflife >= 0 && options.halflife <= 10))
    fail("smoothing: half-life " + std::to_string(options.halflife) + " s is out of range (0 to 10 s)");
  if (!(fps > 0)) fail("smoothing: the frame rate must be positive");
  blend_ = options.halflife > 0 ? 1.0 - std::pow(0.5, dt_ / options.halflife) : 1.0;
}

void PoseFilter::reset() {
  rot_.clear();
  hips_started_ = false;
}

void PoseFilter::apply(std::vector<Quat>& rotations, Vec3& hips, const std::vector<Vec3>& angular_velocity, const Vec3& hips_velocity) {
  applyRotations(rotations, angular_velocity);
  applyHips(hips, hips_velocity);
}

void PoseFilter::applyRotations(std::vector<Quat>& rotations, const std::vector<Vec3>& angular_velocity) {
  if (!enabled()) return;
  if (rot_.size() != rotations.size()) {
    rot_ = rotations;
    return;
  }
  for (size_t j = 0; j < rotations.size(); ++j) {
    const Quat predicted = normalize(fromRotationVector(angular_velocity[j] * dt_) * rot_[j]);
    rot_[j] = normalize(slerp(predicted, rotations[j], blend_));  // slerp takes the short way
    rotations[j] = rot_[j];
  }
}

void PoseFilter::applyHips(Vec3& hips, const Vec3& hips_velocity) {
  if (!enabled()) return;
  if (!hips_started_) {
    hips_ = hips;
    hips_started_ = true;
    return;
  }
  hips_ = (hips_ + hips_velocity * dt_) * (1.0 - blend_) + hips * blend_;
  hips = hips_;
}

AmplitudeGain::AmplitudeGain(const AmplitudeGainOptions& options, double fps, std::vector<char> fixed)
    : gain_(options.gain), fixed_(std::move(fixed)) {
  if (!(options.gain >= 0.25 && options.gain <= 4)) fail("amplitude gain " + std::to_string(options.gain) + " is out of range (0.25 to 4)");
  if (!(options.mean_halflife > 0 && options.mean_halflife <= 60))
    fail("amplitude gain: mean half-life " + std::to_string(options.mean_halflife) + " s is out of range (above 0, at most 60 s)");
  if (!(fps > 0)) fail("amplitude gain: the frame rate must be positive");
  keep_ = std::pow(0.5, 1.0 / (fps * options.mean_halflife));
}

void AmplitudeGain::reset() { started_ = false; }

void AmplitudeGain::apply(std::vector<Quat>& rotations) {
  if (!enabled()) return;
  if (!started_ || mean_.size() != rotations.size()) {
    mean_ = rotations;
    started_ = true;
    return;
  }
  for (size_t j = 1; j < rotations.size(); ++j) {
    if (j < fixed_.size() && fixed_[j]) continue;
    mean_[j] = normalize(slerp(rotations[j], mean_[j], keep_));
    const Vec3 about = toRotationVector(mean_[j].conjugate() * rotations[j]);
    rotations[j] = normalize(mean_[j] * fromRotationVector(about * gain_));
  }
}

}  // namespace mocha
