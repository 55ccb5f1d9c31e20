#include "mocha/format/network_motion.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <nlohmann/json.hpp>

#include "mocha/core/error.h"
#include "mocha/core/features.h"
#include "mocha/core/motion_ops.h"

namespace mocha {

namespace {

void checkClip(const std::string& path, const Motion& m) {
  if (m.frames < 2) fail(path + ": the clip has " + std::to_string(m.frames) + " frame(s); at least 2 are needed");
  if (!(m.fps() >= 1.0 && m.fps() <= 1000.0))
    fail(path + ": frame rate " + std::to_string(m.fps()) + " fps cannot be resampled (1 to 1000 fps supported)");
}

double profileUnits(const SkeletonProfile& profile) {
  BvhUnits units;
  return !profile.units.empty() && parseUnits(profile.units, units) ? units.metres_per_unit : 0.0;
}

// Length of the offsets from joint `a` down to joint `b` (b below a), 0 when b is not below a.
double chainLength(const Skeleton& s, int a, int b) {
  double len = 0;
  for (int j = b; j >= 0; j = s.parents[j]) {
    if (j == a) return len;
    len += length(s.offsets[j]);
  }
  return 0;
}

// Per joint of `rig`, the scale its offset takes: the character's length over the training
// skeleton's of the role bone it lies on (the nearest role at or above its parent that has a
// next role).
std::vector<double> proportionScales(const Skeleton& rig, const HumanoidMap& rig_map, const Skeleton& model,
                                     const Skeleton& character, const HumanoidMap& model_map) {
  std::vector<double> per_role(size_t(kHumanoidRoles), 1.0);
  for (int r = 0; r < kHumanoidRoles; ++r) {
    const int a = model_map.joint[size_t(r)], b = a < 0 ? -1 : nextRoleJoint(model_map, HumanoidRole(r));
    if (b < 0) continue;
    const double lm = chainLength(model, a, b), lc = chainLength(character, a, b);
    if (lm > 1e-9 && lc > 1e-9) per_role[size_t(r)] = lc / lm;
  }
  std::vector<double> scale(size_t(rig.size()), 1.0);
  for (int j = 0; j < rig.size(); ++j)
    for (int a = rig.parents[j]; a >= 0; a = rig.parents[a]) {
      HumanoidRole r;
      if (rig_map.roleOf(a, r) && nextRoleJoint(rig_map, r) >= 0) {
        scale[size_t(j)] = per_role[size_t(r)];
        break;
      }
    }
  return scale;
}

// A rig's toe of each side (left, right), its foot where it has none; -1 where it has neither.
std::array<int, 2> toesOrFeet(const HumanoidMap& map) {
  using R = HumanoidRole;
  return {map[R::LeftToes] >= 0 ? map[R::LeftToes] : map[R::LeftFoot], map[R::RightToes] >= 0 ? map[R::RightToes] : map[R::RightFoot]};
}

// Moves the root joints of `m` by `shift` (world), every frame.
void shiftRoots(Motion& m, const Vec3& shift) {
  for (int f = 0; f < m.frames; ++f)
    for (int j = 0; j < m.joints(); ++j)
      if (m.skeleton.parents[j] < 0) m.position(f, j) = m.position(f, j) + shift;
}

}  // namespace

Motion loadNetworkMotion(const std::string& path, const SkeletonProfile& profile, double fps, SkeletonMap& map,
                         double metres_per_unit) {
  BvhReadOptions ro;
  ro.metres_per_unit = metres_per_unit != 0 ? metres_per_unit : profileUnits(profile);
  BvhClip bvh = readBvh(path, ro);
  checkClip(path, bvh.motion);
  map = mapSkeleton(profile, bvh.motion.skeleton, path);
  Motion net = extractMotion(bvh.motion, map);
  return fps > 0 ? resampleMotion(net, fps) : net;
}

HumanoidRig modelRig(const ModelBundle& model, const Skeleton& skeleton) {
  const int J = skeleton.size();
  if (model.stats.y_mean.size() != size_t(J) * kJointChannels)
    fail("model: its statistics do not fit its skeleton (" + std::to_string(model.stats.y_mean.size()) + " values for " + std::to_string(J) + " joints)");
  HumanoidRig rig;
  rig.skeleton = skeleton;
  rig.standing.resize(size_t(J));
  for (int j = 0; j < J; ++j) {
    double r6[6];
    for (int c = 0; c < 6; ++c) r6[c] = model.stats.y_mean[size_t(j) * kJointChannels + 3 + size_t(c)];
    rig.standing[size_t(j)] = quatFromMatrix(matrixFrom6D(r6));
  }
  Motion still;
  still.skeleton = skeleton;
  still.resize(1);
  for (int j = 0; j < J; ++j) still.rotation(0, j) = rig.standing[size_t(j)];
  rig.map = mapHumanoid(skeleton, "the model's skeleton", {}, &still);
  return rig;
}

double modelFloor(const ModelBundle& model) {
  const nlohmann::json j = nlohmann::json::parse(model.metadata_json, nullptr, false);
  if (j.is_discarded() || !j.is_object() || !j.contains("floor_m")) return std::nan("");
  if (!j["floor_m"].is_number() || !(std::abs(j["floor_m"].get<double>()) < 1))
    fail("model: its recorded floor (metadata 'floor_m') is not a height within a metre of 0");
  return j["floor_m"].get<double>();
}

void setModelFloor(ModelBundle& model, double floor_m) {
  if (!(std::abs(floor_m) < 1)) fail("model: a floor of " + std::to_string(floor_m) + " m is not a height within a metre of 0");
  nlohmann::json j = nlohmann::json::parse(model.metadata_json, nullptr, false);
  if (j.is_discarded() || !j.is_object()) fail("model: its metadata is not a JSON object");
  j["floor_m"] = floor_m;
  model.metadata_json = j.dump();
}

double floorHeight(const Motion& m, const HumanoidMap& map, const Vec3& up) {
  const std::array<int, 2> toes = toesOrFeet(map);
  return floorHeight(m, toes[0], toes[1], up);
}

std::string ModelInput::how() const {
  return retargeted ? "humanoid roles, retargeted onto the model's skeleton" : "profile '" + profile_map.profile.name + "'";
}

ContactRetargetOptions modelContacts(const ModelBundle& model) {
  ContactRetargetOptions o;
  o.contact_speed = model.features.contact_speed;
  o.speed_window = 1.0 / model.features.fps;
  return o;
}

ModelInput loadModelInput(const std::string& path, const ModelBundle& model, const ModelInputOptions& o) {
  ModelInput in;
  BvhReadOptions ro;
  ro.metres_per_unit = o.metres_per_unit;
  in.clip = readBvh(path, ro);
  checkClip(path, in.clip.motion);
  const ProfileMatch fit = matchProfile(model.profile, in.clip.motion.skeleton, &in.profile_map);
  if (fit.ok) {
    // The profile's units, where it names them and none were given.
    const double mpu = profileUnits(model.profile);
    if (o.metres_per_unit == 0 && mpu != 0 && std::abs(mpu - in.clip.units.metres_per_unit) > 1e-12) {
      ro.metres_per_unit = mpu;
      in.clip = readBvh(path, ro);
      matchProfile(model.profile, in.clip.motion.skeleton, &in.profile_map);
    }
    in.net = extractMotion(in.clip.motion, in.profile_map);
  } else {
    const Motion& m = in.clip.motion;
    try {
      in.rig.map = mapHumanoid(m.skeleton, path, o.humanoid, &m);
    } catch (const Error& e) {
      fail(std::string(e.what()) + "\n  (nor does profile '" + model.profile.name + "' fit it: " + fit.describe() + ")");
    }
    in.rig.skeleton = m.skeleton;
    if (!restStands(m.skeleton, in.rig.map)) in.rig.standing = meanPose(m);
    const HumanoidRig net_rig = modelRig(model, model.skeleton);
    if (o.keep_contacts) {
      in.net = ContactRetarget(in.rig, net_rig, m.fps(), modelContacts(model)).apply(m);
    } else {
      in.net = Retarget(in.rig, net_rig).apply(m);
    }
    in.retargeted = true;
    // The toes where the model's data has them: a rig's toe joint sits at its own height above
    // the sole (CMU's at it, Bandai's 4.3 cm up), which the legs' ratio does not carry.
    const double floor = modelFloor(model);
    if (std::isfinite(floor)) {
      const Vec3 up = rigUp(net_rig);
      shiftRoots(in.net, up * (floor - floorHeight(in.net, net_rig.map, up)));
    }
  }
  if (o.fps > 0) in.net = resampleMotion(in.net, o.fps);
  return in;
}

bool parseOutputRig(const std::string& name, OutputRig& out) {
  if (name == "character") out = OutputRig::Character;
  else if (name == "input") out = OutputRig::Input;
  else return false;
  return true;
}

const char* outputRigName(OutputRig r) { return r == OutputRig::Input ? "input" : "character"; }

namespace {

// The characterized motion on the input's skeleton (onInputRig, before the floor).
Motion placeOnInputRig(const Motion& out, const ModelBundle& model, const ModelInput& in, const InputRigOptions& o) {
  const Motion& src = in.clip.motion;
  const int frames = std::min(out.frames, src.frames);
  if (!in.retargeted) {
    // The profile's joints back in place (their world rotations), the others carried.
    const SkeletonMap& map = in.profile_map;
    const int S = src.joints(), K = out.joints();
    if (K != int(map.source_index.size())) fail("onInputRig: the characterized motion has " + std::to_string(K) + " joints, the profile " + std::to_string(map.source_index.size()));
    Motion r;
    r.skeleton = src.skeleton;
    r.frame_time = out.frame_time;
    std::vector<int> net_of(size_t(S), -1);
    for (int k = 0; k < K; ++k) net_of[size_t(map.source_index[size_t(k)])] = k;
    double root_scale = 1;
    if (!o.keep_proportions) {
      // Each network joint's offset scaled as the character's is against the training skeleton's;
      // the joints the profile drops (the fingers, a root above the hips) keep theirs.
      for (int j = 0; j < S; ++j) {
        const int k = net_of[size_t(j)];
        const double lm = k > 0 ? length(model.skeleton.offsets[k]) : 0;
        if (lm > 1e-9) r.skeleton.offsets[j] = r.skeleton.offsets[j] * (length(out.skeleton.offsets[k]) / lm);
      }
    } else {
      const double lo = legLength(out.skeleton, map), li = legLength(map.skeleton, map);
      if (lo > 1e-9) root_scale = li / lo;
    }
    r.resize(frames);
    std::vector<Vec3> op, p(static_cast<size_t>(S));
    std::vector<Quat> oq, g(static_cast<size_t>(S));
    for (int f = 0; f < frames; ++f) {
      forwardKinematics(out, f, op, oq);
      for (int j = 0; j < S; ++j) {
        const int parent = src.skeleton.parents[j], k = net_of[size_t(j)];
        const Quat gp = parent < 0 ? Quat() : g[size_t(parent)];
        const Vec3 pp = parent < 0 ? Vec3{0, 0, 0} : p[size_t(parent)];
        g[size_t(j)] = k >= 0 ? oq[size_t(k)] : gp * src.rotation(f, j);
        r.rotation(f, j) = normalize(gp.inverse() * g[size_t(j)]);
        if (k == 0) r.position(f, j) = gp.inverse().rotate(op[0] * root_scale - pp);
        else r.position(f, j) = k > 0 ? r.skeleton.offsets[j] : src.position(f, j);
        p[size_t(j)] = pp + gp.rotate(r.position(f, j));
      }
    }
    return r;
  }
  // Any humanoid: the character's skeleton retargeted onto the input's, scaled to its proportions.
  const HumanoidRig character = modelRig(model, out.skeleton);
  HumanoidRig rig = in.rig;
  if (!o.keep_proportions) {
    const HumanoidRig trained = modelRig(model, model.skeleton);
    const auto scale = proportionScales(rig.skeleton, rig.map, model.skeleton, out.skeleton, trained.map);
    for (int j = 0; j < rig.skeleton.size(); ++j) rig.skeleton.offsets[j] = rig.skeleton.offsets[j] * scale[size_t(j)];
  }
  Motion carry = src;
  carry.skeleton = rig.skeleton;
  Motion head = out;
  head.frames = frames;
  head.rotations.resize(size_t(frames) * out.joints());
  head.positions.resize(size_t(frames) * out.joints());
  return Retarget(character, rig).apply(head, &carry);
}

// The global speed (m/s) of joints toes[0] and toes[1] of `m`, per frame: the path over the last
// `span` seconds (at least a frame; the characterizer's source toe speed over a model frame),
// over what there is before that (frame 0 takes frame 1's).
std::vector<std::array<double, 2>> toeSpeeds(const Motion& m, const int toes[2], double span) {
  std::vector<std::array<double, 2>> v(size_t(m.frames), {0.0, 0.0});
  if (m.frames < 2) return v;
  const int k = std::min(std::max(1, int(std::lround(span * m.fps()))), m.frames - 1);
  std::vector<std::array<Vec3, 2>> at(size_t(m.frames));
  std::vector<Vec3> p;
  std::vector<Quat> q;
  for (int f = 0; f < m.frames; ++f) {
    forwardKinematics(m, f, p, q);
    at[size_t(f)] = {p[size_t(toes[0])], p[size_t(toes[1])]};
  }
  for (int f = 1; f < m.frames; ++f) {
    const int back = std::min(f, k);
    for (size_t s = 0; s < 2; ++s) v[size_t(f)][s] = length(at[size_t(f)][s] - at[size_t(f - back)][s]) * m.fps() / double(back);
  }
  v[0] = v[1];
  return v;
}

// Foot IK on the input's rig (InputRigOptions::foot_ik), frame by frame as the characterizer
// runs it; `source_toes`: the speeds of the source's toes (the input on the model's joints, frame
// for frame), its contacts below `contact_speed` m/s (the characterizer's, core/features.h).
void lockFeetOnRig(Motion& r, const HumanoidMap& map, const Vec3& up, const std::vector<std::array<double, 2>>& source_toes,
                   double contact_speed, const FootIkOptions& options) {
  const std::array<FootIkLeg, 2> legs = humanoidLegs(map);
  FootIkOptions fo = options;
  fo.foot_height = -1e9;  // the input's floor is where its toes are (onInputRig), not at 0
  FootIk ik(r.skeleton.parents, legs, fo, r.fps(), up);
  const int J = r.joints();
  std::vector<Quat> rot(static_cast<size_t>(J));
  std::vector<Vec3> pos(static_cast<size_t>(J));
  for (int f = 0; f < r.frames; ++f) {
    for (int j = 0; j < J; ++j) {
      rot[size_t(j)] = r.rotation(f, j);
      pos[size_t(j)] = r.position(f, j);
    }
    const auto& v = source_toes[std::min(size_t(f), source_toes.size() - 1)];
    const bool c[2] = {v[0] < contact_speed, v[1] < contact_speed};
    ik.apply(rot, pos, c);
    for (int j = 0; j < J; ++j) r.rotation(f, j) = rot[size_t(j)];
  }
}

// InputRigOptions::planted_root: joint 0 moved so that the planted foot of the rig's own legs
// stays, each frame's step where no foot is down the placed motion's own; only where the source
// stands on a foot (`source_toes`: its toes' speeds, frame for frame).
void carryOnPlantedFeet(Motion& r, const HumanoidMap& map, const Vec3& up, const std::vector<std::array<double, 2>>& source_toes,
                        PlantedRootOptions po) {
  const std::array<int, 2> toes = toesOrFeet(map);
  if (toes[0] < 0 || toes[1] < 0 || r.frames < 2) return;
  po.floor = floorHeight(r, toes[0], toes[1], up);
  PlantedRoot root(po, r.fps(), up);
  std::vector<Vec3> p;
  std::vector<Quat> q;
  Vec3 at = r.position(0, 0), last = at;
  for (int f = 0; f < r.frames; ++f) {
    const Vec3 placed = r.position(f, 0);
    forwardKinematics(r, f, p, q);
    const Vec3 rel[2] = {p[size_t(toes[0])] - placed, p[size_t(toes[1])] - placed};
    const auto& v = source_toes[std::min(size_t(f), source_toes.size() - 1)];
    const Vec3 step = root.step(rel, at, f == 0 ? Vec3{} : placed - last, std::min(v[0], v[1]));
    if (f > 0) at = at + step;
    last = placed;
    r.position(f, 0) = at;
  }
}

}  // namespace

Motion onInputRig(const Motion& out, const ModelBundle& model, const ModelInput& in, const InputRigOptions& o) {
  Motion r = placeOnInputRig(out, model, in, o);
  // The feet on the input's floor.
  HumanoidRig rig = in.rig;
  if (!in.retargeted) {
    rig.skeleton = in.clip.motion.skeleton;
    rig.map = mapHumanoid(rig.skeleton, in.clip.path, {}, &in.clip.motion);
    if (!restStands(rig.skeleton, rig.map)) rig.standing = meanPose(in.clip.motion);
  }
  const Vec3 up = rigUp(rig);
  if (in.retargeted && (o.planted_root || o.foot_ik) && in.net.frames > 0) {
    const SkeletonMap net_map = model.skeletonMap();
    const int net_toes[2] = {net_map.left_toe, net_map.right_toe};
    const auto source_toes = toeSpeeds(in.net, net_toes, 1.0 / model.features.fps);  // whether the source stands on each foot
    if (o.planted_root) carryOnPlantedFeet(r, rig.map, up, source_toes, o.planted);
    if (o.foot_ik) lockFeetOnRig(r, rig.map, up, source_toes, model.features.contact_speed, o.foot);
  }
  shiftRoots(r, up * (floorHeight(in.clip.motion, rig.map, up) - floorHeight(r, rig.map, up)));
  return r;
}

}  // namespace mocha
