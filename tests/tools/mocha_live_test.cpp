// mocha live as a user runs it, on 127.0.0.1 only.
#include <gtest/gtest.h>

#include <string>

#include "mocha/format/bvh.h"
#include "mocha/live/udp.h"
#include "mocha/live/vmc.h"
#include "mocha/live/vmc_rig.h"
#include "mocha/format/model_bundle.h"
#include "mocha/format/network_motion.h"

#include <filesystem>
#include "test_util.h"

namespace mocha {
namespace {

test::CommandResult run(const std::string& args) { return test::runCommand(std::string(MOCHA_TOOL_PATH) + " " + args); }

TEST(CliLive, SendReplaysABvhAsVmcFrames) {
  const std::string dir = test::tempDir("live-send"), clip = dir + "/walk.bvh";
  writeBvh(clip, test::syntheticMotion(test::mochaSkeleton(), 12, 100, 2), nullptr);
  live::UdpSocket rx({"127.0.0.1", 0});
  const test::CommandResult r = run("live send " + clip + " --to vmc://127.0.0.1:" + std::to_string(rx.port()) + " -q");
  ASSERT_EQ(r.code, 0) << r.output;
  char buf[65536];
  int frames = 0;
  live::VmcFrame f;
  live::VmcCounts c;
  double last_time = -1;
  for (long n; (n = rx.receive(buf, sizeof buf, 200)) > 0;) {
    ASSERT_TRUE(live::readVmcDatagram(buf, size_t(n), f, c));
    EXPECT_GT(f.time, last_time);  // the sender's clock runs forward
    last_time = f.time;
    ++frames;
  }
  EXPECT_EQ(frames, 12);  // loopback loses nothing this small
  EXPECT_EQ(c.malformed + c.bad_arguments + c.unknown_addresses, 0);
  EXPECT_EQ(f.bones.size(), 21u);
  EXPECT_NE(f.bone("LeftUpperArm"), nullptr);
  EXPECT_NEAR(last_time, 11 * 0.01, 1e-4);
}

TEST(CliLive, SendRefusesWhatItCannotSend) {
  const std::string dir = test::tempDir("live-bad"), clip = dir + "/walk.bvh";
  writeBvh(clip, test::syntheticMotion(test::mochaSkeleton(), 3, 30, 2), nullptr);
  for (const auto& [to, needle] : {std::pair{"vmc://127.0.0.1", "no HOST:PORT"}, std::pair{"vmc://127.0.0.1:70000", "not 1-65535"},
                                   std::pair{"mxtp://127.0.0.1:9763", "only vmc://"}}) {
    const test::CommandResult r = run("live send " + clip + " --to " + to + " -q");
    EXPECT_EQ(r.code, 1) << to;
    EXPECT_NE(r.output.find(needle), std::string::npos) << r.output;
  }
  const test::CommandResult r = run("live send " + dir + "/missing.bvh -q");
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.output.find("missing.bvh"), std::string::npos) << r.output;
}

TEST(CliLive, AXiaClipThroughVmcReachesTheModelAsTheFileDoes) {
  // The clip's VMC bones, as a receiver rebuilds them, retargeted onto the shipped model's
  // skeleton: the same network motion as `characterize` gets from the file.
  const std::string clip = test::datasetsDir() + "/xia-subset/data/neutral_01_000.bvh", model_path = std::string(MOCHA_SOURCE_DIR) + "/models/mocha-cpu.mocha";
  if (test::datasetsDir().empty() || !std::filesystem::exists(clip) || !std::filesystem::exists(model_path)) GTEST_SKIP() << "needs xia-subset and the shipped model: skipped";
  const ModelBundle model = readModelBundle(model_path);
  const ModelInput direct = loadModelInput(clip, model);
  const Motion& m = direct.clip.motion;
  const live::VmcPoser poser(direct.rig);
  live::VmcFrame received;
  live::VmcCounts counts;
  Motion vm;
  for (int f = 0; f < m.frames; ++f) {
    const std::string d = live::encodeVmcFrame(poser.frame(m, f));
    ASSERT_TRUE(live::readVmcDatagram(d.data(), d.size(), received, counts));
    if (f == 0) {
      vm.skeleton = live::vmcSkeleton(received);
      vm.frame_time = m.frame_time;
      vm.resize(m.frames);
    }
    live::vmcPose(received, vm.skeleton, &vm.rotations[size_t(f) * vm.joints()], &vm.positions[size_t(f) * vm.joints()]);
  }
  const HumanoidRig vmc{vm.skeleton, mapHumanoid(vm.skeleton, "vmc"), {}};
  const Motion net = Retarget(vmc, modelRig(model, model.skeleton)).apply(vm);
  double worst_deg = 0, worst_mm = 0;
  std::vector<Vec3> p0, p1;
  std::vector<Quat> q0, q1;
  for (int f = 0; f < m.frames; f += 5) {
    forwardKinematics(direct.net, f, p0, q0);
    forwardKinematics(net, f, p1, q1);
    for (int j = 0; j < net.joints(); ++j) {
      worst_deg = std::max(worst_deg, radToDeg(angleBetween(q0[size_t(j)], q1[size_t(j)])));
      worst_mm = std::max(worst_mm, 1000 * length(p0[size_t(j)] - p1[size_t(j)]));
    }
  }
  std::printf("through VMC: %.3g deg, %.3g mm from the file's\n", worst_deg, worst_mm);
  EXPECT_LT(worst_deg, 0.05);
  EXPECT_LT(worst_mm, 1.0);
}

}  // namespace
}  // namespace mocha
