// Training-data augmentation on network-joint motions: left/right mirroring and bone-length
// scaling (the dataset cache's mirrored clips and scaled characters). Offline only.
#pragma once

#include <string>
#include <vector>

#include "mocha/core/motion_ops.h"

namespace mocha {

// ---- mirroring --------------------------------------------------------------------------------
// Reflects the motion across the character's sagittal plane (world x -> -x) and swaps left and
// right joints. Joint j takes the role of its partner k: its global rotation becomes
// M_w R_k A_j, with M_w = diag(-1, 1, 1) and A_j a reflection (a signed permutation with
// determinant -1) taking j's rest frame to k's. In local terms, with p the parent of j:
//   lrot'_j = A_p^T lrot_k A_j,   lpos'_j = A_p^T lpos_k,   root: M_w R_0 A_0, M_w p_0.
// Global positions are therefore exactly the reflected partner positions, and with A_k = A_j^T
// mirroring twice is the identity. The reference's LMM sign pattern is the case A_j = diag(1,1,-1)
// for every joint; skeletons such as Bandai's, whose left and right bones point along +X and -X,
// need a different A per joint, so A is detected (detectMirrorFrames).
struct MirrorFrames {
  std::vector<Mat3> A;  // per network joint
  std::string describe(const Skeleton& sk) const;  // "Hips: x -y z, ..." (image of each axis)
};
// A_j from the skeleton: the reflection that takes j's child offsets and End Site onto its
// partner's; where that leaves a choice (a bone's twist), the one that maps the partner's mean
// local rotation over `motions` closest to j's own. `motions` are on map's network joints.
MirrorFrames detectMirrorFrames(const SkeletonMap& map, const std::vector<const Motion*>& motions);
Motion mirrorMotion(const Motion& m, const SkeletonMap& map, const MirrorFrames& frames);

// Bone-length scaling. per_joint[j] scales the bones that start at joint j (the offsets of j's
// children and of its End Site), so {"LowerArm_L": 2} doubles the left forearm; `global` scales
// every bone. The root's trajectory is scaled by the ratio of new to old leg length, so strides
// and hip height stay consistent with the legs.
struct BoneScale {
  double global = 1.0;             // every bone
  std::vector<double> per_joint;   // empty or one per joint; multiplies `global`
};
Motion scaleBones(const Motion& m, const SkeletonMap& map, const BoneScale& scale);

}  // namespace mocha
