#include "mocha/live/vmc_rig.h"

#include <cctype>

#include "mocha/core/error.h"

namespace mocha::live {

std::string unityBoneName(HumanoidRole r) {
  std::string out;
  bool up = true;
  for (const char* c = humanoidRoleName(r); *c; ++c) {
    if (*c == '_') {
      up = true;
      continue;
    }
    out.push_back(up ? char(std::toupper(static_cast<unsigned char>(*c))) : *c);
    up = false;
  }
  return out;
}

int unityParentRole(HumanoidRole r, const std::vector<bool>& present) {
  using R = HumanoidRole;
  auto first = [&](std::initializer_list<R> rs) {
    for (R x : rs)
      if (present[size_t(x)]) return int(x);
    return -1;
  };
  switch (r) {
    case R::Hips: return -1;
    case R::Spine: return int(R::Hips);
    case R::Chest: return first({R::Spine, R::Hips});
    case R::Neck: return first({R::Chest, R::Spine, R::Hips});
    case R::Head: return first({R::Neck, R::Chest, R::Spine, R::Hips});
    case R::LeftShoulder: case R::RightShoulder: return first({R::Chest, R::Spine, R::Hips});
    case R::LeftUpperArm: return first({R::LeftShoulder, R::Chest, R::Spine, R::Hips});
    case R::RightUpperArm: return first({R::RightShoulder, R::Chest, R::Spine, R::Hips});
    case R::LeftUpperLeg: case R::RightUpperLeg: return int(R::Hips);
    default: return int(r) - 1;  // lower arm, hand, lower leg, foot, toes: the previous role of the limb
  }
}

Skeleton vmcSkeleton(const VmcFrame& frame) {
  std::vector<bool> present(size_t(kHumanoidRoles), false);
  std::vector<const VmcBone*> bone(size_t(kHumanoidRoles), nullptr);
  std::string missing;
  for (int k = 0; k < kHumanoidRoles; ++k) {
    bone[size_t(k)] = frame.bone(unityBoneName(HumanoidRole(k)));
    present[size_t(k)] = bone[size_t(k)] != nullptr;
    if (!present[size_t(k)] && !humanoidRoleOptional(HumanoidRole(k))) missing += (missing.empty() ? "" : ", ") + unityBoneName(HumanoidRole(k));
  }
  if (!missing.empty()) fail("VMC: the stream has no " + missing + " bone (a humanoid needs them)");
  Skeleton s;
  std::vector<int> joint(size_t(kHumanoidRoles), -1);
  // Parents before children: the roles in an order where each parent comes first.
  using R = HumanoidRole;
  const R order[] = {R::Hips, R::Spine, R::Chest, R::Neck, R::Head, R::LeftShoulder, R::LeftUpperArm, R::LeftLowerArm, R::LeftHand,
                     R::RightShoulder, R::RightUpperArm, R::RightLowerArm, R::RightHand, R::LeftUpperLeg, R::LeftLowerLeg, R::LeftFoot,
                     R::LeftToes, R::RightUpperLeg, R::RightLowerLeg, R::RightFoot, R::RightToes};
  for (R r : order) {
    if (!present[size_t(r)]) continue;
    const int p = unityParentRole(r, present);
    joint[size_t(r)] = s.size();
    s.addJoint(unityBoneName(r), p < 0 ? -1 : joint[size_t(p)], r == R::Hips ? Vec3{0, 0, 0} : bone[size_t(r)]->position);
  }
  return s;
}

void vmcPose(const VmcFrame& frame, const Skeleton& s, Quat* rot, Vec3* pos) {
  for (int j = 0; j < s.size(); ++j) {
    const VmcBone* b = frame.bone(s.names[size_t(j)]);
    rot[j] = b ? b->rotation : Quat();
    pos[j] = s.offsets[j];
    if (s.parents[j] < 0 && b) {
      // The hips: their position, under the root's transform where the sender gives one.
      rot[j] = frame.has_root ? normalize(frame.root.rotation * b->rotation) : b->rotation;
      pos[j] = frame.has_root ? frame.root.rotation.rotate(b->position) + frame.root.position : b->position;
    }
  }
}

VmcPoser::VmcPoser(const HumanoidRig& rig)
    : rig_(rig), tpose_inv_(size_t(rig.skeleton.size())), parent_role_(size_t(kHumanoidRoles), -1), offset_(size_t(kHumanoidRoles)) {
  const Skeleton& s = rig.skeleton;
  std::vector<Quat> g;
  std::vector<Vec3> p;
  poseTransforms(s, standingTPose(rig), p, g);
  for (int j = 0; j < s.size(); ++j) tpose_inv_[size_t(j)] = g[size_t(j)].inverse();
  // The rig's world frame (left, up, forward) onto VMC's (+X, +Y, +Z).
  const Vec3 up = rigUp(rig);
  const int l = rig.map[HumanoidRole::LeftUpperLeg], r = rig.map[HumanoidRole::RightUpperLeg];
  Vec3 left = p[size_t(l)] - p[size_t(r)];
  left = normalize(left - up * dot(left, up));
  to_vmc_ = quatFromMatrix(Mat3::fromColumns(left, up, cross(left, up)).transposed());
  for (int k = 0; k < kHumanoidRoles; ++k) {
    const int j = rig.map.joint[size_t(k)];
    if (j < 0) continue;
    for (int a = s.parents[j]; a >= 0; a = s.parents[a]) {
      HumanoidRole ar;
      if (rig.map.roleOf(a, ar)) {
        parent_role_[size_t(k)] = int(ar);
        offset_[size_t(k)] = to_vmc_.rotate(p[size_t(j)] - p[size_t(a)]);
        break;
      }
    }
  }
}

VmcFrame VmcPoser::frame(const Motion& m, int f) const {
  if (m.joints() != rig_.skeleton.size()) fail("VMC: the motion does not fit the rig");
  std::vector<Vec3> p;
  std::vector<Quat> g;
  forwardKinematics(m, f, p, g);
  // Per role: its world turn away from the T-pose, in VMC's world.
  std::vector<Quat> turn(static_cast<size_t>(kHumanoidRoles));
  for (int k = 0; k < kHumanoidRoles; ++k) {
    const int j = rig_.map.joint[size_t(k)];
    if (j >= 0) turn[size_t(k)] = normalize(to_vmc_ * g[size_t(j)] * tpose_inv_[size_t(j)] * to_vmc_.inverse());
  }
  VmcFrame out;
  out.has_root = true;
  out.root.name = "root";
  out.loaded = true;
  for (int k = 0; k < kHumanoidRoles; ++k) {
    const int j = rig_.map.joint[size_t(k)];
    if (j < 0) continue;
    VmcBone b;
    b.name = unityBoneName(HumanoidRole(k));
    const int pr = parent_role_[size_t(k)];
    b.rotation = pr < 0 ? turn[size_t(k)] : normalize(turn[size_t(pr)].inverse() * turn[size_t(k)]);
    b.position = pr < 0 ? to_vmc_.rotate(p[size_t(j)]) : offset_[size_t(k)];
    out.bones.push_back(b);
  }
  return out;
}

}  // namespace mocha::live
