#include "mocha/core/humanoid.h"

#include <gtest/gtest.h>

#include <functional>
#include <map>
#include <string>
#include <vector>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "test_util.h"

namespace mocha {
namespace {

// One humanoid layout (metres, Y up, facing +Z, left = +X) named by each scheme. Labels a
// scheme lacks are left out (their children hang from their parent); `extras` adds the joints a
// scheme has beyond the roles (fingers, twist bones, end joints), `inserted` puts a joint between
// a label and its parent (CMU's LHipJoint, Rigify's in-chain twist halves).
struct Label {
  const char* label;
  const char* parent;
  Vec3 offset;
  const char* role;  // expected role, or nullptr
};
const std::vector<Label> kLayout = {
    {"hips", nullptr, {0, 0.95, 0}, "hips"},
    {"l_upleg", "hips", {0.09, -0.05, 0}, "left_upper_leg"},
    {"l_leg", "l_upleg", {0, -0.42, 0}, "left_lower_leg"},
    {"l_foot", "l_leg", {0, -0.42, 0}, "left_foot"},
    {"l_toe", "l_foot", {0, -0.06, 0.12}, "left_toes"},
    {"r_upleg", "hips", {-0.09, -0.05, 0}, "right_upper_leg"},
    {"r_leg", "r_upleg", {0, -0.42, 0}, "right_lower_leg"},
    {"r_foot", "r_leg", {0, -0.42, 0}, "right_foot"},
    {"r_toe", "r_foot", {0, -0.06, 0.12}, "right_toes"},
    {"spine1", "hips", {0, 0.1, 0}, "spine"},
    {"spine2", "spine1", {0, 0.12, 0}, nullptr},
    {"spine3", "spine2", {0, 0.12, 0}, nullptr},
    {"chest", "spine3", {0, 0.12, 0}, "chest"},
    {"l_clav", "chest", {0.04, 0.1, 0}, "left_shoulder"},
    {"l_upper", "l_clav", {0.14, 0, 0}, "left_upper_arm"},
    {"l_lower", "l_upper", {0.28, 0, 0}, "left_lower_arm"},
    {"l_hand", "l_lower", {0.25, 0, 0}, "left_hand"},
    {"r_clav", "chest", {-0.04, 0.1, 0}, "right_shoulder"},
    {"r_upper", "r_clav", {-0.14, 0, 0}, "right_upper_arm"},
    {"r_lower", "r_upper", {-0.28, 0, 0}, "right_lower_arm"},
    {"r_hand", "r_lower", {-0.25, 0, 0}, "right_hand"},
    {"neck", "chest", {0, 0.14, 0}, "neck"},
    {"neck2", "neck", {0, 0.05, 0}, nullptr},
    {"head", "neck2", {0, 0.08, 0}, "head"},
};

struct Extra {
  std::string name, parent;  // parent: a label or a joint name
  Vec3 offset;
};

struct Scheme {
  std::string name;
  std::function<std::string(const std::string&)> rename;  // label -> joint name ("" = absent)
  std::vector<Extra> extras;
  std::map<std::string, std::string> inserted;  // label -> name of a joint put between it and its parent
  std::string root_above;                       // a joint above the hips (joint_Root, root)
};

struct Built {
  Skeleton skeleton;
  std::map<std::string, std::string> expected;  // role -> joint name
};

Built build(const Scheme& s) {
  Built b;
  std::map<std::string, std::string> joint_of;  // label or name -> joint name
  std::map<std::string, Vec3> carry;             // offset left by an absent label
  if (!s.root_above.empty()) b.skeleton.addJoint(s.root_above, -1, {0, 0, 0});
  std::string first_spine;
  for (const Label& l : kLayout) {
    const std::string parent = l.parent ? joint_of.at(l.parent) : s.root_above;
    Vec3 off = l.offset + (l.parent && carry.count(l.parent) ? carry.at(l.parent) : Vec3{0, 0, 0});
    const std::string name = s.rename(l.label);
    if (name.empty()) {
      joint_of[l.label] = parent;
      carry[l.label] = off;
      continue;
    }
    std::string p = parent;
    if (auto it = s.inserted.find(l.label); it != s.inserted.end()) {
      b.skeleton.addJoint(it->second, p.empty() ? -1 : b.skeleton.find(p), off * 0.5);
      p = it->second;
      off = off * 0.5;
    }
    b.skeleton.addJoint(name, p.empty() ? -1 : b.skeleton.find(p), off);
    joint_of[l.label] = name;
    if (l.role) b.expected[l.role] = name;
    // The spine role is the first joint above the hips, whichever label it is.
    if (std::string(l.label).rfind("spine", 0) == 0 && first_spine.empty()) first_spine = name;
  }
  if (!first_spine.empty()) b.expected["spine"] = first_spine;
  else b.expected.erase("spine");
  for (const Extra& e : s.extras) {
    const std::string p = joint_of.count(e.parent) ? joint_of.at(e.parent) : e.parent;
    b.skeleton.addJoint(e.name, b.skeleton.find(p), e.offset);
  }
  b.skeleton.validate("test skeleton");
  return b;
}

// A scheme whose left/right names come from one pattern: side_name("UpperArm", true).
std::function<std::string(const std::string&)> names(std::map<std::string, std::string> middle,
                                                     std::map<std::string, std::string> limb,
                                                     std::function<std::string(const std::string&, bool)> side) {
  return [=](const std::string& label) -> std::string {
    if (auto it = middle.find(label); it != middle.end()) return it->second;
    const bool left = label[0] == 'l';
    auto it = limb.find(label.substr(2));
    if (it == limb.end() || it->second.empty()) return "";
    return side(it->second, left);
  };
}

std::vector<Scheme> schemes() {
  std::vector<Scheme> v;
  auto prefix = [](const std::string& l, const std::string& r) {
    return [=](const std::string& n, bool left) { return (left ? l : r) + n; };
  };
  auto suffix = [](const std::string& l, const std::string& r) {
    return [=](const std::string& n, bool left) { return n + (left ? l : r); };
  };
  v.push_back({"bandai",
               names({{"hips", "Hips"}, {"spine1", "Spine"}, {"chest", "Chest"}, {"neck", "Neck"}, {"head", "Head"}},
                     {{"clav", "Shoulder"}, {"upper", "UpperArm"}, {"lower", "LowerArm"}, {"hand", "Hand"}, {"upleg", "UpperLeg"},
                      {"leg", "LowerLeg"}, {"foot", "Foot"}, {"toe", "Toes"}},
                     suffix("_L", "_R")),
               {},
               {},
               "joint_Root"});
  v.push_back({"cmu",
               names({{"hips", "Hips"}, {"spine1", "LowerBack"}, {"spine2", "Spine"}, {"chest", "Spine1"}, {"neck", "Neck"},
                      {"neck2", "Neck1"}, {"head", "Head"}},
                     {{"clav", "Shoulder"}, {"upper", "Arm"}, {"lower", "ForeArm"}, {"hand", "Hand"}, {"upleg", "UpLeg"},
                      {"leg", "Leg"}, {"foot", "Foot"}, {"toe", "ToeBase"}},
                     prefix("Left", "Right")),
               {{"LeftFingerBase", "l_hand", {0.05, 0, 0}}, {"LeftHandIndex1", "LeftFingerBase", {0.04, 0, 0}},
                {"LThumb", "l_hand", {0.02, 0, 0.03}}, {"RightFingerBase", "r_hand", {-0.05, 0, 0}},
                {"RightHandIndex1", "RightFingerBase", {-0.04, 0, 0}}, {"RThumb", "r_hand", {-0.02, 0, 0.03}}},
               {{"l_upleg", "LHipJoint"}, {"r_upleg", "RHipJoint"}},
               ""});
  auto mixamo = names({{"hips", "Hips"}, {"spine1", "Spine"}, {"spine2", "Spine1"}, {"chest", "Spine2"}, {"neck", "Neck"}, {"head", "Head"}},
                      {{"clav", "Shoulder"}, {"upper", "Arm"}, {"lower", "ForeArm"}, {"hand", "Hand"}, {"upleg", "UpLeg"},
                       {"leg", "Leg"}, {"foot", "Foot"}, {"toe", "ToeBase"}},
                      prefix("Left", "Right"));
  v.push_back({"mixamo",
               [mixamo](const std::string& l) {
                 const std::string n = mixamo(l);
                 return n.empty() ? n : "mixamorig:" + n;
               },
               {{"mixamorig:HeadTop_End", "head", {0, 0.18, 0}}, {"mixamorig:LeftToe_End", "l_toe", {0, 0, 0.05}},
                {"mixamorig:RightToe_End", "r_toe", {0, 0, 0.05}}, {"mixamorig:LeftHandIndex1", "l_hand", {0.08, 0, 0}},
                {"mixamorig:LeftHandIndex2", "mixamorig:LeftHandIndex1", {0.03, 0, 0}},
                {"mixamorig:LeftHandThumb1", "l_hand", {0.02, 0, 0.03}}, {"mixamorig:RightHandIndex1", "r_hand", {-0.08, 0, 0}},
                {"mixamorig:RightHandThumb1", "r_hand", {-0.02, 0, 0.03}}},
               {},
               ""});
  v.push_back({"unreal",
               names({{"hips", "pelvis"}, {"spine1", "spine_01"}, {"spine2", "spine_02"}, {"spine3", "spine_03"}, {"chest", "spine_04"},
                      {"neck", "neck_01"}, {"neck2", "neck_02"}, {"head", "head"}},
                     {{"clav", "clavicle"}, {"upper", "upperarm"}, {"lower", "lowerarm"}, {"hand", "hand"}, {"upleg", "thigh"},
                      {"leg", "calf"}, {"foot", "foot"}, {"toe", "ball"}},
                     suffix("_l", "_r")),
               {{"upperarm_twist_01_l", "l_upper", {0.1, 0, 0}}, {"lowerarm_twist_01_l", "l_lower", {0.15, 0, 0}},
                {"thigh_twist_01_l", "l_upleg", {0, -0.2, 0}}, {"calf_twist_01_l", "l_leg", {0, -0.2, 0}},
                {"upperarm_twist_01_r", "r_upper", {-0.1, 0, 0}}, {"thigh_twist_01_r", "r_upleg", {0, -0.2, 0}},
                {"index_01_l", "l_hand", {0.08, 0, 0}}, {"index_02_l", "index_01_l", {0.03, 0, 0}}, {"thumb_01_l", "l_hand", {0.02, 0, 0.03}},
                {"ik_foot_root", "root", {0, 0, 0}}, {"ik_foot_l", "ik_foot_root", {0.09, 0.05, 0}}},
               {},
               "root"});
  v.push_back({"unity",
               names({{"hips", "Hips"}, {"spine1", "Spine"}, {"spine2", "Chest"}, {"chest", "UpperChest"}, {"neck", "Neck"}, {"head", "Head"}},
                     {{"clav", "Shoulder"}, {"upper", "UpperArm"}, {"lower", "LowerArm"}, {"hand", "Hand"}, {"upleg", "UpperLeg"},
                      {"leg", "LowerLeg"}, {"foot", "Foot"}, {"toe", "Toes"}},
                     prefix("Left", "Right")),
               {{"LeftEye", "head", {0.03, 0.05, 0.08}}, {"RightEye", "head", {-0.03, 0.05, 0.08}}, {"Jaw", "head", {0, -0.02, 0.05}},
                {"LeftThumbProximal", "l_hand", {0.02, 0, 0.03}}, {"LeftIndexProximal", "l_hand", {0.08, 0, 0}},
                {"LeftIndexIntermediate", "LeftIndexProximal", {0.03, 0, 0}}},
               {},
               ""});
  v.push_back({"rokoko",
               names({{"hips", "Hips"}, {"spine1", "Spine1"}, {"spine2", "Spine2"}, {"spine3", "Spine3"}, {"chest", "Spine4"}, {"neck", "Neck"},
                      {"head", "Head"}},
                     {{"clav", "Shoulder"}, {"upper", "Arm"}, {"lower", "ForeArm"}, {"hand", "Hand"}, {"upleg", "Thigh"},
                      {"leg", "Shin"}, {"foot", "Foot"}, {"toe", "Toe"}},
                     prefix("Left", "Right")),
               {{"LeftFingerIndex1", "l_hand", {0.08, 0, 0}}},
               {},
               ""});
  v.push_back({"xsens",
               names({{"hips", "Pelvis"}, {"spine1", "L5"}, {"spine2", "L3"}, {"spine3", "T12"}, {"chest", "T8"}, {"neck", "Neck"},
                      {"head", "Head"}},
                     {{"clav", "Shoulder"}, {"upper", "UpperArm"}, {"lower", "ForeArm"}, {"hand", "Hand"}, {"upleg", "UpperLeg"},
                      {"leg", "LowerLeg"}, {"foot", "Foot"}, {"toe", "Toe"}},
                     prefix("Left", "Right")),
               {},
               {},
               ""});
  v.push_back({"rigify",
               names({{"hips", "DEF-spine"}, {"spine1", "DEF-spine.001"}, {"spine2", "DEF-spine.002"}, {"chest", "DEF-spine.003"},
                      {"neck", "DEF-spine.004"}, {"neck2", "DEF-spine.005"}, {"head", "DEF-spine.006"}},
                     {{"clav", "DEF-shoulder"}, {"upper", "DEF-upper_arm"}, {"lower", "DEF-forearm"}, {"hand", "DEF-hand"},
                      {"upleg", "DEF-thigh"}, {"leg", "DEF-shin"}, {"foot", "DEF-foot"}, {"toe", "DEF-toe"}},
                     suffix(".L", ".R")),
               {{"DEF-pelvis.L", "hips", {0.05, 0, 0.02}}, {"DEF-pelvis.R", "hips", {-0.05, 0, 0.02}},
                {"DEF-breast.L", "chest", {0.08, -0.05, 0.08}}, {"DEF-f_index.01.L", "l_hand", {0.08, 0, 0}},
                {"DEF-thumb.01.L", "l_hand", {0.02, 0, 0.03}}},
               {{"l_lower", "DEF-upper_arm.L.001"}, {"r_lower", "DEF-upper_arm.R.001"}, {"l_leg", "DEF-thigh.L.001"},
                {"r_leg", "DEF-thigh.R.001"}},
               ""});
  v.push_back({"biped",
               names({{"hips", "Bip01 Pelvis"}, {"spine1", "Bip01 Spine"}, {"spine2", "Bip01 Spine1"}, {"chest", "Bip01 Spine2"},
                      {"neck", "Bip01 Neck"}, {"head", "Bip01 Head"}},
                     {{"clav", "Clavicle"}, {"upper", "UpperArm"}, {"lower", "Forearm"}, {"hand", "Hand"}, {"upleg", "Thigh"},
                      {"leg", "Calf"}, {"foot", "Foot"}, {"toe", "Toe0"}},
                     prefix("Bip01 L ", "Bip01 R ")),
               {{"Bip01 HeadNub", "head", {0, 0.18, 0}}, {"Bip01 L Finger0", "l_hand", {0.05, 0, 0.02}}},
               {},
               "Bip01"});
  // No name says anything: the hierarchy and the rest pose alone.
  int n = 0;
  std::map<std::string, std::string> anonymous;
  for (const Label& l : kLayout) anonymous[l.label] = "bone" + std::to_string(n++);
  v.push_back({"anonymous", [anonymous](const std::string& l) { return anonymous.at(l); }, {}, {}, ""});
  return v;
}

void expectRoles(const Built& b, const HumanoidMap& m, const std::string& scheme) {
  for (int r = 0; r < kHumanoidRoles; ++r) {
    const std::string role = humanoidRoleName(HumanoidRole(r));
    const int j = m.joint[size_t(r)];
    auto it = b.expected.find(role);
    if (it == b.expected.end()) {
      EXPECT_LT(j, 0) << scheme << ": " << role << " should be absent, got " << (j >= 0 ? b.skeleton.names[size_t(j)] : "");
    } else {
      ASSERT_GE(j, 0) << scheme << ": " << role << " not found (want " << it->second << ")\n" << m.describe(b.skeleton);
      EXPECT_EQ(b.skeleton.names[size_t(j)], it->second) << scheme << ": " << role << "\n" << m.describe(b.skeleton);
    }
  }
}

TEST(Humanoid, EveryNamingSchemeMapsEveryRole) {
  for (const Scheme& s : schemes()) {
    const Built b = build(s);
    HumanoidMap m;
    try {
      m = mapHumanoid(b.skeleton, s.name);
    } catch (const Error& e) {
      ADD_FAILURE() << s.name << ": " << e.what();
      continue;
    }
    expectRoles(b, m, s.name);
  }
}

TEST(Humanoid, NamesWinWhereThereAreAnyAndTheHierarchyFillsIn) {
  const auto all = schemes();
  const Built cmu = build(all[1]);
  const HumanoidMap m = mapHumanoid(cmu.skeleton, "cmu");
  EXPECT_EQ(m.how[size_t(HumanoidRole::LeftHand)], HumanoidMap::How::Name);
  EXPECT_EQ(m.how[size_t(HumanoidRole::Hips)], HumanoidMap::How::Name);
  const Built anon = build(all.back());
  const HumanoidMap a = mapHumanoid(anon.skeleton, "anonymous");
  for (int r = 0; r < kHumanoidRoles; ++r)
    if (a.joint[size_t(r)] >= 0) {
      EXPECT_EQ(a.how[size_t(r)], HumanoidMap::How::Topology) << humanoidRoleName(HumanoidRole(r));
    }
  // The description lists every role, how it was found, and what has none.
  const std::string d = m.describe(cmu.skeleton);
  EXPECT_NE(d.find("left_upper_leg  LeftUpLeg (name)"), std::string::npos) << d;
  EXPECT_NE(d.find("chest           Spine1"), std::string::npos) << d;
  EXPECT_NE(d.find("without a role (carried along): LHipJoint"), std::string::npos) << d;
  EXPECT_NE(d.find("LThumb"), std::string::npos) << d;
}

TEST(Humanoid, AMirroredAnonymousBodyStillFindsItsLeft) {
  // The anonymous layout turned to face -Z (left = -X): sides come from the feet, not the axes.
  Built b = build(schemes().back());
  for (auto& o : b.skeleton.offsets) o = Vec3{-o.x, o.y, -o.z};
  expectRoles(b, mapHumanoid(b.skeleton, "turned"), "turned");
  // Z up (the skeleton rotated 90 degrees about X): the same roles.
  Built z = build(schemes().back());
  for (auto& o : z.skeleton.offsets) o = Vec3{o.x, -o.z, o.y};
  expectRoles(z, mapHumanoid(z.skeleton, "z-up"), "z-up");
}

TEST(Humanoid, MapFileOverridesAndMarksOptionalRolesAbsent) {
  const Built b = build(schemes()[0]);
  const std::string dir = test::tempDir("humanoid");
  writeFileAtomic(dir + "/map.json", R"({"roles": {"left_toes": null, "right_toes": "", "head": "Neck"}})");
  // The head overridden onto the neck joint: the neck is then found as nothing else.
  const HumanoidMapOptions o = HumanoidMapOptions::load(dir + "/map.json");
  const HumanoidMap m = mapHumanoid(b.skeleton, "bandai", o);
  EXPECT_LT(m[HumanoidRole::LeftToes], 0);
  EXPECT_LT(m[HumanoidRole::RightToes], 0);
  EXPECT_EQ(b.skeleton.names[size_t(m[HumanoidRole::Head])], "Neck");
  EXPECT_EQ(m.how[size_t(HumanoidRole::Head)], HumanoidMap::How::File);
  auto expectError = [&](const std::string& text, const std::string& needle) {
    writeFileAtomic(dir + "/bad.json", text);
    try {
      mapHumanoid(b.skeleton, "bandai", HumanoidMapOptions::load(dir + "/bad.json"));
      ADD_FAILURE() << text;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("bad.json"), std::string::npos) << e.what();
    }
  };
  expectError(R"({"roles": {"left_wing": "Hand_L"}})", "'left_wing' is not a humanoid role");
  expectError(R"({"roles": {"left_hand": "Paw_L"}})", "no joint 'Paw_L'");
  expectError(R"({"roles": {"left_hand": null}})", "role 'left_hand' is needed");
  expectError(R"({"roles": [1, 2]})", "bad humanoid map");
  expectError(R"({"roles": )", "not valid JSON");
}

TEST(Humanoid, NonHumanoidsAreRefusedWithWhatIsMissing) {
  auto expectRefused = [](const Skeleton& s, const std::string& needle) {
    try {
      mapHumanoid(s, "creature.bvh");
      ADD_FAILURE() << "mapped: " << needle;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("creature.bvh"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  // A single chain.
  Skeleton chain;
  for (int j = 0; j < 14; ++j) chain.addJoint("seg" + std::to_string(j), j - 1, {0, 0.1, 0});
  expectRefused(chain, "(the hips)");
  // A quadruped: hind legs and a tail at the hips, the spine forward to the chest, front legs and
  // the neck there; every limb hangs down.
  Skeleton q;
  auto add = [&](const std::string& n, const std::string& p, Vec3 o) { q.addJoint(n, p.empty() ? -1 : q.find(p), o); };
  add("pelvis_c", "", {0, 0.6, -0.4});
  for (int side : {1, -1}) {
    const std::string s = side > 0 ? "a" : "b";
    add("hind1" + s, "pelvis_c", {0.1 * side, -0.05, 0});
    add("hind2" + s, "hind1" + s, {0, -0.25, 0});
    add("hind3" + s, "hind2" + s, {0, -0.25, 0});
    add("hind4" + s, "hind3" + s, {0, -0.04, 0.08});
  }
  add("tail1", "pelvis_c", {0, 0, -0.2});
  add("tail2", "tail1", {0, 0, -0.2});
  add("tail3", "tail2", {0, 0, -0.2});
  add("back1", "pelvis_c", {0, 0, 0.3});
  add("back2", "back1", {0, 0, 0.3});
  for (int side : {1, -1}) {
    const std::string s = side > 0 ? "a" : "b";
    add("fore1" + s, "back2", {0.1 * side, -0.05, 0});
    add("fore2" + s, "fore1" + s, {0, -0.25, 0});
    add("fore3" + s, "fore2" + s, {0, -0.25, 0});
    add("fore4" + s, "fore3" + s, {0, -0.04, 0.08});
  }
  add("neck1", "back2", {0, 0.1, 0.15});
  add("skull", "neck1", {0, 0.1, 0.15});
  expectRefused(q, "a quadruped?");
  // Too few joints.
  Skeleton tiny;
  tiny.addJoint("a", -1, {0, 1, 0});
  tiny.addJoint("b", 0, {0, 1, 0});
  expectRefused(tiny, "2 joints");
}

}  // namespace
}  // namespace mocha
