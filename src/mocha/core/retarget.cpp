#include "mocha/core/retarget.h"

#include <algorithm>
#include <cmath>

#include "mocha/core/error.h"

namespace mocha {

namespace {

using R = HumanoidRole;

// The role a role's bone points to (the next joint down its chain), in order of preference. Each
// limb is four consecutive roles (shoulder, upper arm, lower arm, hand; upper leg, lower leg, foot,
// toes); their last has none.
std::vector<R> nextRoles(R r) {
  switch (r) {
    case R::Hips: return {R::Spine, R::Chest};
    case R::Spine: return {R::Chest};
    case R::Chest: return {R::Neck, R::Head};
    case R::Neck: return {R::Head};
    case R::Head: return {};
    default: {
      const int limb = int(r) - int(R::LeftShoulder);
      return limb % 4 == 3 ? std::vector<R>{} : std::vector<R>{R(int(r) + 1)};
    }
  }
}

// The body's frame in the rest pose as columns (left, up, forward).
Mat3 bodyFrame(const std::vector<Vec3>& rest, const HumanoidMap& m) {
  const Vec3 up = normalize(rest[size_t(m[R::Chest])] - rest[size_t(m[R::Hips])]);
  const Vec3 side = rest[size_t(m[R::LeftUpperLeg])] - rest[size_t(m[R::RightUpperLeg])];
  const Vec3 left = normalize(side - up * dot(side, up));
  return Mat3::fromColumns(left, up, cross(left, up));
}

// Rest height of the hips above the feet, along the body's up.
double legLength(const std::vector<Vec3>& rest, const HumanoidMap& m) {
  const Vec3 up = normalize(rest[size_t(m[R::Chest])] - rest[size_t(m[R::Hips])]);
  const Vec3 hips = rest[size_t(m[R::Hips])];
  double h = 0;
  for (R foot : {R::LeftFoot, R::RightFoot}) h += dot(hips - rest[size_t(m[foot])], up);
  return h / 2;
}

}  // namespace

Retarget::Retarget(const Skeleton& from, const HumanoidMap& fm, const Skeleton& to, const HumanoidMap& tm, const RetargetOptions& o)
    : from_(from), to_(to), source_of_(size_t(to.size()), -1), align_(size_t(to.size())) {
  const auto rest_from = restPositions(from), rest_to = restPositions(to);
  from_hips_ = fm[R::Hips];
  to_hips_ = tm[R::Hips];
  if (from_hips_ < 0 || to_hips_ < 0) fail("retarget: a skeleton without hips");
  const Mat3 w = bodyFrame(rest_to, tm) * bodyFrame(rest_from, fm).transposed();
  if (!(w.determinant() > 0.5)) fail("retarget: the skeletons' body frames do not align (degenerate rest pose)");
  world_ = quatFromMatrix(w);
  if (o.scale_root) {
    const double lf = legLength(rest_from, fm), lt = legLength(rest_to, tm);
    if (!(lf > 1e-6) || !(lt > 1e-6)) fail("retarget: a skeleton whose feet are not below its hips in the rest pose");
    scale_ = lt / lf;
  }
  // Per target joint: its source, and the rest alignment of its bone (C); a role without a next
  // joint on both skeletons (hands, head, toes) takes its parent role's C.
  std::vector<char> done(size_t(to.size()), 0);
  for (int d = 0; d < to.size(); ++d) {
    HumanoidRole r;
    if (!tm.roleOf(d, r) || fm[r] < 0) continue;
    const int s = fm[r];
    source_of_[size_t(d)] = s;
    for (R n : nextRoles(r))
      if (tm[n] >= 0 && fm[n] >= 0) {
        const Vec3 bt = rest_to[size_t(tm[n])] - rest_to[size_t(d)], bs = rest_from[size_t(fm[n])] - rest_from[size_t(s)];
        if (length(bt) > 1e-9 && length(bs) > 1e-9) {
          align_[size_t(d)] = quatBetween(normalize(bt), normalize(world_.rotate(bs)));
          done[size_t(d)] = 1;
        }
        break;
      }
    if (!done[size_t(d)])
      for (int p = to.parents[d]; p >= 0; p = to.parents[p])
        if (done[size_t(p)]) {
          align_[size_t(d)] = align_[size_t(p)];
          done[size_t(d)] = 1;
          break;
        }
  }
}

void Retarget::applyFrame(const Quat* rot, const Vec3* pos, const Quat* carry_rot, Quat* out_rot, Vec3* out_pos) const {
  // The source's world rotations and its hips' world position.
  const int F = from_.size(), T = to_.size();
  std::vector<Quat> gs(static_cast<size_t>(F)), gt(static_cast<size_t>(T));
  std::vector<Vec3> ps(static_cast<size_t>(F));
  for (int j = 0; j < F; ++j) {
    const int p = from_.parents[j];
    gs[size_t(j)] = p < 0 ? rot[j] : gs[size_t(p)] * rot[j];
    ps[size_t(j)] = p < 0 ? pos[j] : gs[size_t(p)].rotate(pos[j]) + ps[size_t(p)];
  }
  const Quat wi = world_.inverse();
  std::vector<Vec3> pt(static_cast<size_t>(T));
  for (int d = 0; d < T; ++d) {
    const int p = to_.parents[d], s = source_of_[size_t(d)];
    if (s >= 0) gt[size_t(d)] = normalize(world_ * gs[size_t(s)] * wi * align_[size_t(d)]);
    else gt[size_t(d)] = (p < 0 ? Quat() : gt[size_t(p)]) * (carry_rot ? carry_rot[d] : Quat());
    out_rot[d] = p < 0 ? gt[size_t(d)] : normalize(gt[size_t(p)].inverse() * gt[size_t(d)]);
    // Translations: the rest offsets, the hips where the source's hips are (aligned, scaled).
    if (d == to_hips_) {
      const Vec3 want = world_.rotate(ps[size_t(from_hips_)]) * scale_;
      out_pos[d] = p < 0 ? want : gt[size_t(p)].inverse().rotate(want - pt[size_t(p)]);
    } else {
      out_pos[d] = to_.offsets[d];
    }
    pt[size_t(d)] = p < 0 ? out_pos[d] : gt[size_t(p)].rotate(out_pos[d]) + pt[size_t(p)];
  }
}

Motion Retarget::apply(const Motion& m, const Motion* carry) const {
  if (m.joints() != from_.size()) fail("retarget: the motion has " + std::to_string(m.joints()) + " joints, the source skeleton " + std::to_string(from_.size()));
  if (carry && (carry->joints() != to_.size() || carry->frames < m.frames)) fail("retarget: the carried motion does not fit the target skeleton");
  Motion out;
  out.skeleton = to_;
  out.frame_time = m.frame_time;
  out.resize(m.frames);
  for (int f = 0; f < m.frames; ++f)
    applyFrame(&m.rotations[size_t(f) * from_.size()], &m.positions[size_t(f) * from_.size()],
               carry ? &carry->rotations[size_t(f) * to_.size()] : nullptr, &out.rotations[size_t(f) * to_.size()],
               &out.positions[size_t(f) * to_.size()]);
  return out;
}

}  // namespace mocha
