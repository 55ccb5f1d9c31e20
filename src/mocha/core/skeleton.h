// Skeletons and motions: the in-memory form of a clip, independent of the file format.
//
// - Joints are stored in topological order: parents[j] < j, parents[0] == -1 (a single root).
// - offsets[j] is the rest translation of joint j in its parent's frame, in metres.
// - A Motion holds, per frame and joint, the local rotation (unit quaternion, w x y z) and the
//   local translation (metres). Joints without position channels carry their offset.
// - Frame-major storage: index = frame * joints + joint.
#pragma once

#include <string>
#include <vector>

#include "mocha/core/math.h"

namespace mocha {

struct Skeleton {
  std::vector<std::string> names;
  std::vector<int> parents;
  std::vector<Vec3> offsets;
  // End Site offsets (metres); has_end_site[j] tells whether joint j has one.
  std::vector<Vec3> end_sites;
  std::vector<char> has_end_site;

  int size() const { return int(names.size()); }
  int find(const std::string& name) const;  // -1 when absent
  void addJoint(const std::string& name, int parent, const Vec3& offset);
  std::vector<std::vector<int>> children() const;
  // Throws mocha::Error when parents are not topological, names repeat, or sizes disagree.
  void validate(const std::string& context) const;

  // JSON (core/json.h): [{"name", "parent", "offset": [x, y, z], "end_site": [x, y, z] or null}].
  // fromJson also validates the joints.
  std::string toJson() const;
  static Skeleton fromJson(const std::string& text, const std::string& source);
};

struct Motion {
  Skeleton skeleton;
  double frame_time = 1.0 / 30.0;  // seconds per frame
  int frames = 0;
  std::vector<Quat> rotations;  // [frames * joints]
  std::vector<Vec3> positions;  // [frames * joints]

  int joints() const { return skeleton.size(); }
  double fps() const { return 1.0 / frame_time; }
  double duration() const { return frames > 1 ? (frames - 1) * frame_time : 0.0; }
  Quat& rotation(int f, int j) { return rotations[size_t(f) * joints() + j]; }
  const Quat& rotation(int f, int j) const { return rotations[size_t(f) * joints() + j]; }
  Vec3& position(int f, int j) { return positions[size_t(f) * joints() + j]; }
  const Vec3& position(int f, int j) const { return positions[size_t(f) * joints() + j]; }
  // Allocates frames x joints with identity rotations and rest offsets.
  void resize(int frame_count);
};

// Rest-pose global positions of every joint (every local rotation identity).
std::vector<Vec3> restPositions(const Skeleton& s);
// Global positions (and rotations) of a pose: one local rotation per joint, the translations the
// rest offsets.
std::vector<Vec3> posePositions(const Skeleton& s, const std::vector<Quat>& local);
void poseTransforms(const Skeleton& s, const std::vector<Quat>& local, std::vector<Vec3>& gpos, std::vector<Quat>& grot);
// Each joint's mean local rotation over the motion's frames (the roots' from the first frame: a
// rig's heading does not matter): a standing pose for rigs whose rest pose does not stand.
std::vector<Quat> meanPose(const Motion& m);

// Global (world) transforms of every joint for one frame.
void forwardKinematics(const Motion& m, int frame, std::vector<Vec3>& gpos, std::vector<Quat>& grot);
// The same for one pose: local rotations and translations (the roots' in the world), one per
// joint of `parents`.
void forwardKinematics(const std::vector<int>& parents, const Quat* lrot, const Vec3* lpos, std::vector<Vec3>& gpos,
                       std::vector<Quat>& grot);

}  // namespace mocha
