// Skeleton profiles: which BVH joints play which role for the networks.
//
// A profile is a small JSON file (format "mocha-skeleton-profile", version 1):
//   {
//     "format": "mocha-skeleton-profile", "version": 1,
//     "name": "bandai", "description": "...",
//     "units": "cm",                       // optional hint: m, cm, mm, inch, cmu or a number
//     "parts": [                           // exactly the six body parts, in network order;
//       {"part": "spine", "joints": ["Hips", "Spine", "Chest"]},   // the first joint of "spine"
//       {"part": "neck", ...}, {"part": "left_arm", ...}, {"part": "right_arm", ...},  // is the root
//       {"part": "left_leg", ...}, {"part": "right_leg", ...}],
//     "roles": {"left_hip": "UpperLeg_L", "right_hip": "UpperLeg_R",         // facing direction
//               "left_shoulder": "Shoulder_L", "right_shoulder": "Shoulder_R",
//               "chest": "Chest",                                             // smoothed root
//               "left_foot": "Foot_L", "right_foot": "Foot_R",               // contacts
//               "left_toe": "Toes_L", "right_toe": "Toes_R"},
//     "mirror": [["Shoulder_L", "Shoulder_R"], ...],   // left/right pairs; others map to themselves
//     "ignore": ["joint_Root", "*Finger*"]              // BVH joints dropped ('*' wildcards)
//   }
// The joints named in "parts" are the network joints; they keep the BVH's hierarchy order, and
// each one's parent is its nearest kept ancestor. Every other BVH joint must match "ignore".
#pragma once

#include <array>
#include <string>
#include <vector>

#include "mocha/core/skeleton.h"

namespace mocha {

enum class BodyPart { Spine = 0, Neck, LeftArm, RightArm, LeftLeg, RightLeg };
constexpr int kBodyParts = 6;
const char* bodyPartName(BodyPart p);  // "spine", "neck", "left_arm", ...

struct SkeletonProfile {
  std::string name;
  std::string description;
  std::string units;  // "" = detect
  struct Part {
    BodyPart part;
    std::vector<std::string> joints;
  };
  std::vector<Part> parts;  // six, network order
  std::string left_hip, right_hip, left_shoulder, right_shoulder, chest;
  std::string left_foot, right_foot, left_toe, right_toe;
  std::vector<std::pair<std::string, std::string>> mirror;
  std::vector<std::string> ignore;

  // Parses and validates; errors name `source` and the field.
  static SkeletonProfile fromJson(const std::string& json_text, const std::string& source);
  static SkeletonProfile load(const std::string& path);
  std::string toJson() const;

  std::vector<std::string> namedJoints() const;  // every joint the profile names
  const std::string& rootJoint() const;  // first joint of the spine part
};

// The built-in profiles: "bandai", "mocha24", "cmu31".
const std::vector<SkeletonProfile>& builtinProfiles();
// A built-in name, or a path to a JSON file.
SkeletonProfile findProfile(const std::string& name_or_path);

// A profile applied to a concrete BVH skeleton.
struct SkeletonMap {
  SkeletonProfile profile;
  std::vector<int> source_index;  // network joint -> BVH joint
  Skeleton skeleton;              // network joints only: names, parents, rest offsets (metres)
  std::vector<int> part_of;       // network joint -> body part index (0..5, network part order)
  std::vector<int> mirror_of;     // network joint -> its left/right partner (itself if none)
  int left_hip = -1, right_hip = -1, left_shoulder = -1, right_shoulder = -1, chest = -1;
  int left_foot = -1, right_foot = -1, left_toe = -1, right_toe = -1;

  int joints() const { return skeleton.size(); }
  // Joints of each body part in network order.
  std::vector<std::vector<int>> partJoints() const;
  // Per network joint: 1 for the legs' joints, each toe and its three ancestors (foot, lower and
  // upper leg: the chain foot IK bends), 0 for the others.
  std::vector<char> legJoints() const;
};

struct ProfileMatch {
  bool ok = false;
  std::vector<std::string> missing;    // joints the profile names that the BVH lacks
  std::vector<std::string> unmapped;   // BVH joints neither named nor ignored
  std::string problem;                 // hierarchy problems (a part's joint under another root...)
  std::string describe() const;
};

// Checks whether `profile` fits `bvh`; fills `out` when it does.
ProfileMatch matchProfile(const SkeletonProfile& profile, const Skeleton& bvh, SkeletonMap* out);
// Applies the profile or throws mocha::Error that lists the missing and unmapped joints.
SkeletonMap mapSkeleton(const SkeletonProfile& profile, const Skeleton& bvh, const std::string& source);
// Tries every built-in profile; returns the index of the first that fits, or -1.
int detectProfile(const Skeleton& bvh, SkeletonMap* out, std::vector<ProfileMatch>* all = nullptr);

// Re-expresses a BVH motion on the network joints of `map`: full forward kinematics, then each kept
// joint's transform relative to its kept parent (dropped joints are folded in exactly).
Motion extractMotion(const Motion& bvh_motion, const SkeletonMap& map);

bool globMatch(const std::string& pattern, const std::string& text);

// A plausible skeleton for a profile alone (each part a chain hanging from the root; unit
// offsets), for sizing networks when no BVH file is at hand. Not a real hierarchy.
Skeleton sketchSkeleton(const SkeletonProfile& profile);

}  // namespace mocha
