// Humanoid roles of any BVH skeleton: which joint is the hips, the left forearm, the right toes.
//
// Found from the joint names first, for the naming schemes people have (CMU/Xia, Mixamo's
// "mixamorig:" prefix, Unreal's mannequin, Unity's humanoid names (what VMC streams use), Bandai,
// Rokoko, Xsens MVN segments, Blender Rigify's "DEF-" bones, 3ds Max Biped), then from the
// hierarchy and the rest pose where names fail: the hips are where the legs and the spine part,
// the chest is where the arms and the neck part, the chains run from there to the five ends, and
// left is the side of the body's left (up x forward, forward from the feet to the toes).
//
// Chest is the joint the arms and the neck hang from; spine is the first joint above the hips
// on the way there. Joints between them, twist bones, fingers, eyes and the like have no role:
// a retarget carries them along.
#pragma once

#include <array>
#include <map>
#include <string>
#include <vector>

#include "mocha/core/skeleton.h"

namespace mocha {

enum class HumanoidRole {
  Hips, Spine, Chest, Neck, Head,
  LeftShoulder, LeftUpperArm, LeftLowerArm, LeftHand,
  RightShoulder, RightUpperArm, RightLowerArm, RightHand,
  LeftUpperLeg, LeftLowerLeg, LeftFoot, LeftToes,
  RightUpperLeg, RightLowerLeg, RightFoot, RightToes,
};
constexpr int kHumanoidRoles = 21;

const char* humanoidRoleName(HumanoidRole r);  // "hips", "left_upper_arm", ...
// false for a name that is not a role.
bool humanoidRoleFromName(const std::string& name, HumanoidRole& r);
// Roles a humanoid may lack: the spine (hips straight to the chest), the neck, the shoulders
// (clavicles) and the toes.
bool humanoidRoleOptional(HumanoidRole r);
// The same role on the other side (itself for the middle roles).
HumanoidRole mirrorRole(HumanoidRole r);

struct HumanoidMap {
  enum class How { None, Name, Topology, File };
  std::array<int, kHumanoidRoles> joint;  // role -> skeleton joint, -1: absent
  std::array<How, kHumanoidRoles> how;

  HumanoidMap() {
    joint.fill(-1);
    how.fill(How::None);
  }
  int operator[](HumanoidRole r) const { return joint[size_t(r)]; }
  // The role of skeleton joint j; false when it has none.
  bool roleOf(int j, HumanoidRole& r) const;
  // One line per role ("left_hand      LeftHand (name)"), then the joints without a role.
  std::string describe(const Skeleton& s) const;
};

struct HumanoidMapOptions {
  // Role name -> joint name, taking precedence over what is found ("" marks the role absent, for an
  // optional role). From `--map FILE.json`: {"roles": {"left_hand": "hand_l", ...}}.
  std::map<std::string, std::string> overrides;
  std::string overrides_source;  // names the file in errors
  // JSON (core/json.h); fromJson checks that every key is a role.
  static HumanoidMapOptions fromJson(const std::string& text, const std::string& source);
  static HumanoidMapOptions load(const std::string& path);
};

// Every role of `s` (see above), checked: each chain in order from the hips or the chest to its
// end, no joint in two roles, the legs below and the spine above the hips (an upright body), the
// left limbs on the body's left. The posture is judged on the rest pose, or, where that fails and
// a `motion` of the skeleton is given, on its mean pose (meanPose; for rigs such as Bandai's,
// whose rest pose is a line). Throws mocha::Error naming `source` and the roles it could not
// find or that do not fit (a quadruped, a single chain, an override naming no joint).
HumanoidMap mapHumanoid(const Skeleton& s, const std::string& source, const HumanoidMapOptions& options = {},
                        const Motion* motion = nullptr);

}  // namespace mocha
