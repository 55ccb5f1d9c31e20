// MOCHA motion features (paper section 3; reference spec section 4).
//
// For a window of T frames ending at the current frame i, every joint j (network joints: the
// profile's joints, hips first) gets 15 numbers, in this channel order:
//   [0..2]   translation           [3..8]  rotation as 6D (first two matrix columns, row-major)
//   [9..11]  linear velocity       [12..14] angular velocity (rad/s, rotation-vector rate)
// X (root-relative): everything in the reference frame root^i of the current frame: position
//   r_q^-1 (g - r_p), rotation r_q^-1 g_rot, world velocities rotated into root^i.
// Y (parent-local, relative to root^i): the hips as in X (this carries root motion), the other
//   joints relative to their parent (translation = bone offset, so it carries the proportions);
//   Y velocities are recomputed inside the window by central differences.
// root (per frame, 6): the reference frame's own linear and angular velocity in its own frame.
// contacts (per frame, 2: left, right): the toe is slower than a threshold (median filtered).
// Arrays are row-major [T][J][15], float32, metres and seconds.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "mocha/core/motion_ops.h"

namespace mocha {

constexpr int kJointChannels = 15;
constexpr int kRootChannels = 6;

struct FeatureOptions {
  double fps = 60.0;   // the paper's rate; clips are resampled to it
  int window = 60;     // T, frames (the paper: 60 frames = 1 s)
  ReferenceOptions reference;
  double contact_speed = 0.2;  // m/s toe speed below which a foot is in contact (reference builder)
  int contact_filter = 6;      // median filter length in frames (reference: 6)

  std::string toJson() const;  // core/json.h
  static FeatureOptions fromJson(const std::string& text, const std::string& source);
};

// One clip in the reference's database layout: bone 0 is the reference frame ("root"), bones
// 1..J are the network joints with the hips expressed relative to the root. Local positions and
// rotations per frame, velocities by central differences (root: world space; others: parent).
struct ClipFrames {
  int frames = 0;
  int bones = 0;  // joints + 1
  double fps = 60.0;
  std::vector<int> parents;        // [bones], parents[0] = -1, hips' parent = 0
  std::vector<Vec3f> pos, vel, ang;  // [frames * bones]
  std::vector<Quatf> rot;            // [frames * bones]
  std::vector<uint8_t> contacts;     // [frames * 2]

  size_t at(int f, int b) const { return size_t(f) * bones + b; }
};

// From a motion on the network joints (already at options.fps): reference frames, re-rooted
// hips, velocities and contacts.
ClipFrames buildClipFrames(const Motion& net_motion, const SkeletonMap& map, const FeatureOptions& options);
// Fills vel, ang and contacts from pos and rot.
void completeClipFrames(ClipFrames& clip, const SkeletonMap& map, const FeatureOptions& options);
// The two halves of completeClipFrames (a cache stores contacts, so loading needs only the first).
void computeClipVelocities(ClipFrames& clip);
void computeClipContacts(ClipFrames& clip, const SkeletonMap& map, const FeatureOptions& options);

struct WindowFeatures {
  int frames = 0, joints = 0;
  std::vector<float> X, Y;         // [frames][joints][15]
  std::vector<float> root;         // [frames][6]
  std::vector<uint8_t> contacts;   // [frames][2]
};

// The window of `window` frames ending at frame `end` (inclusive). Frames before 0 repeat frame 0
// (the runtime's padding at the start of a stream).
void computeWindow(const ClipFrames& clip, int end, int window, WindowFeatures& out);

// Y -> forward kinematics -> X, for translation and rotation channels (0..8) of every joint and
// frame. `parents` are the network joints' parents (hips = -1). Velocity channels are zeroed.
void xFromY(const float* Y, int frames, const std::vector<int>& parents, float* X);

// Network-joint parents of a clip (bones 1..J shifted down by one).
std::vector<int> networkParents(const ClipFrames& clip);

}  // namespace mocha
