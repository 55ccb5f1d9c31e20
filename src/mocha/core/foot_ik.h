// Foot-contact clean-up for the online characterizer (reference spec 10.3 step 6, in the style of
// Learned Motion Matching): while the source has a foot in contact, the output's toe is locked to
// where the contact began (at least foot_height above the ground) and the leg reaches it by
// two-bone IK on (upper leg, lower leg); on release the lock blends out with a critically damped
// spring. Only the two leg rotations change; bone lengths and the hips stay as they are.
//
// Works on poses of a profile's network joints (joint 0 = hips, world translation; the others
// local), metres, Y up. The toes are the profile's toe joints; heel, knee and hip are their
// parent, grandparent and great-grandparent.
#pragma once

#include <vector>

#include "mocha/core/profile.h"

namespace mocha {

struct FootIkOptions {
  double unlock_radius = 0.2;       // m: a locked toe further than this from the pose's own toe unlocks
  double foot_height = 0.02;        // m: lowest height of a locked toe
  double blend_halflife = 0.1;      // s: spring half-life of the blend in and out of a lock
  double max_length_buffer = 0.015; // m: the leg never straightens closer than this to full length
};

class FootIk {
 public:
  FootIk(const SkeletonMap& map, const FootIkOptions& options, double fps);
  void reset();
  // contacts[0] = left, [1] = right. Modifies the upper- and lower-leg rotations of `rotations`.
  void apply(std::vector<Quat>& rotations, const std::vector<Vec3>& positions, const bool contacts[2]);

 private:
  struct Side {
    int toe = -1, heel = -1, knee = -1, hip = -1;
    bool locked = false, contact = false, fresh = true;
    Vec3 point, offset, offset_vel, prev_input, pole{0, 0, 1};
  };
  std::vector<int> parents_;
  FootIkOptions opt_;
  double dt_;
  Side side_[2];
};

// Two-bone IK: rotates the local rotations of `a` (hip) and `b` (knee) so that `c` (heel) reaches
// `target` as closely as the bone lengths allow. Global positions and rotations are of the
// current pose; `pole` is a direction the knee should bend towards.
void twoBoneIk(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& target, const Vec3& pole, const Quat& a_global,
               const Quat& b_global, Quat& a_local, Quat& b_local, double max_length_buffer);

}  // namespace mocha
