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
