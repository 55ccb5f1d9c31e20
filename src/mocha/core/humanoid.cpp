#include "mocha/core/humanoid.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <set>
#include <sstream>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/core/json.h"

namespace mocha {

namespace {

using R = HumanoidRole;

const char* const kRoleNames[kHumanoidRoles] = {
    "hips", "spine", "chest", "neck", "head",
    "left_shoulder", "left_upper_arm", "left_lower_arm", "left_hand",
    "right_shoulder", "right_upper_arm", "right_lower_arm", "right_hand",
    "left_upper_leg", "left_lower_leg", "left_foot", "left_toes",
    "right_upper_leg", "right_lower_leg", "right_foot", "right_toes",
};

int idx(R r) { return int(r); }

// A left-side role, or its right-side twin.
R sided(R left_role, bool left) { return left ? left_role : mirrorRole(left_role); }

// ---- names ---------------------------------------------------------------------------------

enum class Side { None, Left, Right };

// What a joint's name says it is, scheme-independently.
enum class Kind {
  Other, Hips, SpineLike, Neck, Head, Shoulder, UpperArm, LowerArm, Hand, UpperLeg, HipJoint, LowerLeg, Foot, Toes,
  Excluded,  // twist bones, end markers, fingers, eyes, IK and helper bones: never a role
};

struct NameInfo {
  Kind kind = Kind::Other;
  Side side = Side::None;
};

// The words of a joint name: the namespace ("mixamorig:", "Armature|") dropped, split at
// separators, camel-case humps and digit runs, lower-cased. "LHipJoint" -> l hip joint,
// "DEF-upper_arm.L.001" -> def upper arm l 001, "RightUpLeg" -> right up leg.
std::vector<std::string> words(const std::string& name_in) {
  std::string name = name_in;
  const size_t ns = name.find_last_of(":|");
  if (ns != std::string::npos) name = name.substr(ns + 1);
  std::vector<std::string> out;
  std::string cur;
  auto flush = [&] {
    if (!cur.empty()) out.push_back(cur);
    cur.clear();
  };
  for (size_t i = 0; i < name.size(); ++i) {
    const char c = name[i];
    if (!std::isalnum(static_cast<unsigned char>(c))) {
      flush();
      continue;
    }
    if (!cur.empty()) {
      const char p = name[i - 1];
      const bool up = std::isupper(static_cast<unsigned char>(c)), pup = std::isupper(static_cast<unsigned char>(p));
      const bool dig = std::isdigit(static_cast<unsigned char>(c)), pdig = std::isdigit(static_cast<unsigned char>(p));
      const bool next_lower = i + 1 < name.size() && std::islower(static_cast<unsigned char>(name[i + 1]));
      if ((up && !pup && !pdig) || (up && pup && next_lower) || dig != pdig) flush();
    }
    cur.push_back(char(std::tolower(static_cast<unsigned char>(c))));
  }
  flush();
  return out;
}

bool has(const std::vector<std::string>& w, const char* word) { return std::find(w.begin(), w.end(), word) != w.end(); }

NameInfo classify(const std::string& name) {
  NameInfo info;
  std::vector<std::string> w = words(name);
  // Xsens MVN's vertebrae (L5, L3, T12, T8) are spine segments, not a side.
  {
    std::string base = name.substr(name.find_last_of(":|") == std::string::npos ? 0 : name.find_last_of(":|") + 1);
    if (base.size() >= 2 && (base[0] == 'L' || base[0] == 'T') &&
        std::all_of(base.begin() + 1, base.end(), [](char c) { return std::isdigit(static_cast<unsigned char>(c)); })) {
      info.kind = Kind::SpineLike;
      return info;
    }
  }
  // The side, and the words that are only noise (scheme prefixes, "joint", "bone").
  std::vector<std::string> rest;
  bool numbered = false;
  for (const auto& x : w) {
    if (x == "l" || x == "left" || x == "lft") info.side = Side::Left;
    else if (x == "r" || x == "right" || x == "rt" || x == "rgt") info.side = Side::Right;
    else if (x == "def" || x == "org" || x == "mixamorig" || x == "bip" || x == "joint" || x == "jnt" || x == "bone" ||
             x == "sk" || x == "b" || x == "j" || x == "cc")
      continue;
    else if (std::isdigit(static_cast<unsigned char>(x[0]))) numbered = true, rest.push_back(x);
    else rest.push_back(x);
  }
  auto any = [&](std::initializer_list<const char*> ws) {
    for (const char* x : ws)
      if (has(rest, x)) return true;
    return false;
  };
  if (any({"twist", "roll", "end", "top", "site", "nub", "ik", "pole", "target", "ctrl", "helper", "eye", "jaw", "tongue",
           "thumb", "index", "middle", "ring", "pinky", "little", "finger", "fingers", "carpal", "metacarpal", "breast",
           "hair", "prop", "weapon", "ear", "tail", "mch"}))
    info.kind = Kind::Excluded;
  else if (any({"hips", "pelvis", "hip"}) && info.side == Side::None)
    info.kind = Kind::Hips;
  else if (has(rest, "hip"))  // CMU's LHipJoint: the short bone from the hips to the hip joint
    info.kind = Kind::HipJoint;
  else if (any({"hips", "pelvis"}))  // Rigify's DEF-pelvis.L: a helper beside the thigh
    info.kind = Kind::Excluded;
  else if (any({"head"}))
    info.kind = Kind::Head;
  else if (any({"neck"}))
    info.kind = Kind::Neck;
  else if (any({"clavicle", "collar", "shoulder"}))
    info.kind = Kind::Shoulder;
  else if (any({"forearm", "elbow"}) || (has(rest, "fore") && has(rest, "arm")) || (any({"lower", "low"}) && any({"arm", "arms"})) ||
           has(rest, "lowerarm"))
    info.kind = Kind::LowerArm;
  else if (any({"upperarm"}) || (has(rest, "arm") && info.side != Side::None))
    info.kind = Kind::UpperArm;
  else if (any({"hand", "wrist"}))
    info.kind = Kind::Hand;
  else if (any({"thigh", "upleg", "upperleg", "femur"}) || ((any({"up", "upper"})) && has(rest, "leg")))
    info.kind = Kind::UpperLeg;
  else if (any({"shin", "calf", "knee", "lowerleg", "crus", "tibia"}) || (has(rest, "leg") && info.side != Side::None))
    info.kind = Kind::LowerLeg;
  else if (any({"foot", "ankle", "heel"}))
    info.kind = Kind::Foot;
  else if (any({"toe", "toes", "ball", "toebase"}))
    info.kind = Kind::Toes;
  else if (any({"spine", "chest", "back", "torso", "abdomen", "waist", "belly", "lowerback", "upperchest"}))
    info.kind = Kind::SpineLike;
  // Rigify's DEF-spine (no number) is its hips.
  if (info.kind == Kind::SpineLike && has(w, "def") && rest.size() == 1 && rest[0] == "spine" && !numbered) info.kind = Kind::Hips;
  return info;
}

// ---- the skeleton's shape ------------------------------------------------------------------

struct Shape {
  const Skeleton& s;
  std::vector<std::vector<int>> children;
  std::vector<Vec3> pos;  // rest pose, global
  std::vector<int> depth, size;  // depth from the root; joints in the subtree (itself included)

  explicit Shape(const Skeleton& sk) : s(sk), children(sk.children()), pos(restPositions(sk)), depth(size_t(sk.size()), 0),
                                       size(size_t(sk.size()), 1) {
    for (int j = 0; j < s.size(); ++j) depth[j] = s.parents[j] < 0 ? 0 : depth[s.parents[j]] + 1;
    for (int j = s.size() - 1; j > 0; --j)
      if (s.parents[j] >= 0) size[s.parents[j]] += size[j];
  }
  bool ancestor(int a, int j) const {  // a is j or above it
    for (; j >= 0; j = s.parents[j])
      if (j == a) return true;
    return false;
  }
  int lca(int a, int b) const {
    while (a != b) {
      if (depth[a] >= depth[b]) a = s.parents[a];
      else b = s.parents[b];
      if (a < 0 || b < 0) return -1;
    }
    return a;
  }
  // The child of `a` on the way down to `j` (a strictly above j).
  int childToward(int a, int j) const {
    while (j >= 0 && s.parents[j] != a) j = s.parents[j];
    return j;
  }
  // Children whose subtrees hold at least `min` joints.
  std::vector<int> branches(int j, int min) const {
    std::vector<int> b;
    for (int c : children[j])
      if (size[c] >= min) b.push_back(c);
    return b;
  }
  // From j down through the largest subtree at each step to a leaf.
  std::vector<int> mainChain(int j) const {
    std::vector<int> c{j};
    while (!children[j].empty()) {
      j = *std::max_element(children[j].begin(), children[j].end(), [&](int a, int b) { return size[a] < size[b]; });
      c.push_back(j);
    }
    return c;
  }
};

// ---- finding the roles ---------------------------------------------------------------------

class Finder {
 public:
  Finder(const Skeleton& s, const std::string& source, const Motion* motion) : shape_(s), source_(source), motion_(motion) {
    for (int j = 0; j < s.size(); ++j) info_.push_back(classify(s.names[j]));
  }

  HumanoidMap run(const HumanoidMapOptions& o) {
    applyOverrides(o);
    byName();
    byTopology();
    check();
    return m_;
  }

 private:
  const Skeleton& sk() const { return shape_.s; }
  int& at(R r) { return m_.joint[size_t(idx(r))]; }
  int get(R r) const { return m_.joint[size_t(idx(r))]; }
  bool fixed(R r) const { return fixed_.count(idx(r)) > 0; }
  bool used(int j) const { return std::find(m_.joint.begin(), m_.joint.end(), j) != m_.joint.end(); }
  void set(R r, int j, HumanoidMap::How how) {
    if (fixed(r) || get(r) >= 0 || j < 0 || used(j)) return;
    at(r) = j;
    m_.how[size_t(idx(r))] = how;
  }
  [[noreturn]] void refuse(const std::string& why) const { fail(source_ + ": not a humanoid skeleton I can map: " + why); }

  void applyOverrides(const HumanoidMapOptions& o) {
    for (const auto& [role_name, joint] : o.overrides) {
      HumanoidRole r;
      if (!humanoidRoleFromName(role_name, r)) fail(o.overrides_source + ": '" + role_name + "' is not a humanoid role");
      fixed_.insert(idx(r));
      if (joint.empty()) {
        if (!humanoidRoleOptional(r)) fail(o.overrides_source + ": role '" + role_name + "' is needed and cannot be marked absent");
        continue;
      }
      const int j = sk().find(joint);
      if (j < 0) fail(o.overrides_source + ": role '" + role_name + "': no joint '" + joint + "' in " + source_);
      at(r) = j;
      m_.how[size_t(idx(r))] = HumanoidMap::How::File;
    }
  }

  // The joints of one kind and side, highest in the hierarchy first.
  std::vector<int> named(Kind k, Side side) const {
    std::vector<int> v;
    for (int j = 0; j < sk().size(); ++j)
      if (info_[j].kind == k && info_[j].side == side) v.push_back(j);
    std::stable_sort(v.begin(), v.end(), [&](int a, int b) { return shape_.depth[a] < shape_.depth[b]; });
    return v;
  }
  int firstNamed(Kind k, Side side) const {
    auto v = named(k, side);
    return v.empty() ? -1 : v.front();
  }

  void byName() {
    using H = HumanoidMap::How;
    for (Side side : {Side::Left, Side::Right}) {
      const bool L = side == Side::Left;
      set(sided(R::LeftHand, L), firstNamed(Kind::Hand, side), H::Name);
      set(sided(R::LeftLowerArm, L), firstNamed(Kind::LowerArm, side), H::Name);
      set(sided(R::LeftUpperArm, L), firstNamed(Kind::UpperArm, side), H::Name);
      set(sided(R::LeftShoulder, L), firstNamed(Kind::Shoulder, side), H::Name);
      set(sided(R::LeftFoot, L), firstNamed(Kind::Foot, side), H::Name);
      set(sided(R::LeftLowerLeg, L), firstNamed(Kind::LowerLeg, side), H::Name);
      int up = firstNamed(Kind::UpperLeg, side);
      if (up < 0) up = firstNamed(Kind::HipJoint, side);
      set(sided(R::LeftUpperLeg, L), up, H::Name);
      // The toes below this side's foot.
      const int foot = get(sided(R::LeftFoot, L));
      for (int t : named(Kind::Toes, side))
        if (foot < 0 || shape_.ancestor(foot, t)) {
          set(sided(R::LeftToes, L), t, H::Name);
          break;
        }
    }
    set(R::Head, firstNamed(Kind::Head, Side::None), H::Name);
    set(R::Neck, firstNamed(Kind::Neck, Side::None), H::Name);
    set(R::Hips, firstNamed(Kind::Hips, Side::None), H::Name);
    dropInconsistentChains();
  }

  // A name-found limb role that is not below its chain's previous role (a joint named "LeftArm"
  // that is a leg's, say) is dropped for the topology to find.
  void dropInconsistentChains() {
    const std::vector<std::vector<R>> chains = {
        {R::LeftShoulder, R::LeftUpperArm, R::LeftLowerArm, R::LeftHand},
        {R::RightShoulder, R::RightUpperArm, R::RightLowerArm, R::RightHand},
        {R::LeftUpperLeg, R::LeftLowerLeg, R::LeftFoot, R::LeftToes},
        {R::RightUpperLeg, R::RightLowerLeg, R::RightFoot, R::RightToes},
        {R::Neck, R::Head},
    };
    for (const auto& c : chains)
      for (size_t i = 1; i < c.size(); ++i) {
        const int below = get(c[i]);
        for (size_t k = 0; k < i && below >= 0; ++k) {
          const int above = get(c[k]);
          if (above >= 0 && !shape_.ancestor(above, below) && !fixed(c[k])) {
            at(c[k]) = -1;
            m_.how[size_t(idx(c[k]))] = HumanoidMap::How::None;
          }
        }
      }
  }

  void byTopology() {
    using H = HumanoidMap::How;
    // The chest: where the arms and the neck part. From the names when both hands and the head
    // are known, else the first joint below the root with three branches of which one (the
    // spine and legs' side) is not below it.
    const int lh = handOrArm(true), rh = handOrArm(false), head = get(R::Head);
    int chest = -1;
    if (lh >= 0 && rh >= 0) {
      chest = shape_.lca(lh, rh);
      if (head >= 0 && chest >= 0 && !shape_.ancestor(chest, head)) chest = shape_.lca(chest, head);
    }
    int hips = get(R::Hips);
    const int lf = footOrLeg(true), rf = footOrLeg(false);
    if (lf >= 0 && rf >= 0) {
      const int legs = shape_.lca(lf, rf);
      if (legs >= 0 && (hips < 0 || !fixed(R::Hips))) hips = legs;
    }
    if (hips < 0 || chest < 0) topologyTrunk(hips, chest);
    if (hips < 0) refuse("no joint where two legs and a spine part (the hips)");
    if (chest < 0) refuse("no joint where two arms and a neck part (the chest)");
    if (!shape_.ancestor(hips, chest) || hips == chest) refuse("the chest (" + sk().names[chest] + ") is not above the hips (" + sk().names[hips] + ")");
    if (!fixed(R::Hips) && get(R::Hips) != hips) {
      at(R::Hips) = hips;
      m_.how[size_t(idx(R::Hips))] = H::Topology;
    }
    if (!fixed(R::Chest)) {
      at(R::Chest) = chest;
      m_.how[size_t(idx(R::Chest))] = info_[chest].kind == Kind::SpineLike ? H::Name : H::Topology;
    }
    hips = get(R::Hips);
    chest = get(R::Chest);
    if (get(R::Spine) < 0 && !fixed(R::Spine)) {
      const int sp = shape_.childToward(hips, chest);
      if (sp >= 0 && sp != chest) set(R::Spine, sp, info_[sp].kind == Kind::SpineLike ? H::Name : H::Topology);
    }
    // The three branches of the chest: the neck's, and the arms'.
    topologyNeck(chest);
    const Vec3 up = normalize(shape_.pos[chest] - shape_.pos[hips]);
    std::vector<int> arm_roots, leg_roots;
    for (int c : shape_.branches(chest, 3))
      if (!(get(R::Head) >= 0 && shape_.ancestor(c, get(R::Head)))) arm_roots.push_back(c);
    for (int c : shape_.branches(hips, 3))
      if (!shape_.ancestor(c, chest)) leg_roots.push_back(c);
    assignSides(arm_roots, leg_roots, up);
  }

  int handOrArm(bool left) const {
    for (R r : left ? std::vector<R>{R::LeftHand, R::LeftLowerArm, R::LeftUpperArm} : std::vector<R>{R::RightHand, R::RightLowerArm, R::RightUpperArm})
      if (get(r) >= 0) return get(r);
    return -1;
  }
  int footOrLeg(bool left) const {
    for (R r : left ? std::vector<R>{R::LeftUpperLeg, R::LeftLowerLeg, R::LeftFoot} : std::vector<R>{R::RightUpperLeg, R::RightLowerLeg, R::RightFoot})
      if (get(r) >= 0) return get(r);
    return -1;
  }

  // Hips and chest from the hierarchy alone: the hips are the highest joint with three branches
  // of 3+ joints, one of which (the spine) holds a joint with three such branches (the chest).
  void topologyTrunk(int& hips, int& chest) const {
    auto chestBelow = [&](int j) {
      for (int k = 0; k < sk().size(); ++k)
        if (k != j && shape_.ancestor(j, k) && shape_.branches(k, 2).size() >= 3) return k;  // parents come first: the highest
      return -1;
    };
    for (int j = 0; j < sk().size() && hips < 0; ++j) {
      const auto b = shape_.branches(j, 3);
      if (b.size() < 3) continue;
      for (int c : b)
        if (const int k = chestBelow(c); k >= 0) {
          hips = j;
          if (chest < 0) chest = k;
          break;
        }
    }
    if (hips >= 0 && chest < 0) chest = chestBelow(hips);
  }

  void topologyNeck(int chest) {
    using H = HumanoidMap::How;
    if (get(R::Head) < 0) {
      // The neck's branch is the one going on upwards (from the hips through the chest).
      const Vec3 up = normalize(shape_.pos[chest] - shape_.pos[get(R::Hips)]);
      int best = -1;
      double best_dot = -2;
      for (int c : shape_.children[chest]) {
        const double d = dot(normalize(shape_.pos[c] - shape_.pos[chest] + up * 1e-9), up);
        const int last = shape_.mainChain(c).back();
        const double reach = dot(normalize(shape_.pos[last] - shape_.pos[chest]), up);
        if (std::max(d, reach) > best_dot) best_dot = std::max(d, reach), best = c;
      }
      if (best < 0) refuse("nothing above the chest (" + sk().names[chest] + "): no neck and head");
      // The head: the first joint on the chain with several children (jaw, eyes), else its end.
      const auto chain = shape_.mainChain(best);
      int head = chain.back();
      for (int j : chain)
        if (shape_.children[j].size() >= 2) {
          head = j;
          break;
        }
      set(R::Head, head, H::Topology);
    }
    if (get(R::Neck) < 0 && !fixed(R::Neck)) {
      const int n = shape_.childToward(chest, get(R::Head));
      if (n >= 0 && n != get(R::Head)) set(R::Neck, n, H::Topology);
    }
  }

  // Left and right limbs: names where they said a side, else the rest pose (left = up x forward,
  // forward from the heels to the toes).
  void assignSides(const std::vector<int>& arm_roots, const std::vector<int>& leg_roots, const Vec3& up) {
    Vec3 forward{0, 0, 0};
    for (R t : {R::LeftToes, R::RightToes})
      if (get(t) >= 0) forward = forward + (shape_.pos[get(t)] - shape_.pos[sk().parents[get(t)]]);
    auto chainsOf = [&](const std::vector<int>& roots) {
      std::vector<std::vector<int>> c;
      for (int r : roots) c.push_back(shape_.mainChain(r));
      return c;
    };
    auto legChains = chainsOf(leg_roots);
    if (length(forward - up * dot(forward, up)) < 1e-6) {
      // No named toes: the last bone of each leg chain, where it is not along the leg.
      for (const auto& c : legChains)
        if (c.size() >= 4) forward = forward + (shape_.pos[c.back()] - shape_.pos[c[c.size() - 2]]);
    }
    forward = forward - up * dot(forward, up);
    const bool know_forward = length(forward) > 1e-6;
    const Vec3 left = know_forward ? normalize(cross(up, normalize(forward))) : Vec3{0, 0, 0};
    auto sideOf = [&](int root) {
      // A named side anywhere on the chain wins; else the rest pose.
      for (int j : shape_.mainChain(root))
        if (info_[j].side != Side::None) return info_[j].side;
      if (!know_forward) return Side::None;
      const Vec3 hips = shape_.pos[get(R::Hips)];
      Vec3 mean{0, 0, 0};
      const auto c = shape_.mainChain(root);
      for (int j : c) mean = mean + (shape_.pos[j] - hips);
      return dot(mean, left) > 0 ? Side::Left : Side::Right;
    };
    limbs(arm_roots, sideOf, true);
    limbs(leg_roots, sideOf, false);
  }

  template <class SideOf>
  void limbs(const std::vector<int>& roots, SideOf sideOf, bool arms) {
    using H = HumanoidMap::How;
    for (int root : roots) {
      const Side side = sideOf(root);
      if (side == Side::None) continue;
      const bool L = side == Side::Left;
      const auto chain = shape_.mainChain(root);
      if (arms) {
        const R hand = sided(R::LeftHand, L), lower = sided(R::LeftLowerArm, L),
                upper = sided(R::LeftUpperArm, L), shoulder = sided(R::LeftShoulder, L);
        if (get(hand) < 0) {
          // The hand: where the fingers part, else the chain's 4th (with a clavicle) or 3rd joint.
          int h = -1;
          for (size_t i = 2; i < chain.size() && h < 0; ++i)
            if (shape_.children[chain[i]].size() >= 2) h = chain[i];
          if (h < 0 && chain.size() >= 3) h = chain[std::min<size_t>(chain.size() - 1, 3)];
          set(hand, h, H::Topology);
        }
        middle(chain, hand, lower, upper, shoulder);
      } else {
        const R foot = sided(R::LeftFoot, L), toes = sided(R::LeftToes, L),
                lower = sided(R::LeftLowerLeg, L), upper = sided(R::LeftUpperLeg, L);
        if (get(foot) < 0 && chain.size() >= 3) {
          // Toes: a last bone across the leg (forward); the foot above them.
          const Vec3 leg = normalize(shape_.pos[chain.back()] - shape_.pos[chain.front()]);
          const Vec3 last = normalize(shape_.pos[chain.back()] - shape_.pos[chain[chain.size() - 2]]);
          const bool across = chain.size() >= 4 && std::abs(dot(leg, last)) < 0.8;
          set(foot, chain[chain.size() - (across ? 2 : 1)], H::Topology);
          if (across) set(toes, chain.back(), H::Topology);
        }
        if (get(toes) < 0 && get(foot) >= 0 && !fixed(toes)) {
          const auto below = shape_.mainChain(get(foot));
          if (below.size() >= 2) set(toes, below[1], H::Topology);
        }
        middle(chain, foot, lower, upper, R::Hips);
      }
    }
  }

  // The two joints of a limb between its root and its end (`end` known): the middle one (elbow,
  // knee) is the chain's joint nearest the midpoint between the limb's first joint and its end,
  // the upper one its parent; for an arm, the clavicle is the upper one's parent, where that is
  // still on the chain.
  void middle(const std::vector<int>& chain, R end, R lower, R upper, R shoulder) {
    using H = HumanoidMap::How;
    const int e = get(end);
    if (e < 0) return;
    auto pos = std::find(chain.begin(), chain.end(), e);
    if (pos == chain.end()) return;
    std::vector<int> above(chain.begin(), pos);  // root .. end's parent
    if (get(lower) < 0 && above.size() >= 2) {
      const Vec3 mid = (shape_.pos[above.front()] + shape_.pos[e]) * 0.5;
      int best = -1;
      double d = 1e300;
      for (size_t i = 1; i < above.size(); ++i)
        if (double di = length(shape_.pos[above[i]] - mid); di < d) d = di, best = above[i];
      set(lower, best, H::Topology);
    }
    if (get(upper) < 0 && get(lower) >= 0) {
      const int p = sk().parents[get(lower)];
      if (std::find(above.begin(), above.end(), p) != above.end()) set(upper, p, H::Topology);
    }
    if (shoulder != R::Hips && get(shoulder) < 0 && get(upper) >= 0 && !fixed(shoulder)) {
      const int p = sk().parents[get(upper)];
      if (p >= 0 && p != get(R::Chest) && std::find(above.begin(), above.end(), p) != above.end()) set(shoulder, p, H::Topology);
    }
  }

  void check() const {
    std::vector<std::string> missing;
    for (int r = 0; r < kHumanoidRoles; ++r)
      if (m_.joint[size_t(r)] < 0 && !humanoidRoleOptional(R(r))) missing.push_back(kRoleNames[r]);
    if (!missing.empty()) {
      std::string list;
      for (const auto& x : missing) list += (list.empty() ? "" : ", ") + x;
      refuse("no joint found for " + list + " (name them with --map FILE.json: {\"roles\": {\"" + missing.front() + "\": \"JointName\"}})");
    }
    // Each chain in order.
    auto below = [&](R a, R b) {
      const int ja = get(a), jb = get(b);
      if (ja < 0 || jb < 0) return;
      if (ja == jb || !shape_.ancestor(ja, jb))
        refuse(std::string(kRoleNames[idx(b)]) + " (" + sk().names[jb] + ") is not below " + kRoleNames[idx(a)] + " (" + sk().names[ja] + ")");
    };
    for (bool L : {true, false}) {
      const R sh = sided(R::LeftShoulder, L), ua = sided(R::LeftUpperArm, L),
              la = sided(R::LeftLowerArm, L), ha = sided(R::LeftHand, L);
      const R ul = sided(R::LeftUpperLeg, L), ll = sided(R::LeftLowerLeg, L),
              ft = sided(R::LeftFoot, L), to = sided(R::LeftToes, L);
      below(R::Chest, get(sh) >= 0 ? sh : ua);
      if (get(sh) >= 0) below(sh, ua);
      below(ua, la);
      below(la, ha);
      below(R::Hips, ul);
      below(ul, ll);
      below(ll, ft);
      below(ft, to);
      if (get(ul) >= 0 && shape_.ancestor(get(R::Chest), get(ul))) refuse(std::string(kRoleNames[idx(ul)]) + " hangs from the chest");
    }
    below(R::Hips, R::Chest);
    if (get(R::Spine) >= 0) below(R::Hips, R::Spine), below(R::Spine, R::Chest);
    below(R::Chest, get(R::Neck) >= 0 ? R::Neck : R::Head);
    if (get(R::Neck) >= 0) below(R::Neck, R::Head);
    // The posture: judged on the rest pose, or where that does not stand (Bandai's rest is a
    // line), on the motion's mean pose.
    std::string why = posture(shape_.pos, "the rest pose");
    if (!why.empty() && motion_ && motion_->frames > 0) why = posture(posePositions(sk(), meanPose(*motion_)), "the motion's mean pose");
    if (!why.empty()) refuse(why);
  }

  // What is wrong with a pose's global positions for a humanoid, or "": left on the body's left
  // where the toes tell forward (left = up x forward), and upright (each leg down where the spine
  // goes up).
  std::string posture(const std::vector<Vec3>& pos, const std::string& what) const {
    if (get(R::LeftToes) >= 0 && get(R::RightToes) >= 0) {
      const Vec3 up = normalize(pos[get(R::Chest)] - pos[get(R::Hips)]);
      Vec3 forward = pos[get(R::LeftToes)] - pos[get(R::LeftFoot)] + pos[get(R::RightToes)] - pos[get(R::RightFoot)];
      forward = forward - up * dot(forward, up);
      if (length(forward) > 1e-6) {
        const Vec3 left = cross(up, normalize(forward));
        for (auto [l, r] : {std::pair{R::LeftUpperLeg, R::RightUpperLeg}, std::pair{R::LeftUpperArm, R::RightUpperArm}})
          if (dot(pos[get(l)] - pos[get(r)], left) < 0)
            return std::string(kRoleNames[idx(l)]) + " (" + sk().names[get(l)] + ") is on the body's right in " + what +
                   " (forward taken from the feet to the toes): swap the sides with --map FILE.json";
      }
    }
    const Vec3 spine = pos[get(R::Head)] - pos[get(R::Hips)];
    for (R leg : {R::LeftUpperLeg, R::RightUpperLeg}) {
      const Vec3 down = pos[get(R(idx(leg) + 2))] - pos[get(leg)];
      if (length(spine) < 1e-9 || length(down) < 1e-9) continue;
      const double c = dot(normalize(spine), normalize(down));
      if (c > -0.5)
        return "in " + what + " the spine is at " + std::to_string(int(std::lround(radToDeg(std::acos(std::clamp(c, -1.0, 1.0)))))) +
               " degrees to the " + (leg == R::LeftUpperLeg ? "left" : "right") + " leg, not opposite it (a quadruped?)";
    }
    return "";
  }

  Shape shape_;
  std::string source_;
  const Motion* motion_;
  std::vector<NameInfo> info_;
  HumanoidMap m_;
  std::set<int> fixed_;
};

}  // namespace

const char* humanoidRoleName(HumanoidRole r) { return kRoleNames[idx(r)]; }

bool humanoidRoleFromName(const std::string& name, HumanoidRole& r) {
  for (int i = 0; i < kHumanoidRoles; ++i)
    if (name == kRoleNames[i]) {
      r = HumanoidRole(i);
      return true;
    }
  return false;
}

bool humanoidRoleOptional(HumanoidRole r) {
  return r == R::Spine || r == R::Neck || r == R::LeftShoulder || r == R::RightShoulder || r == R::LeftToes || r == R::RightToes;
}

HumanoidRole mirrorRole(HumanoidRole r) {
  const int i = idx(r);
  if (i >= idx(R::LeftShoulder) && i <= idx(R::LeftHand)) return R(i + 4);
  if (i >= idx(R::RightShoulder) && i <= idx(R::RightHand)) return R(i - 4);
  if (i >= idx(R::LeftUpperLeg) && i <= idx(R::LeftToes)) return R(i + 4);
  if (i >= idx(R::RightUpperLeg) && i <= idx(R::RightToes)) return R(i - 4);
  return r;
}

bool HumanoidMap::roleOf(int j, HumanoidRole& r) const {
  for (int i = 0; i < kHumanoidRoles; ++i)
    if (joint[size_t(i)] == j) {
      r = HumanoidRole(i);
      return true;
    }
  return false;
}

std::string HumanoidMap::describe(const Skeleton& s) const {
  static const char* const kHow[] = {"", "name", "hierarchy", "map file"};
  std::ostringstream out;
  for (int i = 0; i < kHumanoidRoles; ++i) {
    out << "  " << kRoleNames[i] << std::string(16 - std::string(kRoleNames[i]).size(), ' ');
    if (joint[size_t(i)] >= 0) out << s.names[size_t(joint[size_t(i)])] << " (" << kHow[int(how[size_t(i)])] << ")\n";
    else out << "-\n";
  }
  std::string carried;
  int n = 0;
  for (int j = 0; j < s.size(); ++j) {
    HumanoidRole r;
    if (!roleOf(j, r)) carried += (n++ ? ", " : "") + s.names[size_t(j)];
  }
  out << "  without a role (carried along): " << (n ? carried : "none") << "\n";
  return out.str();
}

HumanoidMapOptions HumanoidMapOptions::fromJson(const std::string& text, const std::string& source) {
  const nlohmann::json j = parseJson(text, source);
  HumanoidMapOptions o;
  o.overrides_source = source;
  readJsonFields(source, "humanoid map", [&] {
    if (!j.at("roles").is_object()) fail(source + ": bad humanoid map (\"roles\" must be an object: {\"left_hand\": \"JointName\", ...})");
    for (const auto& [role, joint] : j.at("roles").items()) {
      HumanoidRole r;
      if (!humanoidRoleFromName(role, r)) {
        std::string all;
        for (const char* n : kRoleNames) all += std::string(all.empty() ? "" : ", ") + n;
        fail(source + ": '" + role + "' is not a humanoid role (roles: " + all + ")");
      }
      o.overrides[role] = joint.is_null() ? std::string() : joint.get<std::string>();
    }
    return 0;
  });
  return o;
}

HumanoidMapOptions HumanoidMapOptions::load(const std::string& path) { return fromJson(readFile(path), path); }

HumanoidMap mapHumanoid(const Skeleton& s, const std::string& source, const HumanoidMapOptions& options, const Motion* motion) {
  if (motion && motion->joints() != s.size()) fail(source + ": the motion does not fit the skeleton being mapped");
  if (s.size() < 10) fail(source + ": not a humanoid skeleton I can map: " + std::to_string(s.size()) + " joints (a humanoid needs at least 10)");
  return Finder(s, source, motion).run(options);
}

}  // namespace mocha
