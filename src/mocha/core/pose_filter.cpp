#include "mocha/core/pose_filter.h"

#include <cmath>

#include "mocha/core/error.h"

namespace mocha {

PoseFilter::PoseFilter(const PoseFilterOptions& options, double fps) : dt_(1.0 / fps) {
  if (!(options.halflife >= 0 && options.halflife <= 10))
    fail("smoothing: half-life " + std::to_string(options.halflife) + " s is out of range (0 to 10 s)");
  if (!(fps > 0)) fail("smoothing: the frame rate must be positive");
  blend_ = options.halflife > 0 ? 1.0 - std::pow(0.5, dt_ / options.halflife) : 1.0;
}

void PoseFilter::reset() { started_ = false; }

void PoseFilter::apply(std::vector<Quat>& rotations, Vec3& hips, const std::vector<Vec3>& angular_velocity, const Vec3& hips_velocity) {
  if (!enabled()) return;
  if (!started_ || rot_.size() != rotations.size()) {
    rot_ = rotations;
    hips_ = hips;
    started_ = true;
    return;
  }
  for (size_t j = 0; j < rotations.size(); ++j) {
    const Quat predicted = normalize(fromRotationVector(angular_velocity[j] * dt_) * rot_[j]);
    rot_[j] = normalize(slerp(predicted, rotations[j], blend_));  // slerp takes the short way
    rotations[j] = rot_[j];
  }
  hips_ = (hips_ + hips_velocity * dt_) * (1.0 - blend_) + hips * blend_;
  hips = hips_;
}

}  // namespace mocha
