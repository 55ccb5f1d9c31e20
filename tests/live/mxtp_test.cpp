#include "mocha/live/mxtp.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <random>

#include "mocha/core/error.h"
#include "mocha/core/humanoid.h"
#include "mocha/core/retarget.h"
#include "test_util.h"

namespace mocha::live {
namespace {

// A pose of the standard body, each segment turned a little.
MxtpPose somePose(uint32_t sample) {
  Motion m;
  m.skeleton = mxtpStandardSkeleton();
  m.resize(1);
  for (int j = 0; j < m.joints(); ++j) m.rotation(0, j) = quatFromAxisAngle(normalize(Vec3{0.3, 1.0 * j, 0.5}), 0.02 * j);
  m.position(0, 0) = Vec3{0.5, -0.2, 0.97};
  MxtpPose p = mxtpPoseOf(m, 0);
  p.sample = sample;
  p.time_ms = 1000 + 16 * sample;
  p.character = 2;
  return p;
}

void expectSame(const MxtpPose& a, const MxtpPose& b) {
  EXPECT_EQ(a.sample, b.sample);
  EXPECT_EQ(a.time_ms, b.time_ms);
  EXPECT_EQ(a.character, b.character);
  for (int k = 0; k < kMxtpSegments; ++k) {
    EXPECT_LT(length(a.segments[size_t(k)].position - b.segments[size_t(k)].position), 1e-6) << mxtpSegmentName(k);  // float32 cm
    EXPECT_LT(angleBetween(a.segments[size_t(k)].orientation, b.segments[size_t(k)].orientation), 1e-6) << mxtpSegmentName(k);
  }
}

TEST(Mxtp, APoseHasTheProtocolsBytes) {
  const MxtpPose p = somePose(7);
  const std::vector<std::string> d = encodeMxtpPose(p);
  ASSERT_EQ(d.size(), 1u);
  const std::string& s = d[0];
  ASSERT_EQ(s.size(), 24u + 23 * 32);
  EXPECT_EQ(s.substr(0, 6), "MXTP02");
  auto byte = [&](size_t k) { return uint8_t(s[k]); };
  EXPECT_EQ(byte(6) << 24 | byte(7) << 16 | byte(8) << 8 | byte(9), 7);  // sample counter, big-endian
  EXPECT_EQ(byte(10), 0x80);                                             // the last (and only) datagram, index 0
  EXPECT_EQ(byte(11), 23);                                               // items
  EXPECT_EQ(byte(16), 2);                                                // character id
  EXPECT_EQ(byte(17), 23);                                               // body segments
  EXPECT_EQ(byte(22) << 8 | byte(23), 23 * 32);                          // payload size
  EXPECT_EQ(byte(24 + 3), 1);                                            // the first item: segment 1, the pelvis
  MxtpReader r;
  std::vector<MxtpPose> got;
  r.read(s.data(), s.size(), got);
  ASSERT_EQ(got.size(), 1u);
  expectSame(got[0], p);
  EXPECT_TRUE(got[0].complete());
}

TEST(Mxtp, APoseSplitOverDatagramsIsGatheredInAnyOrder) {
  const MxtpPose p = somePose(3), q = somePose(4);
  std::vector<std::string> a = encodeMxtpPose(p, 200), b = encodeMxtpPose(q, 200);
  ASSERT_EQ(a.size(), 4u);  // 6 items a datagram
  std::reverse(a.begin(), a.end());
  MxtpReader r;
  std::vector<MxtpPose> got;
  // Interleaved with the next pose's datagrams, the last first.
  for (size_t k = 0; k < a.size(); ++k) {
    r.read(a[k].data(), a[k].size(), got);
    r.read(b[k].data(), b[k].size(), got);
    if (k + 1 < a.size()) {
      EXPECT_TRUE(got.empty());
    }
  }
  ASSERT_EQ(got.size(), 2u);
  expectSame(got[0].sample == 3 ? got[0] : got[1], p);
  expectSame(got[0].sample == 3 ? got[1] : got[0], q);
  // Poses missing a datagram never come out; beyond 4 waiting, the oldest is given up.
  for (uint32_t s = 5; s < 10; ++s) {
    std::vector<std::string> c = encodeMxtpPose(somePose(s), 200);
    for (size_t k = 1; k < c.size(); ++k) r.read(c[k].data(), c[k].size(), got);
  }
  const std::string whole = encodeMxtpPose(somePose(10))[0];
  r.read(whole.data(), whole.size(), got);
  EXPECT_EQ(got.size(), 3u);
  EXPECT_EQ(r.counts().incomplete, 2);  // 5 on the fifth waiting pose, 6 for pose 10's place
}

TEST(Mxtp, BadDatagramsAreCountedAndSkipped) {
  MxtpReader r;
  std::vector<MxtpPose> got;
  const std::string good = encodeMxtpPose(somePose(1))[0];
  r.read(good.data(), 10, got);  // cut in the header
  std::string cut = good.substr(0, good.size() - 5);
  r.read(cut.data(), cut.size(), got);  // cut in the items
  std::string euler = good;
  euler[5] = '1';  // MXTP01: another message type
  r.read(euler.data(), euler.size(), got);
  std::string wrong_size = good;
  wrong_size[23] = char(wrong_size[23] + 1);
  r.read(wrong_size.data(), wrong_size.size(), got);
  std::string bad_item = good;
  for (int k = 0; k < 4; ++k) bad_item[24 + 4 + k] = char(0xff);  // the pelvis x: a NaN
  r.read(bad_item.data(), bad_item.size(), got);
  EXPECT_TRUE(got.empty() || !got[0].complete());
  EXPECT_EQ(r.counts().malformed, 3);
  EXPECT_EQ(r.counts().other_types, 1);
  EXPECT_EQ(r.counts().bad_items, 0);  // a non-finite item is skipped, its segment missing
  // Hostile bytes: 10,000 random and mutated datagrams, never a crash, at most 4 poses waiting.
  std::mt19937 rng(5);
  for (int k = 0; k < 10000; ++k) {
    std::string d = k % 2 ? good : std::string(size_t(rng() % 900), '\0');
    for (char& c : d)
      if (k % 2 == 0 || rng() % 40 == 0) c = char(rng());
    if (k % 3 == 0) d.resize(rng() % (d.size() + 1));
    r.read(d.data(), d.size(), got);
  }
  EXPECT_EQ(r.counts().datagrams, 10005);
}

TEST(Mxtp, TheSegmentsAreAHumanoidStandingInTheCalibrationPose) {
  const MxtpPose p = somePose(1);
  const Skeleton s = mxtpSkeleton(p);
  ASSERT_EQ(s.size(), 23);
  const HumanoidMap map = mapHumanoid(s, "mxtp");
  EXPECT_TRUE(restStands(s, map));
  EXPECT_EQ(s.names[size_t(map[HumanoidRole::LeftHand])], "LeftHand");
  EXPECT_EQ(s.names[size_t(map[HumanoidRole::RightToes])], "RightToe");
  // Local pose on the rebuilt rig gives back the segments' world transforms.
  std::vector<Quat> rot(23);
  std::vector<Vec3> pos(23);
  mxtpLocalPose(p, s, rot.data(), pos.data());
  Motion m;
  m.skeleton = s;
  m.resize(1);
  for (int j = 0; j < 23; ++j) {
    m.rotation(0, j) = rot[size_t(j)];
    m.position(0, j) = pos[size_t(j)];
  }
  const MxtpPose back = mxtpPoseOf(m, 0);
  for (int k = 0; k < kMxtpSegments; ++k) {
    EXPECT_LT(length(back.segments[size_t(k)].position - p.segments[size_t(k)].position), 1e-9) << mxtpSegmentName(k);
    EXPECT_LT(angleBetween(back.segments[size_t(k)].orientation, p.segments[size_t(k)].orientation), 1e-9) << mxtpSegmentName(k);
  }
  MxtpPose partial = p;
  partial.segments[5].present = false;
  EXPECT_THROW(mxtpSkeleton(partial), Error);
}

}  // namespace
}  // namespace mocha::live
