// mocha characterize on skeletons other than the model's: every Xia clip (the CMU skeleton, 120
// fps) of ../shared/datasets, through the shipped model, as a user runs it; and --rig input on
// the model's own (Bandai's), whose extra joints the profile drops.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "mocha/core/motion_ops.h"
#include "mocha/core/profile.h"
#include "mocha/data/dataset.h"
#include "mocha/eval/metrics.h"
#include "mocha/format/bvh.h"
#include "mocha/format/model_bundle.h"
#include "mocha/format/network_motion.h"
#include "mocha/runtime/characterizer.h"
#include "test_util.h"

namespace mocha {
namespace {

namespace fs = std::filesystem;

test::CommandResult run(const std::string& args) { return test::runCommand(std::string(MOCHA_TOOL_PATH) + " " + args); }

// The shipped model, or MOCHA_TEST_MODEL's (to measure a model before it ships).
std::string shippedModel() {
  if (const char* m = std::getenv("MOCHA_TEST_MODEL"); m && *m) return m;
  return std::string(MOCHA_SOURCE_DIR) + "/models/mocha-cpu.mocha";
}

std::vector<std::string> xiaClips() {
  std::vector<std::string> clips;
  const std::string root = test::datasetsDir();
  if (root.empty() || !fs::exists(root + "/xia-subset/data")) return clips;
  for (const auto& e : fs::directory_iterator(root + "/xia-subset/data"))
    if (e.path().extension() == ".bvh") clips.push_back(e.path().string());
  std::sort(clips.begin(), clips.end());
  return clips;
}

// What a person would look at in a characterized clip.
struct Look {
  bool finite = true;
  double bone_change_mm = 0;  // largest change of a bone's length over the clip
  double path_m = 0;          // horizontal path of the hips
  double reach_m = 0;         // the furthest the hips get from where they start, horizontally
  double floor_m = 0;         // median over frames of the lowest toe's height
  double low_m = 0;           // its lower quartile: the floor under a jump as high as Xia's tuck jumps (half their frames in the air)
  double skate = 0;           // eval::plausibility's skate ratio
  double skate30 = 0;         // the same at 30 fps (the rate of Bandai's real clips: toe speeds over 4x the frame time at 120 Hz)
};

Look look(const Motion& m, const SkeletonMap& map) {
  Look l;
  std::vector<Vec3> p;
  std::vector<Quat> q;
  std::vector<double> lowest;
  std::vector<double> lmin(size_t(m.joints()), 1e9), lmax(size_t(m.joints()), -1e9);
  Vec3 last{0, 0, 0}, first{0, 0, 0};
  for (int f = 0; f < m.frames; ++f) {
    forwardKinematics(m, f, p, q);
    for (int j = 0; j < m.joints(); ++j) {
      l.finite = l.finite && std::isfinite(p[size_t(j)].x) && std::isfinite(p[size_t(j)].y) && std::isfinite(p[size_t(j)].z);
      const int parent = m.skeleton.parents[j];
      if (parent < 0) continue;
      const double len = length(p[size_t(j)] - p[size_t(parent)]);
      lmin[size_t(j)] = std::min(lmin[size_t(j)], len);
      lmax[size_t(j)] = std::max(lmax[size_t(j)], len);
    }
    const Vec3 hips = p[size_t(map.source_index[0])];
    if (f > 0) l.path_m += std::hypot(hips.x - last.x, hips.z - last.z);
    if (f == 0) first = hips;
    l.reach_m = std::max(l.reach_m, std::hypot(hips.x - first.x, hips.z - first.z));
    last = hips;
    lowest.push_back(std::min(p[size_t(map.source_index[size_t(map.left_toe)])].y, p[size_t(map.source_index[size_t(map.right_toe)])].y));
  }
  for (int j = 1; j < m.joints(); ++j) l.bone_change_mm = std::max(l.bone_change_mm, 1000 * (lmax[size_t(j)] - lmin[size_t(j)]));
  std::nth_element(lowest.begin(), lowest.begin() + long(lowest.size() / 2), lowest.end());
  l.floor_m = lowest[lowest.size() / 2];
  std::nth_element(lowest.begin(), lowest.begin() + long(lowest.size() / 4), lowest.end());
  l.low_m = lowest[lowest.size() / 4];
  const Motion net = extractMotion(m, map);
  l.skate = eval::plausibility(net, map).skate_ratio;
  l.skate30 = std::abs(net.fps() - 30) < 1e-6 ? l.skate : eval::plausibility(resampleMotion(net, 30), map).skate_ratio;
  return l;
}

Look lookAt(const std::string& bvh) {
  const BvhClip c = readBvh(bvh);
  SkeletonMap map;
  if (detectProfile(c.motion.skeleton, &map) < 0) ADD_FAILURE() << bvh << ": no built-in profile fits";
  return look(c.motion, map);
}

std::string name(const std::string& path) { return fs::path(path).stem().string(); }

double median(std::vector<double> v) {
  if (v.empty()) return std::nan("");
  std::nth_element(v.begin(), v.begin() + long(v.size() / 2), v.end());
  return v[v.size() / 2];
}

// What the character's real motion gives the guards: its style's dataset-2 clips (the ones its
// matcher was trained on), on the character's rig (the legs' ratio scales heights and speeds).
struct RealGait {
  double floor_m = 0;  // median over the style's clips of their floor (Look::low_m)
  // Per content ("walk", "run"): the median hips speed of the style's clips, and the pace, that
  // over the `normal` style's (elderly: walks 0.69x, runs 0.44x); the style's clips' mean skate
  // (Look::skate30: a walk's swing foot passes low, so real walks score about 0.5).
  std::map<std::string, double> speed, pace, skate;
};

RealGait realGait(const ModelBundle& model, const std::string& character) {
  RealGait g;
  const std::string root = test::datasetsDir();
  std::string style;
  Skeleton rig;
  for (const CharacterInfo& c : listCharacters(model))
    if (c.name == character) {
      const nlohmann::json j = nlohmann::json::parse(c.metadata_json);
      if (j.contains("clips") && j["clips"].value("dataset", "") == "bandai-namco-2") style = j["clips"].value("style", "");
      rig = c.skeleton;
    }
  if (root.empty() || style.empty() || !fs::exists(root + "/bandai-namco-2.tar.xz")) return g;
  DatasetOptions o;
  o.cache_dir = MOCHA_TEST_CACHE_DIR;
  o.quiet = true;
  const DatasetIndex idx = indexDataset(root + "/bandai-namco-2.tar.xz", o);
  const double legs = Retarget(modelRig(model, model.skeleton), modelRig(model, rig)).rootScale();
  std::vector<double> floors;
  std::map<std::string, std::vector<double>> speeds, normal, skates;
  for (const ClipInfo& clip : idx.clips) {
    const bool gait = clip.content == "walk" || clip.content == "run";
    if (clip.style != style && !(clip.style == "normal" && gait)) continue;
    const BvhClip c = readBvh(clip.path);
    SkeletonMap map;
    if (detectProfile(c.motion.skeleton, &map) < 0) ADD_FAILURE() << clip.path << ": no built-in profile fits";
    const Look l = look(c.motion, map);
    const double speed = l.path_m / std::max(1e-9, c.motion.duration());
    if (clip.style == "normal" && gait) normal[clip.content].push_back(speed);
    if (clip.style != style) continue;
    floors.push_back(legs * l.low_m);
    if (gait) speeds[clip.content].push_back(legs * speed);
    if (gait) skates[clip.content].push_back(l.skate30);
  }
  g.floor_m = median(floors);
  for (const auto& [content, v] : speeds) {
    g.speed[content] = median(v);
    g.pace[content] = median(v) / (legs * median(normal[content]));
    double sum = 0;
    for (double k : skates[content]) sum += k;
    g.skate[content] = sum / double(skates[content].size());
  }
  return g;
}

// Every Xia clip into `character`: plausible output on the character's rig, against the
// character's own real motion (realGait): the feet as high off the floor as the character's
// (the feminine walk rises on its toes: 0.054 m, against 0.042 for normal), and a walk's or a
// run's pace the source's changed as the character's walks and runs differ from the normal
// ones (an elderly run goes at 0.44x a normal run's speed).
void characterizeEveryClip(const std::string& character) {
  const auto clips = xiaClips();
  if (clips.empty() || !fs::exists(shippedModel())) GTEST_SKIP() << "needs ../shared/datasets/xia-subset and models/mocha-cpu.mocha: skipped";
  const ModelBundle model = readModelBundle(shippedModel());
  const RealGait real = realGait(model, character);
  if (!real.pace.count("walk") || !real.pace.count("run"))
    GTEST_SKIP() << "needs ../shared/datasets/bandai-namco-2.tar.xz (the character's real motion) and a dataset-2 character: skipped";
  std::printf("%s's real motion: floor %.3f m, walks %.2f m/s (pace x%.2f), runs %.2f m/s (x%.2f)\n", character.c_str(), real.floor_m,
              real.speed.at("walk"), real.pace.at("walk"), real.speed.at("run"), real.pace.at("run"));
  const std::string dir = test::tempDir("xia-" + character);
  std::map<std::string, std::vector<double>> skates, source_skates;  // per content, Look::skate30
  for (const std::string& clip : clips) {
    const std::string out = dir + "/" + name(clip) + ".bvh";
    const test::CommandResult r = run("characterize " + clip + " --model " + shippedModel() + " --character " + character + " -q -o " + out);
    ASSERT_EQ(r.code, 0) << r.output;
    const Look s = lookAt(clip), o = lookAt(out);
    // Xia's file names: <style>_<content>_<take>, contents 01 walk, 13 run, 16 jump, 18 punch.
    const std::string id = name(clip).substr(name(clip).find('_') + 1, 2);
    const std::string content = id == "01" ? "walk" : id == "13" ? "run" : "";
    // The source's path on the model's legs.
    const ModelInput in = loadModelInput(clip, model);
    const double duration = in.clip.motion.duration();
    const double legs = Retarget(in.rig, modelRig(model, model.skeleton)).rootScale();
    const double source_speed = s.path_m * legs / duration;
    const double speed = o.path_m / duration;
    std::printf("%-18s %-9s floor %6.3f (source %6.3f) m, hips %4.2f m/s (source %4.2f), reach %.2f (%.2f) m, skate %.2f (%.2f), bones %.2f mm\n",
                name(clip).c_str(), character.c_str(), o.low_m, s.low_m, speed, source_speed, o.reach_m, s.reach_m * legs, o.skate, s.skate,
                o.bone_change_mm);
    // The punches and jumps too (dataset 2, the matchers' data, has neither).
    const std::string kind = !content.empty() ? content : id == "16" ? "jump" : id == "18" ? "punch" : "";
    if (!kind.empty()) {
      skates[kind].push_back(o.skate30);
      source_skates[kind].push_back(s.skate30);
    }
    EXPECT_TRUE(o.finite) << clip;
    EXPECT_LT(o.bone_change_mm, 0.1) << clip;
    EXPECT_NEAR(o.low_m, real.floor_m, 0.025) << clip << ": the feet are not on the floor as the character's are";
    // The issue asks for 0.5-2x of the path a person expects. A source that stands in place (the
    // punches: 0.03-0.09 m of path) has no path to scale: the output's hips sway as the
    // character's weight shifts (0.14-0.49 m/s of path into `feminine`, ±5-10 cm over the planted
    // feet), and must stay where the source stands, within 0.15 m of its own reach.
    if (s.path_m <= 0.5) {
      EXPECT_LT(o.reach_m, s.reach_m * legs + 0.15) << clip << ": the body wanders off where the source stands";
    } else {
      const double pace = content.empty() ? std::max(1.0, real.pace.at("walk")) : real.pace.at(content);
      if (!content.empty()) {
        EXPECT_GT(speed, 0.5 * source_speed * pace) << clip << ": a " << content << " at " << pace << "x the pace";
      }
      EXPECT_LT(speed, 2.0 * source_speed * std::max(1.0, pace)) << clip;
    }
  }
  // No sliding added: the walks and runs skate no more than 1.35x the character's own real walks
  // and runs do (the evaluation's target against real motion is 1.5x), and no more than 1.25x
  // their sources (Xia's swings pass low too: its runs score 0.49, real feminine runs 0.42), at
  // 30 fps. (On 2026-12-22 the runs: feminine 1.36x real and 1.17x the sources, elderly 1.06x
  // and 1.20x; with the calibrated stride gains of 2026-12-23, 1.19x and 1.02x, 1.04x and 1.17x.)
  // The punches and the jumps (contents the matchers never saw) slide no more than their sources,
  // within 0.1: the punches stand on planted feet (the sources 0.00; foot IK holds a toe the source
  // plants against 0.4 m of the pose's drift: 0.36 into `feminine` at 0.2 m); the jumps crouch,
  // fly and land (the sources 0.10; 2026-12-24: 0.17 into `feminine`, 0.12 into `elderly`, from
  // 0.43 and 0.25: the retarget keeps the crouch's planted feet, core/retarget.h ContactRetarget,
  // and a take-off from both feet lifts the body at once, CharacterizerOptions::flight_takeoff).
  for (const auto& [content, v] : skates) {
    double out = 0, src = 0;
    for (size_t i = 0; i < v.size(); ++i) {
      out += v[i] / double(v.size());
      src += source_skates[content][i] / double(v.size());
    }
    if (content == "jump" || content == "punch") {
      std::printf("%s %s: skate %.3f at 30 fps, the sources %.3f\n", character.c_str(), content == "jump" ? "jumps" : "punches", out, src);
      EXPECT_LT(out, src + 0.1) << character << "'s " << (content == "jump" ? "jumps" : "punches") << " slide";
      continue;
    }
    std::printf("%s %ss: skate %.3f at 30 fps, the sources %.3f (%.2fx), the character's real %ss %.3f (%.2fx)\n", character.c_str(),
                content.c_str(), out, src, out / src, content.c_str(), real.skate.at(content), out / real.skate.at(content));
    EXPECT_LT(out, 1.35 * real.skate.at(content)) << character << "'s " << content << "s slide";
    EXPECT_LT(out, 1.25 * src) << character << "'s " << content << "s slide more than their sources";
  }
}

TEST(CliCharacterizeXia, TheRetargetedInputKeepsTheFloorThePathAndTheContacts) {
  // What the model is given: each clip retargeted onto its training skeleton.
  const auto clips = xiaClips();
  if (clips.empty() || !fs::exists(shippedModel())) GTEST_SKIP() << "needs ../shared/datasets/xia-subset and models/mocha-cpu.mocha: skipped";
  const ModelBundle model = readModelBundle(shippedModel());
  const SkeletonMap net_map = model.skeletonMap();
  double skate_in = 0, skate_src = 0;
  for (const std::string& clip : clips) {
    const ModelInput in = loadModelInput(clip, model);
    ASSERT_TRUE(in.retargeted) << clip;
    const Look s = lookAt(clip), o = look(in.net, net_map);
    std::printf("%-18s input     floor %6.3f (source %6.3f) m, path %5.2f (%5.2f) m, skate %.2f (%.2f)\n", name(clip).c_str(), o.floor_m,
                s.floor_m, o.path_m, s.path_m, o.skate, s.skate);
    EXPECT_TRUE(o.finite) << clip;
    // The toes where the model's data has them (Bandai's toe joint 4.3 cm above the sole, CMU's
    // at it); a model that records no floor keeps the retarget's.
    if (std::isfinite(modelFloor(model))) {
      EXPECT_NEAR(o.floor_m, modelFloor(model), 1e-4) << clip;
    } else {
      EXPECT_LT(std::abs(o.floor_m), 0.06) << clip << ": the feet are not on the floor";
    }
    // The hips travel the source's path scaled by the legs' ratio.
    const double scale = Retarget(in.rig, modelRig(model, model.skeleton)).rootScale();
    EXPECT_NEAR(o.path_m, s.path_m * scale, 0.01 + 0.01 * s.path_m) << clip;
    EXPECT_LT(o.skate, s.skate + 0.1) << clip << ": the retarget slides a planted foot";
    skate_in += o.skate / double(clips.size());
    skate_src += s.skate / double(clips.size());
  }
  // Rigs differ in their shins, thighs and where the toe joint sits: the plain retarget slid
  // single clips' planted feet (a run 0.29 -> 0.68); the retarget that keeps the source's contacts
  // (ContactRetarget) adds at most 0.07 to a clip, and the 32 clips slide in 0.224 of their
  // frames (0.260 with the plain retarget; the sources 0.287).
  std::printf("skate over %zu clips: %.3f retargeted, %.3f the source\n", clips.size(), skate_in, skate_src);
  EXPECT_LT(skate_in, skate_src);
}

// With --rig input, the output is on the input's own skeleton: its joints, channels and units,
// fingers carried, on the floor, and sliding no more than on the character's rig.
TEST(CliCharacterizeXia, RigInputKeepsTheInputSkeleton) {
  const auto clips = xiaClips();
  if (clips.empty() || !fs::exists(shippedModel())) GTEST_SKIP() << "needs ../shared/datasets/xia-subset and models/mocha-cpu.mocha: skipped";
  const std::string dir = test::tempDir("xia-rig");
  // One clip of each of the four contents (walk, run, jump, punch).
  double skate_input = 0, skate_char = 0, skate_source = 0;
  const std::vector<std::string> some(clips.begin() + 12, clips.begin() + 16);
  for (const std::string& clip : some) {
    const std::string on_char = dir + "/char.bvh", on_input = dir + "/input.bvh", kept = dir + "/kept.bvh";
    for (const auto& [out, flags] : {std::pair{on_char, ""}, std::pair{on_input, " --rig input"}, std::pair{kept, " --rig input --keep-proportions"}}) {
      const test::CommandResult r = run("characterize " + clip + " --model " + shippedModel() + " --character feminine -q -o " + out + flags);
      ASSERT_EQ(r.code, 0) << r.output;
    }
    const BvhClip in = readBvh(clip), out = readBvh(on_input), same = readBvh(kept);
    ASSERT_EQ(out.motion.joints(), in.motion.joints()) << clip;
    ASSERT_EQ(out.motion.frames, in.motion.frames);
    EXPECT_NEAR(out.units.metres_per_unit, in.units.metres_per_unit, 1e-12);
    for (int j = 0; j < in.motion.joints(); ++j) {
      EXPECT_EQ(out.motion.skeleton.names[size_t(j)], in.motion.skeleton.names[size_t(j)]);
      EXPECT_EQ(out.channels[size_t(j)].describe(), in.channels[size_t(j)].describe()) << in.motion.skeleton.names[size_t(j)];
      // --keep-proportions: the input's own bones.
      EXPECT_LT(length(same.motion.skeleton.offsets[j] - in.motion.skeleton.offsets[j]), 1e-6) << in.motion.skeleton.names[size_t(j)];
    }
    // A finger (no role) keeps the input's rotation; a forearm (a role) is driven.
    const int finger = in.motion.skeleton.find("LeftHandIndex1"), forearm = in.motion.skeleton.find("LeftForeArm");
    ASSERT_GE(finger, 0);
    double finger_deg = 0, forearm_deg = 0;
    for (int f = 0; f < in.motion.frames; ++f) {
      finger_deg = std::max(finger_deg, radToDeg(angleBetween(out.motion.rotation(f, finger), in.motion.rotation(f, finger))));
      forearm_deg = std::max(forearm_deg, radToDeg(angleBetween(out.motion.rotation(f, forearm), in.motion.rotation(f, forearm))));
    }
    EXPECT_LT(finger_deg, 0.01) << clip;
    EXPECT_GT(forearm_deg, 1.0) << clip;
    const Look c = lookAt(on_char), o = lookAt(on_input);
    std::printf("%-18s rig input floor %6.3f path %5.2f skate %.2f; character's rig floor %6.3f path %5.2f skate %.2f\n", name(clip).c_str(),
                o.floor_m, o.path_m, o.skate, c.floor_m, c.path_m, c.skate);
    EXPECT_TRUE(o.finite);
    EXPECT_LT(o.bone_change_mm, 0.1);
    EXPECT_NEAR(o.floor_m, lookAt(clip).floor_m, 0.01) << clip << ": not on the input's floor";
    skate_input += o.skate / double(some.size());
    skate_char += c.skate / double(some.size());
    skate_source += lookAt(clip).skate / double(some.size());
  }
  // The target: no worse on the input's rig. The input's legs carry its root
  // (InputRigOptions::planted_root) and foot IK runs again on them (InputRigOptions::foot_ik),
  // their proportions not the character's. Measured with the root on the planted feet where the
  // source stands on a foot (the `--paper` matchers of 2026-12-22): 0.409 against 0.466 here, the
  // sources 0.299 (with the character's root path scaled, before: 0.516 against 0.534).
  std::printf("skate over %zu clips: %.3f on the input's rig, %.3f on the character's, %.3f the sources\n", some.size(), skate_input, skate_char,
              skate_source);
  EXPECT_LT(skate_input, skate_char + 0.01);
  EXPECT_LT(skate_input, 1.5 * skate_source);
}

TEST(CliCharacterizeXia, EveryClipIntoFeminine) { characterizeEveryClip("feminine"); }
TEST(CliCharacterizeXia, EveryClipIntoElderly) { characterizeEveryClip("elderly"); }

TEST(CliCharacterizeBandai, RigInputKeepsTheJointsTheProfileDrops) {
  const std::string clip = test::datasetsDir() + "/bandai-namco-1/data/dataset-1_walk_normal_001.bvh";
  if (test::datasetsDir().empty() || !fs::exists(clip) || !fs::exists(shippedModel())) GTEST_SKIP() << "needs bandai-namco-1 and the shipped model: skipped";
  const std::string dir = test::tempDir("bandai-rig"), on_char = dir + "/char.bvh", on_input = dir + "/input.bvh";
  ASSERT_EQ(run("characterize " + clip + " --model " + shippedModel() + " --character feminine -q -o " + on_char).code, 0);
  const test::CommandResult r = run("characterize " + clip + " --model " + shippedModel() + " --character feminine -q --rig input -o " + on_input);
  ASSERT_EQ(r.code, 0) << r.output;
  const BvhClip in = readBvh(clip), out = readBvh(on_input), character = readBvh(on_char);
  ASSERT_EQ(out.motion.joints(), in.motion.joints());
  EXPECT_EQ(out.motion.skeleton.names[0], "joint_Root");
  for (int j = 0; j < in.motion.joints(); ++j) EXPECT_EQ(out.channels[size_t(j)].describe(), in.channels[size_t(j)].describe());
  // The network joints move as on the character's rig (the same world rotations).
  std::vector<Vec3> p0, p1;
  std::vector<Quat> q0, q1;
  double worst = 0;
  for (int f = 0; f < out.motion.frames; f += 10) {
    forwardKinematics(character.motion, f, p0, q0);
    forwardKinematics(out.motion, f, p1, q1);
    for (int k = 0; k < character.motion.joints(); ++k) {
      const int j = out.motion.skeleton.find(character.motion.skeleton.names[size_t(k)]);
      ASSERT_GE(j, 0);
      worst = std::max(worst, radToDeg(angleBetween(q0[size_t(k)], q1[size_t(j)])));
    }
  }
  EXPECT_LT(worst, 0.01);
  const Look o = lookAt(on_input), c = lookAt(on_char);
  EXPECT_NEAR(o.floor_m, lookAt(clip).floor_m, 0.01);
  EXPECT_NEAR(o.skate, c.skate, 0.03);
}

}  // namespace
}  // namespace mocha
