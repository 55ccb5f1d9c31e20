#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/core/humanoid.h"
#include "mocha/core/motion_ops.h"
#include "mocha/data/augment.h"
#include "mocha/eval/metrics.h"
#include "mocha/format/bvh.h"
#include "commands.h"
#include "options.h"

namespace mocha::cli {

namespace {

BvhReadOptions readOptions(const std::string& units) {
  BvhUnits u;
  if (!parseUnits(units, u)) fail("--units: '" + units + "' is not one of auto, m, cm, mm, inch, cmu or a number of metres per unit");
  BvhReadOptions o;
  o.metres_per_unit = u.metres_per_unit;
  return o;
}

// The humanoid roles `mocha characterize` retargets by, or why there are none.
void printHumanoid(const Motion& m, const std::string& file, const std::string& map_file) {
  const Skeleton& s = m.skeleton;
  try {
    const HumanoidMap h = mapHumanoid(s, file, map_file.empty() ? HumanoidMapOptions() : HumanoidMapOptions::load(map_file), &m);
    std::printf("humanoid roles (from names, the hierarchy%s):\n%s", map_file.empty() ? "" : " and the map file", h.describe(s).c_str());
  } catch (const Error& e) {
    if (!map_file.empty() && std::string(e.what()).rfind(map_file, 0) == 0) throw;  // a bad map file is the user's error
    std::printf("humanoid roles: none (%s)\n", e.what());
  }
}

// What a person checks in a (characterized) clip, on the profile's joints: how far the hips
// travel, how high the toes sit, how fast the planted foot moves, how often a grounded toe
// slides, how smooth it is. The skate share also counts a swing that stays low (a shuffle: real
// Bandai walks score 35-58 %); the lower toe's speed is the stance's own (real walks: a median of
// 0.01 m/s).
void printMotionLook(const Motion& net, const SkeletonMap& map) {
  if (net.frames < 2) return;
  std::vector<Vec3> p;
  std::vector<Quat> q;
  std::vector<double> lowest, planted;
  double path = 0;
  Vec3 last{0, 0, 0}, last_toes[2];
  const size_t toes[2] = {size_t(map.left_toe), size_t(map.right_toe)};
  for (int f = 0; f < net.frames; ++f) {
    forwardKinematics(net, f, p, q);
    if (f > 0) path += std::hypot(p[0].x - last.x, p[0].z - last.z);
    last = p[0];
    const int low = p[toes[0]].y <= p[toes[1]].y ? 0 : 1;
    lowest.push_back(p[toes[low]].y);
    if (f > 0) planted.push_back(std::hypot(p[toes[low]].x - last_toes[low].x, p[toes[low]].z - last_toes[low].z) * net.fps());
    for (int s = 0; s < 2; ++s) last_toes[s] = p[toes[s]];
  }
  std::nth_element(lowest.begin(), lowest.begin() + long(lowest.size() / 2), lowest.end());
  std::sort(planted.begin(), planted.end());
  const eval::PlausibilityOptions po;
  const eval::Plausibility pl = eval::plausibility(net, map, po);
  std::printf("motion:     hips path %.2f m (%.2f m/s); lower toe's median height %.3f m, horizontal speed %.3f m/s (75th "
              "percentile %.3f); skate %.1f %% of frames (a toe within %.0f cm above that height moving over %.2f m/s); jerk %.0f m/s^3\n",
              path, path / std::max(net.duration(), 1e-9), lowest[lowest.size() / 2], planted[planted.size() / 2],
              planted[planted.size() * 3 / 4], 100 * pl.skate_ratio, 100 * po.contact_height, po.skate_speed, pl.jerk);
}

void info(const std::string& file, const std::string& units, const std::string& profile_name, const std::string& map_file) {
  BvhClip c = readBvh(file, readOptions(units));
  const Motion& m = c.motion;
  std::printf("file:       %s\n", file.c_str());
  std::printf("joints:     %d\n", m.joints());
  int channels = 0;
  for (const auto& ch : c.channels) channels += ch.count;
  std::printf("channels:   %d\n", channels);
  std::printf("frames:     %d\n", m.frames);
  std::printf("frame rate: %.3f fps (frame time %.6f s)\n", m.fps(), m.frame_time);
  std::printf("duration:   %.3f s\n", m.duration());
  std::printf("units:      %s (%g m per unit%s)\n", c.units.name.c_str(), c.units.metres_per_unit, c.units_detected ? ", detected" : "");
  std::printf("hierarchy:\n");
  std::vector<int> depth(size_t(m.joints()), 0);
  for (int j = 0; j < m.joints(); ++j) {
    if (j) depth[j] = depth[m.skeleton.parents[j]] + 1;
    std::printf("  %3d %*s%-*s %s\n", j, 2 * depth[j], "", std::max(1, 24 - 2 * depth[j]), m.skeleton.names[j].c_str(),
                c.channels[j].describe().c_str());
  }
  printHumanoid(m, file, map_file);
  SkeletonMap map;
  if (!profile_name.empty()) {
    ProfileMatch pm = matchProfile(findProfile(profile_name), m.skeleton, &map);
    if (!pm.ok) fail(file + ": skeleton does not fit profile '" + profile_name + "': " + pm.describe());
    std::printf("profile:    %s (given)\n", map.profile.name.c_str());
  } else {
    std::vector<ProfileMatch> all;
    int found = detectProfile(m.skeleton, &map, &all);
    if (found < 0) {
      std::printf("profile:    none of the built-in profiles fits:\n");
      for (size_t i = 0; i < all.size(); ++i) std::printf("  %-8s %s\n", builtinProfiles()[i].name.c_str(), all[i].describe().c_str());
      std::printf("            write a profile (see 'mocha profile show bandai') and pass --profile FILE\n");
      return;
    }
    std::printf("profile:    %s (detected)\n", map.profile.name.c_str());
  }
  std::printf("network joints: %d", map.joints());
  const auto parts = map.partJoints();
  for (int p = 0; p < kBodyParts; ++p) {
    std::printf("%s %s:", p ? ";" : " (", bodyPartName(map.profile.parts[p].part));
    for (int j : parts[p]) std::printf(" %s", map.skeleton.names[j].c_str());
  }
  std::printf(")\n");
  Motion net = extractMotion(m, map);
  std::printf("mirror frames (image of each local axis): %s\n", detectMirrorFrames(map, {&net}).describe(map.skeleton).c_str());
  printMotionLook(net, map);
}

void convert(const std::string& file, const std::string& out, double fps, double scale, const std::string& units,
             const std::string& out_units) {
  refuseOverwritingInput(out, "-o", file);
  checkWritable(out);
  BvhClip c = readBvh(file, readOptions(units));
  Motion m = c.motion;
  if (fps > 0) m = resampleMotion(m, fps);
  if (scale != 1.0) {
    if (!(scale > 0)) fail("--scale must be positive");
    for (auto& o : m.skeleton.offsets) o *= scale;
    for (auto& o : m.skeleton.end_sites) o *= scale;
    for (auto& p : m.positions) p *= scale;
  }
  BvhWriteOptions wo;
  wo.metres_per_unit = c.units.metres_per_unit;
  if (!out_units.empty()) {
    BvhUnits u;
    if (!parseUnits(out_units, u) || u.metres_per_unit <= 0) fail("--out-units: '" + out_units + "' is not one of m, cm, mm, inch, cmu or a number");
    wo.metres_per_unit = u.metres_per_unit;
  }
  writeBvh(out, m, &c.channels, wo);
  std::printf("wrote %s: %d frames at %.3f fps, %d joints\n", out.c_str(), m.frames, m.fps(), m.joints());
}

}  // namespace

void addBvhCommands(CLI::App& app) {
  auto* bvh = app.add_subcommand("bvh", "Inspect and convert BVH files");
  bvh->require_subcommand(1);

  struct InfoArgs {
    std::string file, units = "auto", profile, map;
  };
  auto ia = std::make_shared<InfoArgs>();
  auto* inf = bvh->add_subcommand("info", "Print joints, channels, frames, frame rate, duration, the humanoid roles and the detected profile");
  inf->add_option("file", ia->file, "BVH file")->required();
  inf->add_option("--units", ia->units, "File units: auto, m, cm, mm, inch, cmu or metres per unit")->capture_default_str();
  inf->add_option("--profile", ia->profile, "Skeleton profile to check (built-in name or JSON file); default: detect");
  inf->add_option("--map", ia->map, "Humanoid roles to override (JSON: {\"roles\": {\"left_hand\": \"JointName\", ...}})");
  inf->callback([ia] { info(ia->file, ia->units, ia->profile, ia->map); });

  struct ConvertArgs {
    std::string file, out, units = "auto", out_units;
    double fps = 0, scale = 1.0;
  };
  auto ca = std::make_shared<ConvertArgs>();
  auto* conv = bvh->add_subcommand("convert", "Re-export a BVH file, optionally resampled and rescaled");
  conv->add_option("file", ca->file, "BVH file")->required();
  conv->add_option("-o,--output", ca->out, "Output BVH file")->required();
  conv->add_option("--fps", ca->fps, "Resample to this frame rate (positions linear, rotations slerp)")->check(RealIn(0.1, 10000));
  conv->add_option("--scale", ca->scale, "Multiply every length (bones and root motion) by this factor")->check(RealIn(1e-6, 1e6));
  conv->add_option("--units", ca->units, "Input units: auto, m, cm, mm, inch, cmu or metres per unit")->capture_default_str();
  conv->add_option("--out-units", ca->out_units, "Output units (default: the input's)");
  conv->callback([ca] { convert(ca->file, ca->out, ca->fps, ca->scale, ca->units, ca->out_units); });
}

void addProfileCommands(CLI::App& app) {
  auto* prof = app.add_subcommand("profile", "Skeleton profiles (joint roles for the networks)");
  prof->require_subcommand(1);
  auto* list = prof->add_subcommand("list", "List the built-in profiles");
  list->callback([] {
    for (const auto& p : builtinProfiles()) std::printf("%-8s %2zu joints  %s\n", p.name.c_str(), p.namedJoints().size(), p.description.c_str());
  });
  auto name = std::make_shared<std::string>();
  auto* show = prof->add_subcommand("show", "Print a profile as JSON (a starting point for your own)");
  show->add_option("name", *name, "Built-in name or JSON file")->required();
  show->callback([name] { std::printf("%s\n", findProfile(*name).toJson().c_str()); });
}

}  // namespace mocha::cli
