// mocha live as a user runs it, on 127.0.0.1 only.
#include <gtest/gtest.h>

#include <string>

#include "mocha/format/bvh.h"
#include "mocha/live/udp.h"
#include "mocha/live/vmc.h"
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

}  // namespace
}  // namespace mocha
