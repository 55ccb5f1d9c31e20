// Operations on whole motions: forward kinematics with velocities, Savitzky-Golay smoothing, the
// reference frame (root), resampling. (Mirroring and bone scaling, used only to augment training
// data, are in data/augment.h; a BVH file onto the network joints is format/network_motion.h.)
//
// All of these work on a Motion expressed on a SkeletonMap's network joints (see profile.h):
// joint 0 is the hips, positions in metres, Y up, +Z the reference facing direction.
#pragma once

#include <vector>

#include "mocha/core/profile.h"

namespace mocha {

// ---- forward kinematics with velocities -------------------------------------------------------
// Per joint j with parent p (the reference's fk_vel):
//   gpos_j = grot_p lpos_j + gpos_p            grot_j = grot_p lrot_j
//   gvel_j = grot_p lvel_j + gang_p x (grot_p lpos_j) + gvel_p
//   gang_j = grot_p lang_j + gang_p
// Root velocities are in world space, the others in the parent's frame.
struct PoseVel {
  std::vector<Vec3> pos, vel, ang;
  std::vector<Quat> rot;
  void resize(int n) { pos.resize(n); vel.resize(n); ang.resize(n); rot.resize(n); }
};
void forwardKinematicsVel(const std::vector<int>& parents, const Vec3* lpos, const Quat* lrot, const Vec3* lvel,
                          const Vec3* lang, PoseVel& out);

// Central differences over a clip (the reference's rule): v[t] = (p[t+1] - p[t-1]) / (2 dt);
// angular: w[t] = (RV(q[t+1] q[t]^-1) + RV(q[t] q[t-1]^-1)) / (2 dt), RV = rotation vector;
// endpoints extrapolated linearly: v[0] = v[1] - (v[3] - v[2]), v[n-1] = 2 v[n-2] - v[n-3].
// `stride` is the distance between consecutive samples of one joint in the arrays.
void centralVelocities(const Vec3* pos, int n, int stride, double dt, Vec3* vel);
void centralAngularVelocities(const Quat* rot, int n, int stride, double dt, Vec3* ang);

// ---- Savitzky-Golay smoothing -----------------------------------------------------------------
// Least-squares polynomial fit of `order` over `window` samples (odd), evaluated at the centre;
// within half a window of either end the fit over the first/last `window` samples is evaluated
// at that sample (scipy's mode='interp'). Clips shorter than the window use the largest odd
// window that fits (no smoothing below order + 2 samples).
void savgolFilter(std::vector<Vec3>& values, int window, int order);
// Weights of the fit over `window` samples evaluated at sample `at` (0..window-1).
std::vector<double> savgolWeights(int window, int order, int at);

// ---- reference frame ----------------------------------------------------------------------------
enum class ReferenceMode {
  // Paper: ground projection of the hips, facing = (left hip - right hip) x up, per frame.
  Pelvis,
  // Reference code (LMM simulation bone): ground projection of the chest smoothed with
  // Savitzky-Golay (15 frames at 60 fps, order 3); facing from (shoulders + hips) across vectors,
  // smoothed over 31 frames.
  Smoothed,
};
struct ReferenceOptions {
  ReferenceMode mode = ReferenceMode::Pelvis;
  // Smoothed mode windows in seconds (15 and 31 frames at 60 fps); rounded to odd frame counts.
  double position_window_s = 15.0 / 60.0;
  double facing_window_s = 31.0 / 60.0;
  int order = 3;
  // Causal: every frame uses only itself and earlier frames (the fit over the trailing window is
  // evaluated at its newest sample), so the same roots can be computed on a live stream.
  bool causal = false;
};
struct RootTrack {
  std::vector<Vec3> pos;  // on the ground (y = 0)
  std::vector<Quat> rot;  // pure yaw; rotates +Z onto the facing direction
};
RootTrack computeReferenceFrames(const Motion& m, const SkeletonMap& map, const ReferenceOptions& options);

// The same computation one frame at a time, for live input: push the global joint positions of
// each new frame, get that frame's root. Equals computeReferenceFrames with causal = true.
class CausalReferenceFrame {
 public:
  CausalReferenceFrame(const SkeletonMap& map, const ReferenceOptions& options, double fps);
  void reset();
  void push(const std::vector<Vec3>& global_positions, Vec3& root_pos, Quat& root_rot);

 private:
  const SkeletonMap* map_;
  ReferenceOptions opt_;
  int pos_window_, fwd_window_;
  std::vector<Vec3> pos_hist_, fwd_hist_;  // most recent last
  Quat last_rot_;
};

// Window length in frames (odd, >= 1) for a duration at a frame rate.
int oddWindow(double seconds, double fps);

// ---- resampling and leg length -------------------------------------------------------------------
// Resamples to `fps` (positions linear, rotations slerp); the duration is kept, the frame count
// is floor(duration * fps) + 1, or `frames` when given (times past the end hold the last frame).
Motion resampleMotion(const Motion& m, double fps, int frames = 0);

// Rest-pose height of the hips above the lowest toe/foot joint (metres), from the offsets.
double legLength(const Skeleton& sk, const SkeletonMap& map);

// A clip's floor: the median over its frames of the lower of joints `left` and `right` (the toes)
// along `up`: the planted toe's height in a walk; not the lowest, which one frame whose toe dips
// would set. 0 for a motion without frames.
double floorHeight(const Motion& m, int left, int right, const Vec3& up = {0, 1, 0});

}  // namespace mocha
