#include "mocha/core/foot_ik.h"

#include <algorithm>
#include <cmath>

#include "mocha/core/error.h"

namespace mocha {

namespace {

double clampUnit(double x) { return std::clamp(x, -1.0, 1.0); }

Vec3 safeNormalize(const Vec3& v, const Vec3& fallback) {
  const double n = length(v);
  return n > 1e-9 ? v * (1.0 / n) : fallback;
}

// Exact critically damped spring decay of an offset towards zero (half-life h, step dt).
void decaySpring(Vec3& x, Vec3& v, double halflife, double dt) {
  const double y = 2.0 * std::log(2.0) / (halflife + 1e-5);
  const Vec3 j = v + x * y;
  const double yd = y * dt;
  const double e = 1.0 / (1.0 + yd + 0.48 * yd * yd + 0.235 * yd * yd * yd);
  x = (x + j * dt) * e;
  v = (v - j * (y * dt)) * e;
}

}  // namespace

const char* footContactsName(FootContacts c) {
  switch (c) {
    case FootContacts::Source: return "source";
    case FootContacts::Output: return "output";
    case FootContacts::Either: return "either";
  }
  return "?";
}

bool parseFootContacts(const std::string& name, FootContacts& out) {
  for (FootContacts c : {FootContacts::Source, FootContacts::Output, FootContacts::Either})
    if (name == footContactsName(c)) {
      out = c;
      return true;
    }
  return false;
}

void twoBoneIk(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& t, const Vec3& pole, const Quat& a_gr, const Quat& b_gr,
               Quat& a_lr, Quat& b_lr, double eps) {
  const double lab = length(b - a), lcb = length(b - c);
  if (lab < 1e-9 || lcb < 1e-9) return;
  // The buffer keeps the knee from locking straight, but never bends a leg the pose itself holds
  // straighter than that: a pose's straight leg (a heel strike) stays straight.
  const double reach = std::max(lab + lcb - eps, std::min(length(c - a), lab + lcb - 1e-6));
  const double lat = std::clamp(length(t - a), 1e-6, reach);
  const Vec3 up{0, 1, 0};
  const Vec3 ca = safeNormalize(c - a, up), ba = safeNormalize(b - a, up), ab = safeNormalize(a - b, up), cb = safeNormalize(c - b, up),
             ta = safeNormalize(t - a, ca);
  const double ac_ab_0 = std::acos(clampUnit(dot(ca, ba)));
  const double ba_bc_0 = std::acos(clampUnit(dot(ab, cb)));
  const double ac_at_0 = std::acos(clampUnit(dot(ca, ta)));
  const double ac_ab_1 = std::acos(clampUnit((lcb * lcb - lab * lab - lat * lat) / (-2.0 * lab * lat)));
  const double ba_bc_1 = std::acos(clampUnit((lat * lat - lab * lab - lcb * lcb) / (-2.0 * lab * lcb)));
  const Vec3 axis0 = safeNormalize(cross(c - a, pole), safeNormalize(cross(ca, ba), Vec3{1, 0, 0}));
  const Vec3 axis1 = safeNormalize(cross(c - a, t - a), axis0);
  const Quat r0 = quatFromAxisAngle(safeNormalize(a_gr.conjugate().rotate(axis0), Vec3{1, 0, 0}), ac_ab_1 - ac_ab_0);
  const Quat r1 = quatFromAxisAngle(safeNormalize(b_gr.conjugate().rotate(axis0), Vec3{1, 0, 0}), ba_bc_1 - ba_bc_0);
  const Quat r2 = quatFromAxisAngle(safeNormalize(a_gr.conjugate().rotate(axis1), Vec3{1, 0, 0}), ac_at_0);
  // World swing after the bend: a_gr_new = R2_world R0_world a_gr = a_gr r2 r0.
  a_lr = normalize(a_lr * (r2 * r0));
  b_lr = normalize(b_lr * r1);
}

namespace {

FootIkLeg legAboveToe(const std::vector<int>& parents, int toe) {
  FootIkLeg l;
  l.toe = toe;
  l.ankle = toe >= 0 ? parents[toe] : -1;
  l.lower = l.ankle >= 0 ? parents[l.ankle] : -1;
  l.upper = l.lower >= 0 ? parents[l.lower] : -1;
  return l;
}

}  // namespace

FootIk::FootIk(const SkeletonMap& map, const FootIkOptions& options, double fps)
    : FootIk(map.skeleton.parents, {legAboveToe(map.skeleton.parents, map.left_toe), legAboveToe(map.skeleton.parents, map.right_toe)},
             options, fps) {}

FootIk::FootIk(const std::vector<int>& parents, const std::array<FootIkLeg, 2>& legs, const FootIkOptions& options, double fps,
               const Vec3& up)
    : parents_(parents), opt_(options), dt_(1.0 / fps), up_(up) {
  if (std::isnan(opt_.foot_height)) opt_.foot_height = kDefaultFootHeight;
  const int J = int(parents.size());
  for (int s = 0; s < 2; ++s) {
    const FootIkLeg& l = legs[size_t(s)];
    const bool whole = l.upper >= 0 && l.lower >= 0 && l.ankle >= 0 && l.toe >= 0 && l.upper < J && l.lower < J && l.ankle < J && l.toe < J;
    Side& d = side_[s];
    d.toe = whole ? l.toe : -1;
    d.heel = whole ? l.ankle : -1;
    d.knee = whole ? l.lower : -1;
    d.hip = whole ? l.upper : -1;
  }
}

void FootIk::reset() {
  for (Side& d : side_) {
    d.locked = d.contact = d.own_contact = d.seen_velocity = false;
    d.fresh = true;
    d.ground = 0;
    d.velocity = Vec3{};
    d.point = d.offset = d.offset_vel = d.prev_input = Vec3{};
    d.pole = Vec3{0, 0, 1};
  }
}

void FootIk::apply(std::vector<Quat>& rot, const std::vector<Vec3>& pos, const bool source_contacts[2]) {
  const int J = int(parents_.size());
  std::vector<Vec3> gp(J);
  std::vector<Quat> gr(J);
  auto fk = [&] {
    for (int j = 0; j < J; ++j) {
      const int p = parents_[j];
      if (p < 0) {
        gp[j] = pos[j];
        gr[j] = rot[j];
      } else {
        gp[j] = gr[p].rotate(pos[j]) + gp[p];
        gr[j] = gr[p] * rot[j];
      }
    }
  };
  fk();
  // The pose's own contacts: a toe low and slow comes into contact, and stays until it rises or
  // speeds up (hysteresis).
  const double keep = std::exp(-std::log(2.0) * dt_ / std::max(opt_.speed_halflife, 1e-6));
  for (int s = 0; s < 2; ++s) {
    Side& d = side_[s];
    if (d.hip < 0) continue;
    const Vec3 toe = gp[d.toe];
    if (d.fresh) {  // no velocity yet: not in contact
      d.ground = height(toe);
      d.own_contact = false;
      continue;
    }
    const Vec3 u = (toe - d.prev_input) * (1.0 / dt_);
    d.velocity = d.seen_velocity ? d.velocity * keep + u * (1.0 - keep) : u;
    d.seen_velocity = true;
    d.ground = std::min(d.ground, height(toe));
    const double speed = length(d.velocity - up_ * height(d.velocity)), above = height(toe) - d.ground;
    d.own_contact = d.own_contact ? above < opt_.release_height && speed < opt_.release_speed
                                  : above < opt_.contact_height && speed < opt_.contact_speed;
  }
  for (int s = 0; s < 2; ++s) {
    Side& d = side_[s];
    if (d.hip < 0) continue;
    const Vec3 input = gp[d.toe];
    if (d.fresh) {
      d.prev_input = input;
      d.fresh = false;
    }
    const Vec3 input_vel = (input - d.prev_input) * (1.0 / dt_);
    d.prev_input = input;
    const bool in_contact = opt_.contacts == FootContacts::Source ? source_contacts[s]
                            : opt_.contacts == FootContacts::Output ? d.own_contact
                                                                    : source_contacts[s] || d.own_contact;
    decaySpring(d.offset, d.offset_vel, opt_.blend_halflife, dt_);
    Vec3 out = (d.locked ? d.point : input) + d.offset;
    const double radius = source_contacts[s] && opt_.contacts != FootContacts::Output ? opt_.source_unlock_radius : opt_.unlock_radius;
    const bool unlock = d.locked && length(d.point - input) > radius;
    const bool settled = length(d.offset) < opt_.relock_offset;
    if (in_contact && !d.locked && (!d.contact || settled)) {
      // Contact begins (or a toe let go of in contact has reached the pose's: relock_offset):
      // lock where the toe is now, at its own height (not below foot_height). The
      // toe stops there: the spring starts from the offset, not from the toe's velocity (which
      // carried a locked running toe on for centimetres).
      d.locked = true;
      d.point = withHeight(out, std::max(std::min(height(out), height(input)), opt_.foot_height));
      d.offset = (input + d.offset) - d.point;
      d.offset_vel = Vec3{};
    } else if (d.locked && (unlock || !in_contact)) {
      // Contact ends (or the pose moved too far away): blend back to the pose's own toe.
      d.locked = false;
      d.offset = (d.point + d.offset) - input;
      d.offset_vel = d.offset_vel - input_vel;
    }
    d.contact = in_contact;
    // A locked toe is held along the floor only: its height is the pose's own (not below
    // foot_height), so a heel and toe that rise for push-off rise, and the swing after the release
    // starts as high as the pose's. (Held at the height of the lock, a rising toe pulled the leg
    // straight and the swing low: half the frames of a characterized walk had the knee at the IK's
    // limit.)
    if (d.locked) d.point = withHeight(d.point, std::max(height(input), opt_.foot_height));
    out = (d.locked ? d.point : input) + d.offset;
    out = withHeight(out, std::max(height(out), opt_.foot_height));
    // Reach: the heel goes where the target toe puts it; the knee bends the way it already does.
    const Vec3 heel_target = out + (gp[d.heel] - gp[d.toe]);
    const Vec3 mid = (gp[d.hip] + gp[d.heel]) * 0.5;
    // (a straight leg keeps the last bend direction)
    const Vec3 bend = gp[d.knee] - mid;
    if (length(bend) > 1e-3) d.pole = bend * (1.0 / length(bend));
    const Vec3 pole = d.pole;
    const Quat foot = gr[d.heel];  // the pose's foot, in the world
    twoBoneIk(gp[d.hip], gp[d.knee], gp[d.heel], heel_target, pole, gr[d.hip], gr[d.knee], rot[d.hip], rot[d.knee],
              opt_.max_length_buffer);
    fk();
    if (opt_.keep_foot_rotation) {
      rot[d.heel] = normalize(gr[parents_[d.heel]].inverse() * foot);
      fk();
    }
  }
}

PlantedRoot::PlantedRoot(const PlantedRootOptions& options, double fps, const Vec3& up)
    : opt_(options), fps_(fps), keep_(options.halflife > 0 ? std::exp(-std::log(2.0) / (options.halflife * fps)) : 0.0), up_(up) {
  if (!(opt_.high > opt_.low)) fail("planted root: 'high' must be above 'low'");
  if (!(opt_.slide_scale > 0)) fail("planted root: slide_scale must be positive");
  if (!(opt_.source_moving > opt_.source_still)) fail("planted root: source_moving must be above source_still");
}

void PlantedRoot::reset() { started_ = false; }

Vec3 PlantedRoot::step(const Vec3 toes[2], const Vec3& root, const Vec3& source_step, double source_toe_speed) {
  auto flat = [&](const Vec3& v) { return v - up_ * dot(v, up_); };
  Vec3 out = source_step;
  if (started_) {
    double weight[2], slide[2];
    Vec3 carried[2];
    for (int s = 0; s < 2; ++s) {
      carried[s] = flat(last_[s] - toes[s]);  // the root's move that keeps this toe where it was
      const double above = dot(root + source_step + toes[s], up_) - opt_.floor;
      weight[s] = std::clamp((opt_.high - above) / (opt_.high - opt_.low), 0.0, 1.0);
      slide[s] = length(flat(source_step) - carried[s]) * fps_;
    }
    const double least = std::min(slide[0], slide[1]);
    for (int s = 0; s < 2; ++s) weight[s] *= std::exp(-(slide[s] - least) / opt_.slide_scale);
    const double standing = std::clamp((opt_.source_moving - source_toe_speed) / (opt_.source_moving - opt_.source_still), 0.0, 1.0);
    const double w = std::max(weight[0], weight[1]) * standing;
    if (w > 0) {
      const Vec3 planted = (carried[0] * weight[0] + carried[1] * weight[1]) * (1.0 / (weight[0] + weight[1]));
      const Vec3 vertical = up_ * dot(source_step, up_);
      out = (planted + vertical) * w + source_step * (1.0 - w);
    }
    step_ = step_ * keep_ + out * (1.0 - keep_);
  } else {
    step_ = out;
  }
  last_[0] = toes[0];
  last_[1] = toes[1];
  started_ = true;
  return step_;
}

}  // namespace mocha
