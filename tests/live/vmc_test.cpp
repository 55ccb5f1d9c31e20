#include "mocha/live/vmc.h"

#include <gtest/gtest.h>

#include <cmath>
#include <string>

namespace mocha::live {
namespace {

TEST(Vmc, AFrameGoesOutAndComesBackInMochasFrame) {
  VmcFrame f;
  f.has_root = true;
  f.root = {"root", {0.5, 0, 1}, quatFromAxisAngle({0, 1, 0}, 0.3)};
  f.bones = {{"Hips", {0, 0.9, 0}, quatFromAxisAngle({1, 0, 0}, 0.2)}, {"LeftUpperLeg", {0.1, -0.05, 0}, quatFromAxisAngle({0, 0, 1}, -0.4)}};
  f.time = 12.5;
  f.loaded = true;
  const std::string d = encodeVmcFrame(f);
  VmcFrame g;
  VmcCounts c;
  ASSERT_TRUE(readVmcDatagram(d.data(), d.size(), g, c));
  EXPECT_TRUE(g.has_root && g.loaded);
  EXPECT_DOUBLE_EQ(g.time, 12.5);
  ASSERT_EQ(g.bones.size(), 2u);
  for (const VmcBone& b : f.bones) {
    const VmcBone* h = g.bone(b.name);
    ASSERT_NE(h, nullptr) << b.name;
    EXPECT_LT(length(h->position - b.position), 1e-6);
    EXPECT_LT(angleBetween(h->rotation, b.rotation), 1e-6);
  }
  EXPECT_EQ(c.bones, 2);
  EXPECT_EQ(c.malformed + c.bad_arguments + c.unknown_addresses, 0);
}

TEST(Vmc, OnTheWireItIsUnitysLeftHandedFrame) {
  // A position +x in mocha's frame is -x in Unity's; a turn about Y keeps its axis and flips its
  // sense (a mirror reverses rotations about axes in the mirror plane).
  VmcFrame f;
  f.bones = {{"Hips", {0.25, 1, 0}, quatFromAxisAngle({0, 1, 0}, 0.5)}};
  const std::string d = encodeVmcFrame(f);
  std::vector<OscMessage> ms;
  std::string error;
  ASSERT_TRUE(decodeOsc(d.data(), d.size(), ms, error)) << error;
  ASSERT_EQ(ms[0].address, "/VMC/Ext/Bone/Pos");
  float px, qy, qw;
  ASSERT_TRUE(ms[0].getFloat(1, px) && ms[0].getFloat(5, qy) && ms[0].getFloat(7, qw));
  EXPECT_FLOAT_EQ(px, -0.25f);
  EXPECT_NEAR(qy, -std::sin(0.25), 1e-6);
  EXPECT_NEAR(qw, std::cos(0.25), 1e-6);
}

TEST(Vmc, BadMessagesAreCountedAndSkipped) {
  VmcFrame f;
  VmcCounts c;
  OscMessage nan_bone, short_bone, other, ok;
  nan_bone.address = short_bone.address = ok.address = "/VMC/Ext/Bone/Pos";
  nan_bone.args = {OscArg::string("Head")};
  ok.args = {OscArg::string("Spine")};
  for (int k = 0; k < 7; ++k) {
    nan_bone.args.push_back(OscArg::float32(k == 2 ? NAN : 0.5f));
    ok.args.push_back(OscArg::float32(k == 6 ? 1.0f : 0.0f));
  }
  short_bone.args = {OscArg::string("Neck"), OscArg::float32(1)};
  other.address = "/VMC/Ext/Blend/Val";
  const std::string d = encodeOscBundle({nan_bone, short_bone, other, ok});
  EXPECT_TRUE(readVmcDatagram(d.data(), d.size(), f, c));
  EXPECT_EQ(c.bad_arguments, 2);
  EXPECT_EQ(c.unknown_addresses, 1);
  ASSERT_EQ(f.bones.size(), 1u);
  EXPECT_EQ(f.bones[0].name, "Spine");
  const std::string garbage = "garbage!";
  EXPECT_FALSE(readVmcDatagram(garbage.data(), garbage.size(), f, c));
  EXPECT_EQ(c.malformed, 1);
  EXPECT_EQ(c.datagrams, 2);
}

}  // namespace
}  // namespace mocha::live
