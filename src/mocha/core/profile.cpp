#include "mocha/core/profile.h"

#include <algorithm>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <set>

#include "mocha/core/error.h"
#include "mocha/core/file.h"

namespace mocha {

const std::vector<std::pair<std::string, std::string>>& builtinProfileFiles();  // generated

using json = nlohmann::json;

namespace {
const char* kPartNames[kBodyParts] = {"spine", "neck", "left_arm", "right_arm", "left_leg", "right_leg"};

std::string getString(const json& j, const char* key, const std::string& src, bool required) {
  auto it = j.find(key);
  if (it == j.end()) {
    if (required) fail(src + ": missing field '" + key + "'");
    return "";
  }
  if (!it->is_string()) fail(src + ": field '" + key + "' must be a string");
  return it->get<std::string>();
}
}  // namespace

const char* bodyPartName(BodyPart p) { return kPartNames[int(p)]; }

bool globMatch(const std::string& pattern, const std::string& text) {
  // Iterative '*' matcher.
  size_t p = 0, t = 0, star = std::string::npos, mark = 0;
  while (t < text.size()) {
    if (p < pattern.size() && pattern[p] == text[t]) { ++p; ++t; }
    else if (p < pattern.size() && pattern[p] == '*') { star = p++; mark = t; }
    else if (star != std::string::npos) { p = star + 1; t = ++mark; }
    else return false;
  }
  while (p < pattern.size() && pattern[p] == '*') ++p;
  return p == pattern.size();
}

SkeletonProfile SkeletonProfile::fromJson(const std::string& text, const std::string& src) {
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {  // parse_error, and out_of_range for numbers too large for a double
    fail(src + ": not valid JSON (" + e.what() + ")");
  }
  if (!j.is_object()) fail(src + ": a profile must be a JSON object");
  if (getString(j, "format", src, true) != "mocha-skeleton-profile")
    fail(src + ": field 'format' must be \"mocha-skeleton-profile\"");
  if (!j.contains("version") || !j["version"].is_number_integer()) fail(src + ": missing integer field 'version'");
  if (j["version"].get<int>() != 1) fail(src + ": profile version " + j["version"].dump() + " is not supported (this mocha reads version 1)");
  SkeletonProfile p;
  p.name = getString(j, "name", src, true);
  p.description = getString(j, "description", src, false);
  p.units = getString(j, "units", src, false);
  if (!j.contains("parts") || !j["parts"].is_array()) fail(src + ": missing array field 'parts'");
  std::set<int> seen_parts;
  std::set<std::string> seen_joints;
  for (const auto& part : j["parts"]) {
    if (!part.is_object()) fail(src + ": each entry of 'parts' must be an object");
    std::string pn = getString(part, "part", src, true);
    int idx = -1;
    for (int i = 0; i < kBodyParts; ++i)
      if (pn == kPartNames[i]) idx = i;
    if (idx < 0) fail(src + ": parts: unknown part '" + pn + "' (expected spine, neck, left_arm, right_arm, left_leg, right_leg)");
    if (!seen_parts.insert(idx).second) fail(src + ": parts: part '" + pn + "' listed twice");
    if (!part.contains("joints") || !part["joints"].is_array() || part["joints"].empty())
      fail(src + ": parts: part '" + pn + "' needs a non-empty 'joints' array");
    Part P{BodyPart(idx), {}};
    for (const auto& jn : part["joints"]) {
      if (!jn.is_string()) fail(src + ": parts: joints of '" + pn + "' must be strings");
      std::string n = jn.get<std::string>();
      if (!seen_joints.insert(n).second) fail(src + ": parts: joint '" + n + "' belongs to two parts");
      P.joints.push_back(n);
    }
    p.parts.push_back(std::move(P));
  }
  if (p.parts.size() != kBodyParts) fail(src + ": parts: all six body parts are required (spine, neck, left_arm, right_arm, left_leg, right_leg)");
  if (!j.contains("roles") || !j["roles"].is_object()) fail(src + ": missing object field 'roles'");
  const json& r = j["roles"];
  struct RoleField { const char* key; std::string* dst; };
  RoleField roles[] = {{"left_hip", &p.left_hip},   {"right_hip", &p.right_hip},   {"left_shoulder", &p.left_shoulder},
                       {"right_shoulder", &p.right_shoulder}, {"chest", &p.chest},  {"left_foot", &p.left_foot},
                       {"right_foot", &p.right_foot}, {"left_toe", &p.left_toe},   {"right_toe", &p.right_toe}};
  for (auto& rf : roles) {
    *rf.dst = getString(r, rf.key, src + ": roles", true);
    if (!seen_joints.count(*rf.dst)) fail(src + ": roles: '" + rf.key + "' names joint '" + *rf.dst + "', which is in no part");
  }
  for (auto it = r.begin(); it != r.end(); ++it) {
    bool known = false;
    for (auto& rf : roles) known |= it.key() == rf.key;
    if (!known) fail(src + ": roles: unknown role '" + it.key() + "'");
  }
  if (j.contains("mirror")) {
    if (!j["mirror"].is_array()) fail(src + ": 'mirror' must be an array of [left, right] pairs");
    std::set<std::string> used;
    for (const auto& pr : j["mirror"]) {
      if (!pr.is_array() || pr.size() != 2 || !pr[0].is_string() || !pr[1].is_string())
        fail(src + ": mirror: each entry must be a pair of joint names");
      std::string a = pr[0], b = pr[1];
      for (const auto& n : {a, b}) {
        if (!seen_joints.count(n)) fail(src + ": mirror: joint '" + n + "' is in no part");
        if (!used.insert(n).second) fail(src + ": mirror: joint '" + n + "' appears in two pairs");
      }
      p.mirror.emplace_back(a, b);
    }
  }
  if (j.contains("ignore")) {
    if (!j["ignore"].is_array()) fail(src + ": 'ignore' must be an array of joint names or patterns");
    for (const auto& g : j["ignore"]) {
      if (!g.is_string()) fail(src + ": ignore: entries must be strings");
      p.ignore.push_back(g.get<std::string>());
    }
  }
  return p;
}

SkeletonProfile SkeletonProfile::load(const std::string& path) { return fromJson(readFile(path), path); }

std::string SkeletonProfile::toJson() const {
  json j;
  j["format"] = "mocha-skeleton-profile";
  j["version"] = 1;
  j["name"] = name;
  if (!description.empty()) j["description"] = description;
  if (!units.empty()) j["units"] = units;
  j["parts"] = json::array();
  for (const auto& P : parts) j["parts"].push_back({{"part", bodyPartName(P.part)}, {"joints", P.joints}});
  j["roles"] = {{"left_hip", left_hip},     {"right_hip", right_hip},   {"left_shoulder", left_shoulder},
                {"right_shoulder", right_shoulder}, {"chest", chest},   {"left_foot", left_foot},
                {"right_foot", right_foot}, {"left_toe", left_toe},     {"right_toe", right_toe}};
  j["mirror"] = json::array();
  for (const auto& [a, b] : mirror) j["mirror"].push_back({a, b});
  j["ignore"] = ignore;
  return j.dump(2);
}

const std::string& SkeletonProfile::rootJoint() const {
  for (const auto& P : parts)
    if (P.part == BodyPart::Spine) return P.joints.front();
  return parts.at(0).joints.at(0);  // unreachable for validated profiles
}

std::vector<std::string> SkeletonProfile::namedJoints() const {
  std::vector<std::string> all;
  for (const auto& P : parts) all.insert(all.end(), P.joints.begin(), P.joints.end());
  return all;
}

const std::vector<SkeletonProfile>& builtinProfiles() {
  static const std::vector<SkeletonProfile> profiles = [] {
    std::vector<SkeletonProfile> v;
    for (const auto& [file, text] : builtinProfileFiles()) v.push_back(SkeletonProfile::fromJson(text, "built-in profile " + file));
    // Stable order: by name.
    std::sort(v.begin(), v.end(), [](const auto& a, const auto& b) { return a.name < b.name; });
    return v;
  }();
  return profiles;
}

SkeletonProfile findProfile(const std::string& name_or_path) {
  for (const auto& p : builtinProfiles())
    if (p.name == name_or_path) return p;
  std::error_code ec;
  if (std::filesystem::is_regular_file(name_or_path, ec)) return SkeletonProfile::load(name_or_path);
  std::string names;
  for (const auto& p : builtinProfiles()) names += (names.empty() ? "" : ", ") + p.name;
  fail("unknown skeleton profile '" + name_or_path + "' (built-in: " + names + "; or give a path to a profile JSON file)");
}

std::vector<char> SkeletonMap::legJoints() const {
  std::vector<char> legs(size_t(joints()), 0);
  for (int toe : {left_toe, right_toe})
    for (int j = toe, k = 0; j > 0 && k < 4; j = skeleton.parents[size_t(j)], ++k) legs[size_t(j)] = 1;
  return legs;
}

std::vector<std::vector<int>> SkeletonMap::partJoints() const {
  std::vector<std::vector<int>> v(kBodyParts);
  for (int j = 0; j < joints(); ++j) v[part_of[j]].push_back(j);
  return v;
}

std::string ProfileMatch::describe() const {
  if (ok) return "fits";
  std::string s;
  auto list = [](const std::vector<std::string>& v) {
    std::string r;
    for (size_t i = 0; i < v.size(); ++i) r += (i ? ", " : "") + v[i];
    return r;
  };
  if (!missing.empty()) s += "missing joints: " + list(missing);
  if (!unmapped.empty()) s += std::string(s.empty() ? "" : "; ") + "joints with no role (not in a part or 'ignore'): " + list(unmapped);
  if (!problem.empty()) s += std::string(s.empty() ? "" : "; ") + problem;
  return s;
}

ProfileMatch matchProfile(const SkeletonProfile& profile, const Skeleton& bvh, SkeletonMap* out) {
  ProfileMatch m;
  std::map<std::string, int> part_of_name;
  for (int pi = 0; pi < int(profile.parts.size()); ++pi)
    for (const auto& n : profile.parts[pi].joints) part_of_name[n] = pi;
  for (const auto& [n, pi] : part_of_name)
    if (bvh.find(n) < 0) m.missing.push_back(n);
  std::vector<int> kept;
  for (int j = 0; j < bvh.size(); ++j) {
    const std::string& n = bvh.names[j];
    if (part_of_name.count(n)) { kept.push_back(j); continue; }
    bool ignored = false;
    for (const auto& g : profile.ignore) ignored |= globMatch(g, n);
    if (!ignored) m.unmapped.push_back(n);
  }
  if (!m.missing.empty() || !m.unmapped.empty()) return m;
  // Hierarchy: nearest kept ancestor; exactly one kept joint without one (the root).
  std::vector<int> new_index(size_t(bvh.size()), -1);
  for (int k = 0; k < int(kept.size()); ++k) new_index[kept[k]] = k;
  SkeletonMap map;
  map.profile = profile;
  map.source_index = kept;
  int roots = 0;
  for (int k = 0; k < int(kept.size()); ++k) {
    int a = bvh.parents[kept[k]];
    while (a >= 0 && new_index[a] < 0) a = bvh.parents[a];
    int parent = a >= 0 ? new_index[a] : -1;
    if (parent < 0) ++roots;
    map.skeleton.addJoint(bvh.names[kept[k]], parent, {});
    map.part_of.push_back(part_of_name[bvh.names[kept[k]]]);
  }
  if (roots != 1 || map.skeleton.names[0] != profile.rootJoint()) {
    m.problem = "the first joint of the spine part ('" + profile.rootJoint() + "') must be the only kept joint without a kept ancestor";
    return m;
  }
  // Rest offsets: from the rest pose (all rotations identity) of the full skeleton.
  std::vector<Vec3> rest(size_t(bvh.size()));
  for (int j = 0; j < bvh.size(); ++j) rest[j] = bvh.parents[j] < 0 ? Vec3{} : rest[bvh.parents[j]] + bvh.offsets[j];
  for (int k = 0; k < int(kept.size()); ++k) {
    int p = map.skeleton.parents[k];
    map.skeleton.offsets[k] = p < 0 ? bvh.offsets[kept[k]] : rest[kept[k]] - rest[kept[p]];
    // An End Site is kept only for leaves of the network skeleton that had one.
    map.skeleton.has_end_site[k] = bvh.has_end_site[kept[k]];
    map.skeleton.end_sites[k] = bvh.end_sites[kept[k]];
  }
  auto idx = [&](const std::string& n) { return new_index[bvh.find(n)]; };
  map.mirror_of.resize(kept.size());
  for (int k = 0; k < int(kept.size()); ++k) map.mirror_of[k] = k;
  for (const auto& [a, b] : profile.mirror) {
    map.mirror_of[idx(a)] = idx(b);
    map.mirror_of[idx(b)] = idx(a);
  }
  map.left_hip = idx(profile.left_hip);
  map.right_hip = idx(profile.right_hip);
  map.left_shoulder = idx(profile.left_shoulder);
  map.right_shoulder = idx(profile.right_shoulder);
  map.chest = idx(profile.chest);
  map.left_foot = idx(profile.left_foot);
  map.right_foot = idx(profile.right_foot);
  map.left_toe = idx(profile.left_toe);
  map.right_toe = idx(profile.right_toe);
  m.ok = true;
  if (out) *out = std::move(map);
  return m;
}

SkeletonMap mapSkeleton(const SkeletonProfile& profile, const Skeleton& bvh, const std::string& source) {
  SkeletonMap map;
  ProfileMatch m = matchProfile(profile, bvh, &map);
  if (!m.ok) fail(source + ": skeleton does not fit profile '" + profile.name + "': " + m.describe());
  return map;
}

int detectProfile(const Skeleton& bvh, SkeletonMap* out, std::vector<ProfileMatch>* all) {
  int found = -1;
  const auto& profiles = builtinProfiles();
  for (int i = 0; i < int(profiles.size()); ++i) {
    ProfileMatch m = matchProfile(profiles[i], bvh, found < 0 ? out : nullptr);
    if (m.ok && found < 0) found = i;
    if (all) all->push_back(m);
  }
  return found;
}

Skeleton sketchSkeleton(const SkeletonProfile& profile) {
  Skeleton sk;
  const std::string& root = profile.rootJoint();
  sk.addJoint(root, -1, {0, 1, 0});
  for (const auto& part : profile.parts) {
    int parent = 0;
    for (const auto& name : part.joints) {
      if (name == root) continue;
      sk.addJoint(name, parent, {0, 0.1, 0});
      parent = sk.size() - 1;
    }
  }
  return sk;
}

Motion extractMotion(const Motion& src, const SkeletonMap& map) {
  Motion m;
  m.skeleton = map.skeleton;
  m.frame_time = src.frame_time;
  m.resize(src.frames);
  std::vector<Vec3> gp;
  std::vector<Quat> gr;
  const int K = map.joints();
  for (int f = 0; f < src.frames; ++f) {
    forwardKinematics(src, f, gp, gr);
    for (int k = 0; k < K; ++k) {
      const int s = map.source_index[k];
      const int p = map.skeleton.parents[k];
      if (p < 0) {
        m.position(f, k) = gp[s];
        m.rotation(f, k) = gr[s];
      } else {
        const int ps = map.source_index[p];
        Quat inv = gr[ps].conjugate();
        m.position(f, k) = inv.rotate(gp[s] - gp[ps]);
        m.rotation(f, k) = normalize(inv * gr[s]);
      }
    }
  }
  return m;
}

}  // namespace mocha
