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

// A pose's world rotations and positions (local translations: the rest offsets).
struct Pose {
  std::vector<Quat> g;
  std::vector<Vec3> p;
};
Pose pose(const Skeleton& s, const std::vector<Quat>& local) {
  Pose out;
  poseTransforms(s, local, out.p, out.g);
  return out;
}

// The body's frame as columns (left, up, forward); a zero matrix where it has none.
Mat3 bodyFrame(const std::vector<Vec3>& p, const HumanoidMap& m) {
  const Vec3 up = normalize(p[size_t(m[R::Chest])] - p[size_t(m[R::Hips])]);
  const Vec3 side = p[size_t(m[R::LeftUpperLeg])] - p[size_t(m[R::RightUpperLeg])];
  const Vec3 left = normalize(side - up * dot(side, up));
  if (length(up) < 0.5 || length(left) < 0.5) return Mat3::diagonal(0, 0, 0);
  return Mat3::fromColumns(left, up, cross(left, up));
}

// The frame of world axes nearest a body frame: up to the nearest axis, left to the nearest of
// the other two.
Mat3 snapToAxes(const Mat3& f) {
  const Vec3 up = f.column(1), left = f.column(0);
  auto axis = [](const Vec3& v, int skip) {
    int best = -1;
    for (int i = 0; i < 3; ++i)
      if (i != skip && (best < 0 || std::abs(v[i]) > std::abs(v[best]))) best = i;
    Vec3 a{0, 0, 0};
    a[best] = v[best] < 0 ? -1 : 1;
    return std::pair{a, best};
  };
  const auto [u, iu] = axis(up, -1);
  const auto [l, il] = axis(left, iu);
  (void)il;
  return Mat3::fromColumns(l, u, cross(l, u));
}

Mat3 worldFrame(const Skeleton& s, const HumanoidMap& m, const std::vector<Vec3>& p) {
  const Mat3 f = bodyFrame(p, m);
  if (!(f.determinant() > 0.5))
    fail("retarget: the standing pose of the skeleton rooted at '" + (s.size() ? s.names[0] : std::string()) +
         "' has no body frame (the hips and the chest, or the two hips, in one place)");
  return snapToAxes(f);
}

// Height of the hips above the feet, along `up`.
double legLength(const std::vector<Vec3>& p, const HumanoidMap& m, const Vec3& up) {
  double h = 0;
  for (R foot : {R::LeftFoot, R::RightFoot}) h += dot(p[size_t(m[R::Hips])] - p[size_t(m[foot])], up);
  return h / 2;
}

}  // namespace

int nextRoleJoint(const HumanoidMap& m, HumanoidRole r) {
  for (R n : nextRoles(r))
    if (m[n] >= 0) return m[n];
  return -1;
}

bool restStands(const Skeleton& s, const HumanoidMap& m) {
  const std::vector<Vec3> p = restPositions(s);
  auto dir = [&](R a, R b) { return normalize(p[size_t(m[b])] - p[size_t(m[a])]); };
  const Vec3 up = dir(R::Hips, R::Head);
  const double straight = std::cos(degToRad(25)), apart = std::cos(degToRad(30));
  for (R side : {R::LeftUpperLeg, R::RightUpperLeg}) {
    const R foot = R(int(side) + 2), toes = R(int(side) + 3);
    if (dot(dir(side, foot), up) > -straight) return false;  // the leg straight down
    if (m[toes] >= 0 && std::abs(dot(dir(foot, toes), up)) > apart) return false;  // the foot not along it
  }
  for (R side : {R::LeftUpperArm, R::RightUpperArm})
    if (dot(dir(side, R(int(side) + 2)), up) > apart) return false;  // the arms not along the spine
  return length(up) > 0.5;
}

std::vector<Quat> standingTPose(const HumanoidRig& rig) {
  const Skeleton& s = rig.skeleton;
  const HumanoidMap& m = rig.map;
  std::vector<Quat> local = rig.standing.empty() ? std::vector<Quat>(size_t(s.size())) : rig.standing;
  if (local.size() != size_t(s.size()))
    fail("retarget: a standing pose of " + std::to_string(local.size()) + " joints for a skeleton of " + std::to_string(s.size()));
  const Pose standing = pose(s, local);
  const Mat3 frame = bodyFrame(standing.p, m), world = worldFrame(s, m, standing.p);
  const Vec3 left = world.column(0), up = world.column(1), forward = world.column(2);
  // Turns joint j by the world rotation q (its subtree follows).
  auto turn = [&](int j, const Quat& q, const Pose& now) {
    const int p = s.parents[j];
    const Quat gp = p < 0 ? Quat() : now.g[size_t(p)];
    local[size_t(j)] = normalize(gp.inverse() * q * gp * local[size_t(j)]);
  };
  turn(m[R::Hips], quatFromMatrix(world * frame.transposed()), standing);  // square to the world
  for (int j = 0; j < s.size(); ++j) {  // parents before children
    HumanoidRole r;
    if (!m.roleOf(j, r) || r == R::Hips) continue;
    const int n = nextRoleJoint(m, r);
    if (n < 0) continue;
    Vec3 want;
    switch (r) {
      case R::Spine: case R::Chest: case R::Neck: want = up; break;
      case R::LeftShoulder: case R::LeftUpperArm: case R::LeftLowerArm: want = left; break;
      case R::RightShoulder: case R::RightUpperArm: case R::RightLowerArm: want = left * -1.0; break;
      case R::LeftFoot: case R::RightFoot: {
        // Forward, at the pitch the foot stands with (ankle above the ball of the foot).
        const double rise = std::clamp(dot(normalize(standing.p[size_t(n)] - standing.p[size_t(j)]), up), -0.95, 0.95);
        want = forward * std::sqrt(1 - rise * rise) + up * rise;
        break;
      }
      default: want = up * -1.0; break;  // upper and lower legs
    }
    const Pose now = pose(s, local);
    const Vec3 bone = now.p[size_t(n)] - now.p[size_t(j)];
    if (length(bone) > 1e-9) turn(j, quatBetween(normalize(bone), want), now);
  }
  return local;
}

Vec3 rigUp(const HumanoidRig& rig) {
  const std::vector<Quat> local = rig.standing.empty() ? std::vector<Quat>(size_t(rig.skeleton.size())) : rig.standing;
  return worldFrame(rig.skeleton, rig.map, pose(rig.skeleton, local).p).column(1);
}

Retarget::Retarget(const HumanoidRig& from, const HumanoidRig& to, const RetargetOptions& o)
    : from_(from.skeleton), to_(to.skeleton), source_of_(size_t(to_.size()), -1), from_inv_(size_t(from_.size())),
      to_post_(size_t(to_.size())) {
  from_hips_ = from.map[R::Hips];
  to_hips_ = to.map[R::Hips];
  if (from_hips_ < 0 || to_hips_ < 0) fail("retarget: a skeleton without hips");
  const Pose tf = pose(from_, standingTPose(from));
  to_rest_ = standingTPose(to);
  const Pose tt = pose(to_, to_rest_);
  const Mat3 wf = worldFrame(from_, from.map, tf.p), wt = worldFrame(to_, to.map, tt.p);
  world_ = quatFromMatrix(wt * wf.transposed());
  const Quat wi = world_.inverse();
  for (int j = 0; j < from_.size(); ++j) from_inv_[size_t(j)] = tf.g[size_t(j)].inverse();
  for (int d = 0; d < to_.size(); ++d) {
    HumanoidRole r;
    if (!to.map.roleOf(d, r) || from.map[r] < 0) continue;
    source_of_[size_t(d)] = from.map[r];
    to_post_[size_t(d)] = wi * tt.g[size_t(d)];
  }
  if (o.scale_root) {
    const double lf = legLength(tf.p, from.map, wf.column(1)), lt = legLength(tt.p, to.map, wt.column(1));
    if (!(lf > 1e-6) || !(lt > 1e-6)) fail("retarget: a skeleton whose feet are not below its hips in its T-pose");
    scale_ = lt / lf;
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
  std::vector<Vec3> pt(static_cast<size_t>(T));
  for (int d = 0; d < T; ++d) {
    const int p = to_.parents[d], s = source_of_[size_t(d)];
    if (s >= 0) gt[size_t(d)] = normalize(world_ * gs[size_t(s)] * from_inv_[size_t(s)] * to_post_[size_t(d)]);
    else gt[size_t(d)] = (p < 0 ? Quat() : gt[size_t(p)]) * (carry_rot ? carry_rot[d] : to_rest_[size_t(d)]);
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

std::array<FootIkLeg, 2> humanoidLegs(const HumanoidMap& map) {
  auto leg = [&](R upper, R lower, R foot, R toes) {
    FootIkLeg l{map[upper], map[lower], map[foot], map[toes]};
    if (l.toe < 0) l.toe = l.ankle;
    return l;
  };
  return {leg(R::LeftUpperLeg, R::LeftLowerLeg, R::LeftFoot, R::LeftToes), leg(R::RightUpperLeg, R::RightLowerLeg, R::RightFoot, R::RightToes)};
}

ContactRetarget::ContactRetarget(const HumanoidRig& from, const HumanoidRig& to, double fps, const ContactRetargetOptions& options,
                                 const RetargetOptions& retarget)
    : retarget_(from, to, retarget), opt_(options), from_(from.skeleton) {
  if (!(fps >= 1 && fps <= 1000)) fail("retarget: a rate of " + std::to_string(fps) + " Hz is out of range (1 to 1000)");
  if (!(opt_.contact_speed >= 0) || !(opt_.speed_window >= 0) || !(opt_.max_gap > 0))
    fail("retarget: the contact speed and its window must not be negative, the longest gap must be positive");
  dt_ = 1.0 / fps;
  window_ = std::max(1.0, std::round(opt_.speed_window * fps)) * dt_;
  const std::array<FootIkLeg, 2> src = humanoidLegs(from.map), dst = humanoidLegs(to.map);
  from_toes_ = {src[0].toe, src[1].toe};
  bool legs = from_toes_[0] >= 0 && from_toes_[1] >= 0;
  for (const FootIkLeg& l : dst) legs = legs && l.upper >= 0 && l.lower >= 0 && l.ankle >= 0 && l.toe >= 0;
  if (legs && opt_.contact_speed > 0) {
    FootIkOptions fo = opt_.foot;
    fo.contacts = FootContacts::Source;
    fo.foot_height = -1e9;  // the retarget's heights
    ik_ = std::make_unique<FootIk>(to.skeleton.parents, dst, fo, fps, rigUp(to));
  }
}

ContactRetarget::~ContactRetarget() = default;

void ContactRetarget::reset() {
  track_.clear();
  planted_[0] = planted_[1] = false;
  if (ik_) ik_->reset();
}

void ContactRetarget::applyFrame(const Quat* rot, const Vec3* pos, Quat* out_rot, Vec3* out_pos, double time) {
  retarget_.applyFrame(rot, pos, nullptr, out_rot, out_pos);
  if (!ik_) return;
  if (!track_.empty()) {
    const double last = track_.back().time;
    if (!std::isfinite(time)) time = last + dt_;
    if (!(time > last && time - last <= opt_.max_gap)) reset();  // a new take
  }
  if (!std::isfinite(time)) time = 0;
  // The source's toes in its world, and their speed over the window, on the target's legs.
  forwardKinematics(from_.parents, rot, pos, gp_, gr_);
  track_.push_back({time, {gp_[size_t(from_toes_[0])], gp_[size_t(from_toes_[1])]}});
  // The oldest kept: the newest at least window_ back (half a frame's slack for clock jitter).
  while (track_.size() > 2 && time - track_[1].time >= window_ - 0.5 * dt_) track_.pop_front();
  const double span = time - track_.front().time;
  for (int s = 0; s < 2; ++s) {
    // (the first frame has no speed: no contact yet)
    const double speed = span > 0 ? length(track_.back().at[size_t(s)] - track_.front().at[size_t(s)]) * retarget_.rootScale() / span : 0.0;
    planted_[s] = span > 0 && speed < opt_.contact_speed;
  }
  const int T = retarget_.target().size();
  rot_.assign(out_rot, out_rot + T);
  pos_.assign(out_pos, out_pos + T);
  ik_->apply(rot_, pos_, planted_);
  std::copy(rot_.begin(), rot_.end(), out_rot);
}

Motion ContactRetarget::apply(const Motion& m) {
  if (m.joints() != from_.size()) fail("retarget: the motion has " + std::to_string(m.joints()) + " joints, the source skeleton " + std::to_string(from_.size()));
  if (std::abs(m.fps() * dt_ - 1) > 1e-6) fail("retarget: the motion is at " + std::to_string(m.fps()) + " fps, the contacts' retarget at " + std::to_string(1 / dt_));
  reset();
  Motion out;
  out.skeleton = retarget_.target();
  out.frame_time = m.frame_time;
  out.resize(m.frames);
  for (int f = 0; f < m.frames; ++f)
    applyFrame(&m.rotations[size_t(f) * from_.size()], &m.positions[size_t(f) * from_.size()], &out.rotations[size_t(f) * out.joints()],
               &out.positions[size_t(f) * out.joints()]);
  return out;
}

}  // namespace mocha
