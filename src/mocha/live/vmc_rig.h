// A humanoid rig's motion as VMC bones, and VMC bones as a motion.
//
// VMC receivers (VSeeFace, Warudo, VNyan, UniVRM-based apps) read each bone's local rotation as
// its turn away from a T-pose in which every bone is unrotated (VRM's normalized bones), named by
// Unity's HumanBodyBones ("Hips", "LeftUpperArm", ...: mocha's humanoid roles in CamelCase). So
// a rig's pose goes out as, per role, its world rotation away from the rig's standing T-pose
// (core/retarget.h), in a world whose up is +Y and forward +Z, made local to the parent role;
// the hips also carry their position. Coming in, the same bones build a motion of the "VMC rig":
// the 21 roles in Unity's hierarchy, T-pose at rest, with the bone offsets the sender gives
// (or a standard body's where it gives none).
#pragma once

#include <string>
#include <vector>

#include "mocha/core/retarget.h"
#include "mocha/live/vmc.h"

namespace mocha::live {

// "LeftUpperArm" for HumanoidRole::LeftUpperArm.
std::string unityBoneName(HumanoidRole r);

// The parent of a role in Unity's humanoid hierarchy among the roles `present` (the spine's
// chest hangs from the hips where there is no spine, ...); -1 for the hips.
int unityParentRole(HumanoidRole r, const std::vector<bool>& present);

// The VMC rig of a sender: the humanoid bones `frame` names (others, such as UpperChest or
// fingers, are not read yet), in Unity's hierarchy, each offset the bone position the sender
// gives; at rest the T-pose (every rotation identity). Throws mocha::Error naming the bones a
// humanoid needs that the frame lacks.
Skeleton vmcSkeleton(const VmcFrame& frame);
// The frame's pose on that skeleton: each bone's local rotation, the hips' position (the root's
// transform applied), the other translations the offsets. Bones the frame lacks stay unrotated.
void vmcPose(const VmcFrame& frame, const Skeleton& s, Quat* rot, Vec3* pos);

class VmcPoser {
 public:
  explicit VmcPoser(const HumanoidRig& rig);
  // Frame f of a motion of the rig as VMC bones (root at the origin, time not set).
  VmcFrame frame(const Motion& m, int f) const;

 private:
  HumanoidRig rig_;
  std::vector<Quat> tpose_inv_;    // per joint: its world rotation in the T-pose, inverted
  std::vector<int> parent_role_;   // per role: the role above it (-1 for the hips)
  std::vector<Vec3> offset_;       // per role: its T-pose offset from the parent role, VMC world
  Quat to_vmc_;                    // the rig's world to VMC's (+Y up, +Z forward)
};

}  // namespace mocha::live
