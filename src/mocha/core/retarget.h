// A motion from one humanoid skeleton onto another, by their humanoid roles (core/humanoid.h).
//
// Rest poses are aligned per bone, so a T-pose rig drives an A-pose one, and the other way:
//   - the two bodies' frames (up: hips to chest; left: right hip to left hip; forward: left x up)
//     give one world alignment W, so Z-up and Y-up rigs, and rigs facing any way, meet;
//   - each role's bone (a joint to the next role down its chain) gets the shortest rotation C that
//     turns the target's rest bone onto the source's rest bone (in the aligned world);
//   - each frame, a role's world rotation on the target is W G W^-1 C, G the source joint's world
//     rotation: the same bone directions and twist as the source, in the target's world.
// Joints of the target without a role (extra spine joints, twist bones, fingers) keep their rest
// rotation, or the rotations of a `carry` motion on the target skeleton (the input's own, when
// the output goes back onto the input rig). Units and frame rates are the Motion's (metres,
// any rate): the root's path is scaled by the ratio of the leg lengths.
//
// Not yet for rigs whose rest pose does not stand: Bandai's BVH rest has every bone along its
// local X (the motion's rotations make it stand), so its rest bones say nothing about a standing
// body, and a CMU clip retargeted onto it ends 0.3-0.5 m below the floor (measured on the Xia
// clips). The retarget needs each rig's standing reference pose, not its rest pose (issue 19).
#pragma once

#include <vector>

#include "mocha/core/humanoid.h"
#include "mocha/core/skeleton.h"

namespace mocha {

struct RetargetOptions {
  // Scale the hips' path by the target's leg length over the source's (rest hip heights above the
  // feet), so that strides fit the legs; false: the path as it is, in metres.
  bool scale_root = true;
};

class Retarget {
 public:
  // Throws mocha::Error when a role needed on the target has no joint on the source (the maps come
  // from mapHumanoid, so only optional roles can be missing; those keep their rest rotation).
  Retarget(const Skeleton& from, const HumanoidMap& from_map, const Skeleton& to, const HumanoidMap& to_map,
           const RetargetOptions& options = {});

  // `m` (on the source skeleton) on the target skeleton, frame by frame; `carry`, when given, is
  // a motion on the target skeleton with at least m.frames frames whose rotations the joints
  // without a role keep.
  Motion apply(const Motion& m, const Motion* carry = nullptr) const;
  // One frame: the source's local rotations and positions (m.joints() each) to the target's.
  void applyFrame(const Quat* rot, const Vec3* pos, const Quat* carry_rot, Quat* out_rot, Vec3* out_pos) const;

  const Skeleton& target() const { return to_; }
  double rootScale() const { return scale_; }
  Quat worldAlignment() const { return world_; }

 private:
  Skeleton from_, to_;
  std::vector<int> source_of_;  // target joint -> source joint driving it, or -1
  std::vector<Quat> align_;     // target joint -> C (see above)
  int from_hips_ = 0, to_hips_ = 0;
  Quat world_;
  double scale_ = 1;
};

}  // namespace mocha
