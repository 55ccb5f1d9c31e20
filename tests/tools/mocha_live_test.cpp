// mocha live as a user runs it, on 127.0.0.1 only.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "mocha/format/bvh.h"
#include "mocha/live/udp.h"
#include "mocha/live/vmc.h"
#include "mocha/live/vmc_rig.h"
#include "mocha/format/model_bundle.h"
#include "mocha/format/network_motion.h"

#include <chrono>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <thread>

#include "mocha/core/file.h"
#include "mocha/live/mxtp.h"
#include "model_fixtures.h"
#include "test_util.h"

namespace mocha {
namespace {

test::CommandResult run(const std::string& args) { return test::runCommand(std::string(MOCHA_TOOL_PATH) + " " + args); }

// A free UDP port on 127.0.0.1 (bound, read, released).
int freePort() {
  live::UdpSocket s({"127.0.0.1", 0});
  return s.port();
}

// `mocha live ARGS` in the background; its output and exit code in `dir`.
struct Background {
  std::string dir;
  int pid = 0;
  Background(const std::string& d, const std::string& args) : dir(d) {
    const std::string cmd = "(" + std::string(MOCHA_TOOL_PATH) + " live " + args + " > " + dir + "/out.txt 2>&1 & echo $! > " + dir +
                            "/pid; wait $!; echo $? > " + dir + "/rc) > /dev/null 2>&1 &";
    EXPECT_EQ(std::system(cmd.c_str()), 0);
    for (int k = 0; k < 100 && !pid; ++k) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
      std::ifstream f(dir + "/pid");
      f >> pid;
    }
  }
  // Waits for "listening on" (the model loaded, the sockets bound).
  bool ready(double seconds = 60) {
    for (double t = 0; t < seconds; t += 0.05) {
      if (output().find("listening on") != std::string::npos) return true;
      if (std::filesystem::exists(dir + "/rc")) return false;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return false;
  }
  std::string output() const {
    std::ifstream f(dir + "/out.txt");
    std::stringstream ss;
    ss << f.rdbuf();
    return ss.str();
  }
  // The exit code (-1: still running after `seconds`).
  int wait(double seconds = 60) {
    for (double t = 0; t < seconds; t += 0.05) {
      std::ifstream f(dir + "/rc");
      int rc;
      if (f >> rc) return rc;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return -1;
  }
  void interrupt() { ::kill(pid, SIGINT); }
  ~Background() {
    if (wait(0.01) < 0 && pid) ::kill(pid, SIGKILL);
  }
};

// The VMC frames that came to `rx` until it was silent for `quiet_ms`.
std::vector<live::VmcFrame> receiveFrames(live::UdpSocket& rx, int quiet_ms, live::VmcCounts& counts) {
  std::vector<live::VmcFrame> out;
  std::vector<char> buf(65536);
  for (long n; (n = rx.receive(buf.data(), buf.size(), quiet_ms)) > 0;) {
    live::VmcFrame f;
    if (live::readVmcDatagram(buf.data(), size_t(n), f, counts)) out.push_back(f);
  }
  return out;
}

// The number after `key` on the last line of `text` that starts with `line` ("out 123" of the
// final status of "performer1"), or -1.
long long countAfter(const std::string& text, const std::string& key, const std::string& line = "performer1 ") {
  const size_t from = text.rfind("\n" + line);
  if (from == std::string::npos) return -1;
  const std::string l = text.substr(from + 1, text.find('\n', from + 1) - from - 1);
  const size_t at = l.find(" " + key + " ");
  return at == std::string::npos ? -1 : std::atoll(l.c_str() + at + key.size() + 2);
}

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
                                   std::pair{"osc://127.0.0.1:9763", "the streams sent are"}}) {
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
  const Motion net = ContactRetarget(vmc, modelRig(model, model.skeleton), vm.fps(), modelContacts(model)).apply(vm);  // as the performer
  // The file's input also stands on the model's floor (modelFloor: measured over the whole clip,
  // which a stream does not have up front): the same up to one vertical shift.
  double worst_deg = 0, worst_mm = 0, legs_deg = 0, legs_mm = 0;
  // The legs: the retarget holds the toes the source plants, judged on each rig's own toes, and
  // the VMC rig's toe joint stands 1-2 cm from the CMU rig's (6 of the 654 toe-frames are judged
  // otherwise, at the contact speed's edge).
  const HumanoidRig net_rig = modelRig(model, model.skeleton);
  std::vector<bool> leg(size_t(net.joints()), false);
  using R = HumanoidRole;
  for (R r : {R::LeftUpperLeg, R::LeftLowerLeg, R::LeftFoot, R::LeftToes, R::RightUpperLeg, R::RightLowerLeg, R::RightFoot, R::RightToes})
    if (net_rig.map[r] >= 0) leg[size_t(net_rig.map[r])] = true;
  std::vector<Vec3> p0, p1;
  std::vector<Quat> q0, q1;
  forwardKinematics(direct.net, 0, p0, q0);
  forwardKinematics(net, 0, p1, q1);
  const Vec3 shift = p0[0] - p1[0];
  EXPECT_LT(std::hypot(shift.x, shift.z), 1e-4);
  if (!std::isfinite(modelFloor(model))) {
    EXPECT_LT(std::abs(shift.y), 1e-4);
  }
  for (int f = 0; f < m.frames; f += 5) {
    forwardKinematics(direct.net, f, p0, q0);
    forwardKinematics(net, f, p1, q1);
    for (int j = 0; j < net.joints(); ++j) {
      double& deg = leg[size_t(j)] ? legs_deg : worst_deg;
      double& mm = leg[size_t(j)] ? legs_mm : worst_mm;
      deg = std::max(deg, radToDeg(angleBetween(q0[size_t(j)], q1[size_t(j)])));
      mm = std::max(mm, 1000 * length(p0[size_t(j)] - shift - p1[size_t(j)]));
    }
  }
  std::printf("through VMC: %.3g deg, %.3g mm from the file's (its floor %.1f mm higher); the legs %.3g deg, %.3g mm\n", worst_deg, worst_mm,
              1000 * shift.y, legs_deg, legs_mm);
  EXPECT_LT(worst_deg, 0.05);
  EXPECT_LT(worst_mm, 1.0);
  EXPECT_LT(legs_deg, 3.0);
  EXPECT_LT(legs_mm, 15.0);
}

TEST(CliLive, AVmcStreamIsCharacterizedFrameByFrameSentOnAndRecorded) {
  const std::string dir = test::tempDir("live-run"), clip = dir + "/walk.bvh", rec = dir + "/rec";
  writeBvh(clip, test::syntheticMotion(test::mochaSkeleton(), 90, 30, 3), nullptr);
  live::UdpSocket rx({"127.0.0.1", 0});
  rx.setReceiveBuffer(4 << 20);  // read only after the sender is done
  const int in = freePort();
  Background live(dir, "--in vmc://127.0.0.1:" + std::to_string(in) + " --out vmc://127.0.0.1:" + std::to_string(rx.port()) + " --model " +
                           test::toyCharacterBundle() + " --character proud --silence 0.5 --record " + rec + " --duration 20 --threads 1");
  ASSERT_TRUE(live.ready()) << live.output();
  const test::CommandResult sent = run("live send " + clip + " --to vmc://127.0.0.1:" + std::to_string(in) + " -q");
  ASSERT_EQ(sent.code, 0) << sent.output;
  live::VmcCounts counts;
  const std::vector<live::VmcFrame> got = receiveFrames(rx, 1500, counts);
  live.interrupt();  // Ctrl-C: a clean stop
  ASSERT_EQ(live.wait(), 0) << live.output();
  const std::string out = live.output();
  // 90 frames in; 10 measure the rate; the 80 others out, then half a second held (15).
  EXPECT_EQ(countAfter(out, "in"), 90) << out;
  EXPECT_EQ(countAfter(out, "out"), 95) << out;
  EXPECT_EQ(countAfter(out, "held"), 15) << out;
  EXPECT_NE(out.find("30 Hz"), std::string::npos) << out;
  EXPECT_NE(out.find("latency p50"), std::string::npos) << out;
  ASSERT_EQ(got.size(), 95u) << out;
  EXPECT_EQ(counts.malformed + counts.bad_arguments, 0);
  for (const live::VmcFrame& f : got) {
    EXPECT_GE(f.bones.size(), 15u);  // the character's humanoid bones, Unity's names
    ASSERT_NE(f.bone("Hips"), nullptr);
    EXPECT_TRUE(std::isfinite(f.bone("Hips")->position.y));
  }
  EXPECT_NEAR(got.back().time - got.front().time, 94 / 30.0, 1e-3);  // the stream's clock: one slot a frame
  // The recordings: input on the sender's (VMC) rig, output on the character's, frame for frame.
  const BvhClip ri = readBvh(rec + "/performer1-input.bvh"), ro = readBvh(rec + "/performer1-output.bvh");
  EXPECT_EQ(ri.motion.frames, 95);
  EXPECT_EQ(ro.motion.frames, 95);
  EXPECT_NEAR(ri.motion.fps(), 30, 1e-6);
  EXPECT_NE(ri.motion.skeleton.find("LeftUpperArm"), -1);
  EXPECT_EQ(ro.motion.joints(), readModelBundle(test::toyCharacterBundle()).skeleton.size());
}

// Without foot IK: with it (the default) both paths lock the legs, but a toe whose speed sits on
// the contact threshold can be locked a frame apart after VMC's float32 bones (the toy's random
// motion: 15 of 60 frames, up to 2.4 degrees).
TEST(CliLive, TheLiveOutputIsTheFilesOutput) {
  // The same clip characterized from its file and from its VMC stream (at its rate, nothing lost):
  // the recorded live output is `mocha characterize`'s, frame for frame, within float32 on the wire.
  // The root without the speed ratio: this synthetic clip's hips move near its threshold
  // (min_hip_speed), where float32 on the wire can tip a frame's ratio one way or the other.
  const std::string dir = test::tempDir("live-parity"), clip = dir + "/walk.bvh", rec = dir + "/rec";
  writeBvh(clip, test::syntheticMotion(test::mochaSkeleton(), 60, 30, 12), nullptr);
  live::UdpSocket rx({"127.0.0.1", 0});
  rx.setReceiveBuffer(4 << 20);
  const int in = freePort();
  const std::string model = test::toyCharacterBundle();
  Background live(dir, "--in vmc://127.0.0.1:" + std::to_string(in) + " --out vmc://127.0.0.1:" + std::to_string(rx.port()) + " --model " + model +
                           " --character proud --root none --no-foot-ik --rate 30 --silence 0.05 --record " + rec + " --duration 20 --threads 1");
  ASSERT_TRUE(live.ready()) << live.output();
  ASSERT_EQ(run("live send " + clip + " --to vmc://127.0.0.1:" + std::to_string(in) + " -q").code, 0);
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  live.interrupt();
  ASSERT_EQ(live.wait(), 0) << live.output();
  ASSERT_NE(live.output().find("(lost 0)"), std::string::npos) << live.output();  // nothing lost on the way
  const test::CommandResult file = run("characterize " + clip + " --model " + model + " --character proud --root none --no-foot-ik -o " + dir + "/file.bvh -q --threads 1");
  ASSERT_EQ(file.code, 0) << file.output;
  const BvhClip a = readBvh(rec + "/performer1-output.bvh", BvhReadOptions{0.01}), b = readBvh(dir + "/file.bvh", BvhReadOptions{0.01});
  ASSERT_GE(a.motion.frames, 60);  // and the held ones after
  ASSERT_EQ(b.motion.frames, 60);
  ASSERT_EQ(a.motion.joints(), b.motion.joints());
  double worst_deg = 0, worst_mm = 0;
  for (int f = 0; f < 60; ++f)
    for (int j = 0; j < a.motion.joints(); ++j) {
      worst_deg = std::max(worst_deg, radToDeg(angleBetween(a.motion.rotation(f, j), b.motion.rotation(f, j))));
      if (j == 0) worst_mm = std::max(worst_mm, 1000 * length(a.motion.position(f, 0) - b.motion.position(f, 0)));
    }
  std::printf("live against the file: %.3g deg, hips %.3g mm at most (frame 0: %.3g mm, 30: %.3g, 59: %.3g)\n", worst_deg, worst_mm,
              1000 * length(a.motion.position(0, 0) - b.motion.position(0, 0)), 1000 * length(a.motion.position(30, 0) - b.motion.position(30, 0)),
              1000 * length(a.motion.position(59, 0) - b.motion.position(59, 0)));
  EXPECT_LT(worst_deg, 0.05);
  EXPECT_LT(worst_mm, 0.5);
}

TEST(CliLive, AnXsensStreamComesOutAsVmc) {
  const std::string dir = test::tempDir("live-mxtp"), clip = dir + "/walk.bvh";
  writeBvh(clip, test::syntheticMotion(test::mochaSkeleton(), 40, 30, 5), nullptr);
  live::UdpSocket rx({"127.0.0.1", 0});
  rx.setReceiveBuffer(4 << 20);  // read only after the sender is done
  const int in = freePort();
  Background live(dir, "--in mxtp://127.0.0.1:" + std::to_string(in) + " --out vmc://127.0.0.1:" + std::to_string(rx.port()) + " --model " +
                           test::toyCharacterBundle() + " --character giant --silence 0.2 --rate 30 --duration 20 --threads 1 --status");
  ASSERT_TRUE(live.ready()) << live.output();
  const test::CommandResult sent = run("live send " + clip + " --to mxtp://127.0.0.1:" + std::to_string(in) + " --character-id 3 -q");
  ASSERT_EQ(sent.code, 0) << sent.output;
  live::VmcCounts counts;
  const std::vector<live::VmcFrame> got = receiveFrames(rx, 1000, counts);
  live.interrupt();
  ASSERT_EQ(live.wait(), 0) << live.output();
  const std::string out = live.output();
  EXPECT_EQ(countAfter(out, "in"), 40) << out;  // --rate given: no frame spent measuring
  EXPECT_EQ(got.size(), size_t(40 + 6)) << out;  // and 0.2 s held
  EXPECT_NE(out.find("(giant)"), std::string::npos) << out;
  EXPECT_EQ(countAfter(out, "malformed", "mxtp://"), 0) << out;
}

TEST(CliLive, TenThousandHostileDatagramsNeverStopTheStream) {
  // Random bytes, mutated VMC bundles and MXTP datagrams, truncations and a sender that restarts,
  // at full speed beside a real stream: the command keeps characterizing, counts what it refused,
  // and stops cleanly.
  const std::string dir = test::tempDir("live-fuzz"), clip = dir + "/walk.bvh";
  const Motion m = test::syntheticMotion(test::mochaSkeleton(), 60, 30, 6);
  writeBvh(clip, m, nullptr);
  live::UdpSocket rx({"127.0.0.1", 0});
  rx.setReceiveBuffer(4 << 20);
  const int vmc_in = freePort(), mxtp_in = freePort();
  Background live(dir, "--in vmc://127.0.0.1:" + std::to_string(vmc_in) + " --in mxtp://127.0.0.1:" + std::to_string(mxtp_in) +
                           " --out vmc://127.0.0.1:" + std::to_string(rx.port()) + " --model " + test::toyCharacterBundle() +
                           " --character proud --rate 30 --duration 60 --threads 1");
  ASSERT_TRUE(live.ready()) << live.output();
  const HumanoidRig rig{m.skeleton, mapHumanoid(m.skeleton, "test"), {}};
  const live::VmcPoser poser(rig);
  const std::string good_vmc = live::encodeVmcFrame(poser.frame(m, 0));
  live::MxtpPose pose;
  for (auto& s : pose.segments) s.present = true;
  const std::string good_mxtp = live::encodeMxtpPose(pose)[0];
  live::UdpSocket tx({"127.0.0.1", 0});
  std::mt19937 rng(11);
  const live::UdpAddress to_vmc{"127.0.0.1", vmc_in}, to_mxtp{"127.0.0.1", mxtp_in};
  for (int k = 0; k < 10000; ++k) {
    std::string d = k % 3 == 0 ? std::string(size_t(rng() % 600), '\0') : (k % 3 == 1 ? good_vmc : good_mxtp);
    for (char& c : d)
      if (k % 3 == 0 || rng() % 50 == 0) c = char(rng());
    if (k % 4 == 0) d.resize(rng() % (d.size() + 1));
    tx.sendTo(k % 2 ? to_vmc : to_mxtp, d.data(), d.size());
    if (k % 100 == 0) {
      // The real stream goes on between them (its clock restarting once).
      live::VmcFrame f = poser.frame(m, (k / 100) % m.frames);
      f.time = (k < 5000 ? k / 100 : k / 100 - 50) / 30.0;
      const std::string e = live::encodeVmcFrame(f);
      tx.sendTo(to_vmc, e.data(), e.size());
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  live.interrupt();
  ASSERT_EQ(live.wait(), 0) << live.output();
  const std::string out = live.output();
  EXPECT_GT(countAfter(out, "malformed", "vmc://"), 100) << out;
  EXPECT_GT(countAfter(out, "malformed", "mxtp://"), 100) << out;
  EXPECT_EQ(out.find("performer2"), std::string::npos) << out;  // no Xsens character was a humanoid
  EXPECT_GT(countAfter(out, "out"), 50) << out;
  EXPECT_EQ(countAfter(out, "restarts"), 1) << out;
  live::VmcCounts counts;
  EXPECT_GT(receiveFrames(rx, 200, counts).size(), 50u) << out;
}

TEST(CliLive, WhatCannotRunIsRefusedBeforeAnythingListens) {
  const std::string model = " --model " + test::toyCharacterBundle();
  const std::string in = " --in vmc://127.0.0.1:" + std::to_string(freePort());
  for (const auto& [args, needle] : {
           std::pair{in + model + " --character proud", "--out"},
           std::pair{in + model + " --out vmc://127.0.0.1:9 --character nobody", "unknown character 'nobody'"},
           std::pair{" --in osc://127.0.0.1:5000" + model + " --out vmc://127.0.0.1:9 --character proud", "the inputs are vmc://"},
           std::pair{in + model + " --out mxtp://127.0.0.1:9 --character proud", "the output is a VMC stream"},
           std::pair{in + model + " --out vmc://127.0.0.1:9 --character proud --rate 5000", "--rate"},
           std::pair{in + model + " --out vmc://127.0.0.1:9 --character proud --method oracle", "--method"},
       }) {
    const test::CommandResult r = run("live" + args + " --duration 1");
    EXPECT_NE(r.code, 0) << args << "\n" << r.output;
    EXPECT_NE(r.output.find(needle), std::string::npos) << args << "\n" << r.output;
  }
  // A port someone else has.
  live::UdpSocket taken({"127.0.0.1", 0});
  const test::CommandResult r = run("live --in vmc://127.0.0.1:" + std::to_string(taken.port()) + model + " --out vmc://127.0.0.1:9 --character proud --duration 1");
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_NE(r.output.find("cannot listen on 127.0.0.1:" + std::to_string(taken.port())), std::string::npos) << r.output;
}

}  // namespace
}  // namespace mocha
