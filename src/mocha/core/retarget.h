// A motion from one humanoid skeleton onto another, by their humanoid roles (core/humanoid.h).
//
// Each rig is met in its own standing T-pose, solved from a pose in which it stands (a "standing
// pose": its rest pose where the rest stands, as for CMU, Mixamo or Unreal rigs; else a pose
// taken from motion, as for Bandai, whose BVH rest has every bone along its local X):
//   - the body frame of the standing pose (up: hips to chest; left: right hip to left hip;
//     forward: left x up), snapped to the world's nearest axes, is the rig's world frame; one
//     rotation W between the two rigs' world frames lets Z-up and Y-up rigs meet;
//   - the T-pose: the hips turned square to that frame, then each role's bone (a joint to the next
//     role down its chain) swung, by the shortest rotation, onto its T-pose direction: the spine
//     and neck up, the arms out to their side, the legs down, the feet forward at the pitch they
//     stand with. Joints without a role keep the standing pose's rotation.
//   - each frame, a role's world rotation on the target is W (G T_s^-1) W^-1 T_t: its rotation
//     away from the source's T-pose, applied to the target's T-pose (G the source joint's world
//     rotation; T_s, T_t the roles' world rotations in the two T-poses). A rig retargeted onto
//     itself is unchanged, and a round trip through any other rig comes back exactly.
// Joints of the target without a role (extra spine joints, twist bones, fingers) keep their
// standing-pose rotation, or the rotations of a `carry` motion on the target skeleton (the
// input's own, when the output goes back onto the input rig). Units and frame rates are the
// Motion's (metres, any rate): the root's path is scaled by the ratio of the T-poses' leg lengths.
#pragma once

#include <array>
#include <cmath>
#include <deque>
#include <memory>
#include <vector>

#include "mocha/core/foot_ik.h"
#include "mocha/core/humanoid.h"
#include "mocha/core/skeleton.h"

namespace mocha {

// One side of a retarget.
struct HumanoidRig {
  Skeleton skeleton;
  HumanoidMap map;
  // Local rotations (one per joint) of a pose in which the body stands upright on flat feet;
  // empty: the rest pose (which must then stand: restStands); else, say, meanPose of its motion.
  std::vector<Quat> standing;
};

// The joint a role's bone points to: the next role down its chain that the rig has (the hips to
// the spine, else the chest; the upper arm to the lower arm ...), or -1 (hands, head, toes).
int nextRoleJoint(const HumanoidMap& map, HumanoidRole r);

// Whether the rest pose stands: both legs straight down from the hips (within about 25 degrees)
// and the spine straight up from them. Bandai's rest does not (every bone along its local X).
bool restStands(const Skeleton& s, const HumanoidMap& map);

// The rig's standing T-pose (see above), as local rotations; throws mocha::Error naming the
// problem when the standing pose has no body frame (hips and chest in one place, hips side by
// side with nothing between).
std::vector<Quat> standingTPose(const HumanoidRig& rig);

// The world's up of a rig (a unit axis): its standing pose's, snapped to the nearest axis.
Vec3 rigUp(const HumanoidRig& rig);

struct RetargetOptions {
  // Scale the hips' path by the target's leg length over the source's (the T-poses' hip heights
  // above the feet), so that strides fit the legs; false: the path as it is, in metres.
  bool scale_root = true;
};

class Retarget {
 public:
  Retarget(const HumanoidRig& from, const HumanoidRig& to, const RetargetOptions& options = {});

  // `m` (on the source skeleton) on the target skeleton, frame by frame; `carry`, when given, is
  // a motion on the target skeleton with at least m.frames frames whose rotations the joints
  // without a role keep.
  Motion apply(const Motion& m, const Motion* carry = nullptr) const;
  // One frame: the source's local rotations and positions (m.joints() each) to the target's;
  // carry_rot may be null (the standing pose's).
  void applyFrame(const Quat* rot, const Vec3* pos, const Quat* carry_rot, Quat* out_rot, Vec3* out_pos) const;

  const Skeleton& target() const { return to_; }
  double rootScale() const { return scale_; }
  Quat worldAlignment() const { return world_; }

 private:
  Skeleton from_, to_;
  std::vector<int> source_of_;  // target joint -> source joint driving it, or -1
  std::vector<Quat> from_inv_;  // source joint -> T_s^-1
  std::vector<Quat> to_post_;   // target joint -> W^-1 T_t
  std::vector<Quat> to_rest_;   // target joint -> its standing local rotation (joints without a role)
  int from_hips_ = 0, to_hips_ = 0;
  Quat world_;
  double scale_ = 1;
};

// A rig's legs for foot IK (core/foot_ik.h), left then right: its upper and lower legs, feet and
// toes (the foot itself on a rig without toes); a leg missing a role has -1 there.
std::array<FootIkLeg, 2> humanoidLegs(const HumanoidMap& map);

// The retarget keeps the source's planted feet planted (ContactRetarget).
struct ContactRetargetOptions {
  // m/s on the target's legs (the source's toe speed times Retarget::rootScale): a source toe
  // slower than this stands (the model's features' contact_speed, core/features.h); 0: none
  // does (the plain retarget).
  double contact_speed = 0.2;
  // s: a toe's speed is its path over this long before the frame (at least one frame; the
  // model's frame time, as the characterizer measures its source's toes).
  double speed_window = 1.0 / 30;
  // s: a frame this long after the last one, or not after it, begins again (a new take: no
  // contact, no lock).
  double max_gap = 0.5;
  // The lock (contacts: the source's; no floor: the toes keep the retarget's heights).
  FootIkOptions foot;
};

// A retarget that keeps the source's contacts, frame by frame (causal, for files and streams):
// two rigs' legs differ in their thighs, shins and feet, so the source's hips' path scaled by the
// legs' ratio, on the source's leg rotations, moves a foot the source plants (a Xia jump's
// crouch: its toes went 0.2-0.3 m/s on the model's legs while the source's stood, and neither
// the network nor the characterizer's foot IK saw a planted foot). While a source toe stands,
// the target's toe is locked along the floor where the contact began (two-bone IK on the
// target's legs: FootIk with the source's contacts); heights stay the retarget's.
class ContactRetarget {
 public:
  ContactRetarget(const HumanoidRig& from, const HumanoidRig& to, double fps, const ContactRetargetOptions& options = {},
                  const RetargetOptions& retarget = {});
  ~ContactRetarget();
  void reset();  // a new take: no contact, no lock
  // As Retarget::applyFrame (no carried rotations), the next frame of the take, at `time`
  // seconds (a stream's frame time: lost frames leave a gap the toes' speeds span); NaN: one frame
  // after the last.
  void applyFrame(const Quat* rot, const Vec3* pos, Quat* out_rot, Vec3* out_pos, double time = std::nan(""));
  Motion apply(const Motion& m);  // a whole motion at `fps`, from a reset
  const Retarget& retarget() const { return retarget_; }
  bool planted(int side) const { return planted_[side]; }  // the source's toe stood at the last frame

 private:
  Retarget retarget_;
  ContactRetargetOptions opt_;
  Skeleton from_;
  std::array<int, 2> from_toes_{-1, -1};
  double dt_ = 1.0 / 30;
  double window_ = 1.0 / 30;  // s: speed_window in whole frames, at least one
  struct Toes {
    double time;
    std::array<Vec3, 2> at;
  };
  std::deque<Toes> track_;  // the source's toes back to window_ before the newest
  std::unique_ptr<FootIk> ik_;             // null where either rig lacks a leg
  bool planted_[2] = {false, false};
  std::vector<Quat> rot_;
  std::vector<Vec3> pos_, gp_;
  std::vector<Quat> gr_;
};

}  // namespace mocha
