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
  // apply() in two steps, the rotations first (the characterizer places its root from the
  // filtered pose's feet before the hips are filtered).
  void applyRotations(std::vector<Quat>& rotations, const std::vector<Vec3>& angular_velocity);
  void applyHips(Vec3& hips, const Vec3& hips_velocity);
  bool enabled() const { return blend_ < 1.0; }

 private:
  double dt_, blend_;  // blend_: the share of the network's pose per frame
  bool hips_started_ = false;
  std::vector<Quat> rot_;
  Vec3 hips_;
};

// Amplitude gain (not in the paper or the reference): each joint's local rotation scaled about its
// running mean, q = m exp(g log(m^-1 q)), the mean an exponential average of the joint's recent
// rotations (slerp, half-life mean_halflife). g > 1 makes a motion livelier, g < 1 calmer; the
// posture the mean holds is kept, and so are the timing and the root. Causal: no delay. It is how
// a character's calibrated gain (`mocha model calibrate`) is applied: the matcher's output moves
// 0.7x as much as `active`'s real motion and 1.5x as much as `elderly`'s on the shipped model.
// Joint 0 (the hips, world rotation: the heading) is left as it is, and so are the joints `fixed`
// marks: the characterizer leaves the legs (SkeletonMap::legJoints), whose stride carries the body
// the source's root moves: scaled, the planted foot would slide or be dragged behind the body
// (CharacterizerOptions::stride_gain scales them on their own, for the root on the planted feet).
struct AmplitudeGainOptions {
  double gain = 1.0;            // 1 = off; 0.25 to 4
  double mean_halflife = 1.0;   // s: the running mean's half-life (about a stride)
};

class AmplitudeGain {
 public:
  // `fixed`: per joint, non-zero for a joint left as it is (empty: none but joint 0).
  AmplitudeGain(const AmplitudeGainOptions& options, double fps, std::vector<char> fixed = {});
  void reset();  // the next frame starts the mean (passed through)
  void apply(std::vector<Quat>& rotations);
  bool enabled() const { return gain_ != 1.0; }

 private:
  double gain_, keep_;  // keep_: the mean's share per frame
  bool started_ = false;
  std::vector<char> fixed_;
  std::vector<Quat> mean_;
};

}  // namespace mocha
