// Output smoothing for the online characterizer (not in the paper or the reference, which smooth
// only local positions): a complementary filter. The network answers each frame from its own
// window, and the newest frames of consecutive windows disagree by a few millimetres, most in the
// hands, the head and the upper arms: at 60 Hz the raw output's jerk is about 5x real motion's.
// Holding the previous pose and blending toward the new one (an exponential filter) damps that but
// delays the motion by about a half-life. Here each frame is first predicted from the previous
// output advanced by the network's own velocity outputs for that frame, then blended toward the
// network's pose: the jitter is damped with the same half-life while the motion, carried by the
// velocities, is not delayed (a constant-velocity motion comes out exactly; test).
//
// Poses are on a profile's network joints: joint 0 (the hips) in world space (rotation and
// position), the others local rotations, moved by their local angular velocity (rotation-vector
// rate, left-multiplied: q(t + dt) = exp(w dt) q(t)). Translations of the other joints are left as
// they are (bone offsets).
#pragma once

#include <vector>

#include "mocha/core/math.h"

namespace mocha {

struct PoseFilterOptions {
  // Half-life, in seconds, of the blend toward the network's pose; 0 = off (the pose as it is).
  double halflife = 0.02;
};

class PoseFilter {
 public:
  PoseFilter(const PoseFilterOptions& options, double fps);
  void reset();  // the next frame is a first frame (passed through)
  // `rotations` (joint 0 world, the others local) and `hips` (world position) are the network's
  // pose, replaced by the filtered one; `angular_velocity` per joint (joint 0 world, rad/s) and
  // `hips_velocity` (world, m/s) are its velocities for this frame.
  void apply(std::vector<Quat>& rotations, Vec3& hips, const std::vector<Vec3>& angular_velocity, const Vec3& hips_velocity);
  bool enabled() const { return blend_ < 1.0; }

 private:
  double dt_, blend_;  // blend_: the share of the network's pose per frame
  bool started_ = false;
  std::vector<Quat> rot_;
  Vec3 hips_;
};

}  // namespace mocha
