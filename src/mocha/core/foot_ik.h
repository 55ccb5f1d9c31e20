// Foot-contact clean-up for the online characterizer (reference spec 10.3 step 6, in the style of
// Learned Motion Matching): while a foot is in contact, the output's toe is locked along the floor
// to where the contact began (its height the pose's own, at least foot_height above the ground)
// and the leg reaches it by two-bone IK on (upper leg, lower leg); on release the lock blends out
// with a critically damped spring. Only the leg's rotations change (upper and lower leg; the ankle keeps
// the foot's world rotation); bone lengths and the hips stay as they are.
//
// Which feet are in contact (FootContacts): the source's (its toes slow: the reference), or the
// output pose's own toes (low and slow, with hysteresis). The output does not step in phase
// with the source: a characterized stride is longer or shorter, and its foot lands when the
// source's is still swinging, so source contacts lock it late and it slides until they do.
//
// Works on poses of a profile's network joints (joint 0 = hips, world translation; the others
// local), metres, Y up. The toes are the profile's toe joints; heel, knee and hip are their
// parent, grandparent and great-grandparent. Or on any skeleton whose legs are named
// (FootIkLeg: the input's own rig, with twist bones between and another up).
#pragma once

#include <array>
#include <cmath>
#include <string>
#include <vector>

#include "mocha/core/math.h"
#include "mocha/core/profile.h"

namespace mocha {

enum class FootContacts {
  Source,  // the source's toes are slow (the reference's rule)
  Output,  // the output pose's toe is low and slow (before IK), with hysteresis
  Either,  // either of the two
};
const char* footContactsName(FootContacts c);  // "source", "output", "either"
bool parseFootContacts(const std::string& name, FootContacts& out);

inline constexpr double kDefaultFootHeight = 0.02;  // m

struct FootIkOptions {
  FootContacts contacts = FootContacts::Either;
  double unlock_radius = 0.2;       // m: a locked toe further than this from the pose's own toe unlocks
  // m: the same while the source's foot is planted (FootContacts Source and Either): the source
  // stands there, so the toe holds against more of the pose's drift (a Xia punch into `feminine`:
  // the network's foot wandered 0.28 m from the source's planted one and, let go of, slid along
  // the floor after it; skate 0.36 -> 0.05 over the eight punches; docs/eval/README.md).
  double source_unlock_radius = 0.4;
  // m: a toe let go of while still in contact locks again once it is within this of the pose's
  // own toe (the blend done); negative: only at the next contact.
  double relock_offset = 0.01;
  // m: the lowest a toe goes (locked or not). NaN, the default: kDefaultFootHeight for FootIk on
  // its own; the Characterizer's, the model's floor on the character's legs (the toe joint's
  // height on a flat foot: format/network_motion.h, modelFloor), kDefaultFootHeight where the
  // model records none.
  double foot_height = std::nan("");
  // s: spring half-life of the blend in and out of a lock. A toe the lock lets go of while the
  // pose's is still low slides back to it along the floor for about two half-lives: 0.05 s, not
  // 0.1, took the share of a characterized Xia run's source-planted toe-frames in which the
  // output's toe slides from 31 to 27 % (`feminine`; docs/eval/README.md).
  double blend_halflife = 0.05;
  double max_length_buffer = 0.015; // m: the leg never straightens closer than this to full length
  // The foot keeps the world rotation the pose gives it (the ankle's local rotation makes up for
  // the leg's turn), so a locked toe stays where it was locked; false: the foot turns with the
  // shin, and the toe drifts with the IK's turn of the shin (a body gliding 9 cm off it in the
  // unit test took it 3.2 cm).
  bool keep_foot_rotation = true;
  // FootContacts::Output: a toe within contact_height of the lowest it has been since reset() and
  // slower than contact_speed (horizontal, smoothed over speed_halflife) comes into contact; it
  // stays in contact until it rises above release_height or moves faster than release_speed.
  double contact_height = 0.03;     // m
  double contact_speed = 0.6;       // m/s
  double release_height = 0.06;     // m
  double release_speed = 1.2;       // m/s
  double speed_halflife = 0.02;     // s
};

// One leg of a skeleton: two-bone IK turns `upper` and `lower` so that `ankle` lands where the
// locked `toe` puts it (toe = ankle on a rig without toes). Joints between them (twist bones) are
// carried.
struct FootIkLeg {
  int upper = -1, lower = -1, ankle = -1, toe = -1;
};

class FootIk {
 public:
  FootIk(const SkeletonMap& map, const FootIkOptions& options, double fps);
  // legs[0] = left, [1] = right, joints of a skeleton with `parents`; heights are along `up` (a
  // unit axis), the rest of a velocity horizontal. A leg with a joint of -1 is left alone.
  FootIk(const std::vector<int>& parents, const std::array<FootIkLeg, 2>& legs, const FootIkOptions& options, double fps,
         const Vec3& up = {0, 1, 0});
  void reset();
  // source_contacts[0] = left, [1] = right: the source's (used unless options.contacts is
  // Output). Modifies the upper- and lower-leg rotations of `rotations`, and the ankles'
  // (FootIkOptions::keep_foot_rotation).
  void apply(std::vector<Quat>& rotations, const std::vector<Vec3>& positions, const bool source_contacts[2]);
  // Whether each foot was locked by the last apply() (tests, the bench).
  bool locked(int side) const { return side_[side].locked; }

 private:
  struct Side {
    int toe = -1, heel = -1, knee = -1, hip = -1;
    bool locked = false, contact = false, fresh = true, own_contact = false, seen_velocity = false;
    double ground = 0;  // the lowest the pose's toe has been
    Vec3 velocity;      // the pose's toe's, smoothed
    Vec3 point, offset, offset_vel, prev_input, pole{0, 0, 1};
  };
  double height(const Vec3& v) const { return dot(v, up_); }
  Vec3 withHeight(const Vec3& v, double h) const { return v + up_ * (h - height(v)); }

  std::vector<int> parents_;
  FootIkOptions opt_;
  double dt_;
  Vec3 up_{0, 1, 0};
  Side side_[2];
};

// Two-bone IK: rotates the local rotations of `a` (hip) and `b` (knee) so that `c` (heel) reaches
// `target` as closely as the bone lengths allow, less `max_length_buffer` (no closer to a straight
// leg than that, unless the pose's own leg is straighter: then no straighter than the pose's).
// Global positions and rotations are of the current pose; `pole` is a direction the knee should
// bend towards.
void twoBoneIk(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& target, const Vec3& pole, const Quat& a_global,
               const Quat& b_global, Quat& a_local, Quat& b_local, double max_length_buffer);

// Root motion from the planted feet (CharacterizerOptions::root, RootScaling::Feet): the output's
// root moves so that the foot on the floor stays where it is, as a body walks on its legs; the
// source's root motion (scaled) where no foot is down. Not in the paper, whose root follows the
// source's, scaled by the network's hip speed: a characterized walk whose legs stride shorter than
// that slides its planted foot, and foot IK holding it stretched the leg to its limit.
//
// Which foot carries: of the feet near the floor (weight 1 up to `low` above `floor`, 0 from
// `high`), the one that would slide least were the root to move by the source's step, the other
// weighted down by exp(-(its slide - the least) / slide_scale); both in double support. Only
// where the source itself stands on a foot (its slower toe under source_still; none from
// source_moving): a source that glides, drifts or flies has the body go as its root does, not
// stop where the legs do not step. Causal: this frame's pose and the last one's. The step is
// smoothed by a spring (a planted toe's jitter in a network's pose would shake the whole body).
struct PlantedRootOptions {
  double floor = kDefaultFootHeight;  // m: a toe's height on a flat foot
  double low = 0.03;                  // m above `floor`: a toe this low carries fully
  double high = 0.08;                 // m above `floor`: a toe this high carries nothing
  double slide_scale = 0.2;           // m/s: how sharply the foot that slides least is chosen
  double halflife = 0.02;             // s: the step's smoothing (0: none)
  double source_still = 0.5;          // m/s: the source's slower toe this slow, the feet carry fully
  double source_moving = 1.0;         // m/s: from this fast, not at all
};

class PlantedRoot {
 public:
  PlantedRoot(const PlantedRootOptions& options, double fps, const Vec3& up = {0, 1, 0});
  void reset();  // the next frame takes the source's step
  // toes[0] = left, [1] = right: this frame's toes relative to the root's position (the pose
  // placed with its root at the origin, in the world's orientation); `root`: where the root is;
  // `source_step`: the root's move the source gives (scaled); `source_toe_speed`: the source's
  // slower toe's speed (m/s; 0 where unknown). Returns the root's move.
  Vec3 step(const Vec3 toes[2], const Vec3& root, const Vec3& source_step, double source_toe_speed);

 private:
  PlantedRootOptions opt_;
  double fps_, keep_;
  Vec3 up_;
  bool started_ = false;
  Vec3 last_[2], step_;
};

}  // namespace mocha
