// The mocha command-line tool as a user runs it: exit codes, messages, files left behind.
#include <gtest/gtest.h>

#include <sys/stat.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>

#include "mocha/core/file.h"
#include "mocha/format/bvh.h"
#include "data_fixtures.h"
#include "test_util.h"

namespace mocha {
namespace {

test::CommandResult run(const std::string& args) { return test::runCommand(std::string(MOCHA_TOOL_PATH) + " " + args); }

bool contains(const std::string& s, const std::string& needle) { return s.find(needle) != std::string::npos; }

TEST(Cli, BvhInfoPrintsTheDetectedProfile) {
  const std::string dir = test::tempDir("cli");
  writeBvh(dir + "/walk.bvh", test::syntheticMotion(test::mochaSkeleton(), 61, 60), nullptr, {});
  test::CommandResult r = run("bvh info " + dir + "/walk.bvh");
  EXPECT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, "joints:     24")) << r.output;
  EXPECT_TRUE(contains(r.output, "frames:     61"));
  EXPECT_TRUE(contains(r.output, "frame rate: 60.000 fps"));
  EXPECT_TRUE(contains(r.output, "duration:   1.000 s"));
  EXPECT_TRUE(contains(r.output, "profile:    mocha24 (detected)"));
}

// The motion line: the hips' path and speed, the toes' height, the sliding and the jerk.
TEST(Cli, BvhInfoPrintsWhatTheMotionDoes) {
  const std::string dir = test::tempDir("cli");
  Motion m = test::syntheticMotion(test::mochaSkeleton(), 61, 60);
  const Vec3 start = m.position(0, 0);
  for (int f = 0; f < m.frames; ++f) {  // the rest pose, gliding at 1 m/s along x
    for (int j = 0; j < m.joints(); ++j) m.rotation(f, j) = Quat{};
    m.position(f, 0) = start + Vec3{f / 60.0, 0, 0};
  }
  writeBvh(dir + "/glide.bvh", m, nullptr, {});
  const test::CommandResult r = run("bvh info " + dir + "/glide.bvh");
  EXPECT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, "motion:     hips path 1.00 m (1.00 m/s)")) << r.output;
  // Gliding at 1 m/s, a toe near its lowest is always sliding, the planted one at the glide's speed.
  EXPECT_TRUE(contains(r.output, "skate 100.0 % of frames")) << r.output;
  EXPECT_TRUE(contains(r.output, "horizontal speed 1.000 m/s (75th percentile 1.000)")) << r.output;
}

TEST(Cli, BvhInfoSaysWhichRolesAreMissing) {
  const std::string dir = test::tempDir("cli");
  Skeleton sk = test::mochaSkeleton();
  sk.names[15] = "Skull";
  writeBvh(dir + "/odd.bvh", test::syntheticMotion(sk, 5, 30), nullptr, {});
  test::CommandResult r = run("bvh info " + dir + "/odd.bvh");
  EXPECT_EQ(r.code, 0);
  EXPECT_TRUE(contains(r.output, "none of the built-in profiles fits")) << r.output;
  EXPECT_TRUE(contains(r.output, "missing joints: Head")) << r.output;
}

TEST(Cli, BadInputFailsCleanly) {
  const std::string dir = test::tempDir("cli");
  std::ofstream(dir + "/bad.bvh") << "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n}\nMOTION\nFrames: 2\nFrame Time: 0.033\n1 2 3 4 5 6\n1 2 3 4 x 6\n";
  test::CommandResult r = run("bvh info " + dir + "/bad.bvh");
  EXPECT_EQ(r.code, 1);
  EXPECT_TRUE(contains(r.output, dir + "/bad.bvh:11: value 5 of frame 2 is not a number: 'x'")) << r.output;
  // Convert of a bad file leaves no output.
  r = run("bvh convert " + dir + "/bad.bvh -o " + dir + "/out.bvh");
  EXPECT_EQ(r.code, 1);
  EXPECT_FALSE(std::filesystem::exists(dir + "/out.bvh"));
  // Unknown flags and missing arguments are usage errors.
  r = run("bvh info --frobnicate " + dir + "/bad.bvh");
  EXPECT_NE(r.code, 0);
  EXPECT_TRUE(contains(r.output, "frobnicate")) << r.output;
  r = run("bvh convert " + dir + "/bad.bvh");
  EXPECT_NE(r.code, 0);
  EXPECT_TRUE(contains(r.output, "--output")) << r.output;
  r = run("bvh info " + dir + "/missing.bvh");
  EXPECT_EQ(r.code, 1);
  EXPECT_TRUE(contains(r.output, "missing.bvh: cannot open")) << r.output;
}

// Every command, found from the tool's own help (subcommands inside subcommands too).
std::vector<std::string> allCommands(const std::string& prefix = "") {
  std::vector<std::string> out;
  const std::string help = run(prefix + " --help").output;
  const size_t at = help.find("Subcommands:");
  if (at == std::string::npos) return {prefix};
  std::istringstream lines(help.substr(at));
  std::string line;
  std::getline(lines, line);
  std::smatch m;
  while (std::getline(lines, line))
    if (std::regex_match(line, m, std::regex(R"(\s+([a-z0-9-]+)\s.*)"))) {
      for (const auto& c : allCommands(prefix + (prefix.empty() ? "" : " ") + m[1].str())) out.push_back(c);
    }
  return out;
}

// The numeric-option class: every numeric option of every command states its range in --help and
// refuses a bad number with a message naming the option and the rule (CLI11's own checks let NaN
// through and wrap "-1" into an unsigned seed).
TEST(Cli, EveryNumericOptionRefusesNaNInfinityAndOverflow) {
  const std::vector<std::string> commands = allCommands();
  ASSERT_GE(commands.size(), 10u);
  int options = 0;
  for (const std::string& command : commands) {
    const std::string help = run(command + " --help").output;
    std::istringstream lines(help);
    std::string line;
    std::smatch m;
    while (std::getline(lines, line)) {
      if (!std::regex_search(line, m, std::regex(R"(^\s+(?:-\w,)?(--[a-z0-9-]+) (FLOAT|INT|UINT)(:\S+)?)"))) continue;
      const std::string flag = m[1].str();
      ++options;
      EXPECT_TRUE(m[3].matched) << command << " " << flag << " has no stated range: " << line;
      // One bad value each, end to end (tests/tools/options_test.cpp covers every kind of bad
      // text against the validators themselves).
      const char* bad = m[2].str() == "FLOAT" ? "nan" : "99999999999999999999999";
      const test::CommandResult r = run(command + " " + flag + " " + bad);
      EXPECT_NE(r.code, 0) << command << " " << flag << " " << bad << " was accepted:\n" << r.output;
      EXPECT_TRUE(contains(r.output, flag + ": must be")) << command << " " << flag << " " << bad << ":\n" << r.output;
    }
  }
  EXPECT_GE(options, 30) << "numeric options found in the help";
  // The message states the real rule.
  test::CommandResult r = run("characterize in.bvh --character x -o o.bvh --seed -1");
  EXPECT_TRUE(contains(r.output, "--seed: must be a whole number from 0 to 18446744073709551615, not '-1'")) << r.output;
  r = run("characterize in.bvh --character x -o o.bvh --smooth nan");
  EXPECT_TRUE(contains(r.output, "--smooth: must be a number from 0 to 2, not 'nan'")) << r.output;
}

// The path classes, end to end: outputs onto devices are written through (the device stays),
// an output that is the input (also through a link) is refused naming both, and inputs that are
// not regular files (a device, a FIFO, a folder) are refused at once by name.
TEST(Cli, PathsAreCheckedForWhatTheyAre) {
  const std::string dir = test::tempDir("cli-paths");
  Motion m = test::syntheticMotion(test::mochaSkeleton(), 20, 30);
  const std::string in = dir + "/in.bvh";
  writeBvh(in, m, nullptr, {});
  const std::string original = readFile(in);
  if (pathKind("/dev/null") == PathKind::CharDevice) {
    test::CommandResult r = run("bvh convert " + in + " -o /dev/null");
    EXPECT_EQ(r.code, 0) << r.output;
    EXPECT_EQ(pathKind("/dev/null"), PathKind::CharDevice);
  }
  std::filesystem::create_symlink(in, dir + "/link.bvh");
  for (const std::string& out : {in, dir + "/link.bvh", dir + "/./in.bvh"}) {
    test::CommandResult r = run("bvh convert " + in + " -o " + out);
    EXPECT_EQ(r.code, 1) << r.output;
    EXPECT_TRUE(contains(r.output, "-o " + out + " is the input " + in)) << r.output;
  }
  EXPECT_EQ(readFile(in), original);
  const std::string fifo = dir + "/fifo";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  for (const std::string& bad : {fifo, dir, std::string("/dev/zero")}) {
    if (pathKind(bad) == PathKind::Missing) continue;
    test::CommandResult r = run("bvh info " + bad);
    EXPECT_EQ(r.code, 1) << r.output;
    EXPECT_TRUE(contains(r.output, bad + ": is ")) << r.output;
    EXPECT_TRUE(contains(r.output, "not a")) << r.output;
  }
  test::CommandResult r = run("bvh convert " + in + " -o " + dir);
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_TRUE(contains(r.output, dir + ": is a folder")) << r.output;
}

TEST(Cli, BvhConvertResamplesAndRescales) {
  const std::string dir = test::tempDir("cli");
  Motion m = test::syntheticMotion(test::mochaSkeleton(), 31, 30);
  writeBvh(dir + "/in.bvh", m, nullptr, {});
  test::CommandResult r = run("bvh convert " + dir + "/in.bvh -o " + dir + "/out.bvh --fps 60 --scale 2 --out-units m");
  ASSERT_EQ(r.code, 0) << r.output;
  BvhClip c = readBvh(dir + "/out.bvh", {1.0});
  EXPECT_EQ(c.motion.frames, 61);
  EXPECT_NEAR(c.motion.fps(), 60, 1e-6);
  EXPECT_NEAR(c.motion.skeleton.offsets[2].y, 2 * m.skeleton.offsets[2].y, 1e-6);
  // An output path that cannot be written is an error, not a crash.
  r = run("bvh convert " + dir + "/in.bvh -o /nonexistent-dir/out.bvh");
  EXPECT_EQ(r.code, 1);
  EXPECT_TRUE(contains(r.output, "/nonexistent-dir/out.bvh: the output folder does not exist")) << r.output;
  r = run("bvh convert " + dir + "/in.bvh -o " + dir + "/o.bvh --fps -3");
  EXPECT_NE(r.code, 0);
}

TEST(Cli, DatasetBuildAndInfo) {
  const std::string data = test::makeBandaiLikeDataset("toy", {"walk"}, {"normal", "sad"}, 2, 90);
  const std::string dir = test::tempDir("cli");
  test::CommandResult r = run("dataset info " + data);
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, "clips:   4")) << r.output;
  r = run("dataset build -q --data " + data + " -o " + dir + "/toy.mdc --fps 30 --window 30");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, "wrote " + dir + "/toy.mdc: 8 entries")) << r.output;
  r = run("dataset build -q --data " + data + " -o " + dir + "/toy.mdc --fps 30 --window 30");
  EXPECT_TRUE(contains(r.output, "up to date")) << r.output;
  r = run("dataset info " + dir + "/toy.mdc");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, "profile:  mocha24")) << r.output;
  EXPECT_TRUE(contains(r.output, "entries:  8")) << r.output;
  // A corrupt cache is named and rejected.
  std::string bytes = readFile(dir + "/toy.mdc");
  writeFileAtomic(dir + "/cut.mdc", bytes.substr(0, bytes.size() - 100));
  r = run("dataset info " + dir + "/cut.mdc");
  EXPECT_EQ(r.code, 1);
  EXPECT_TRUE(contains(r.output, dir + "/cut.mdc: ")) << r.output;
  r = run("dataset build --data " + data + " -o " + dir + "/x.mdc --reference sideways");
  EXPECT_EQ(r.code, 1);
  EXPECT_TRUE(contains(r.output, "--reference")) << r.output;
  EXPECT_FALSE(std::filesystem::exists(dir + "/x.mdc"));
}

}  // namespace
}  // namespace mocha
