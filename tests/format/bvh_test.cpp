#include "mocha/format/bvh.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <limits>
#include <random>

#include "mocha/core/error.h"
#include "test_util.h"

namespace mocha {
namespace {

// A tiny valid file: 3 joints, mixed channel orders, CRLF, tabs, an End Site.
const char* kSmall =
    "HIERARCHY\r\n"
    "ROOT Hips\r\n{\r\n\tOFFSET 0 90 0\r\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\r\n"
    "\tJOINT Spine\r\n\t{\r\n\t\tOFFSET 0 10 0\r\n\t\tCHANNELS 3 Yrotation Xrotation Zrotation\r\n"
    "\t\tJOINT Head\r\n\t\t{\r\n\t\t\tOFFSET 0 30 0\r\n\t\t\tCHANNELS 3 Xrotation Yrotation Zrotation\r\n"
    "\t\t\tEnd Site\r\n\t\t\t{\r\n\t\t\t\tOFFSET 0 10 0\r\n\t\t\t}\r\n\t\t}\r\n\t}\r\n}\r\n"
    "MOTION\r\nFrames: 2\r\nFrame Time: 0.0333333\r\n"
    "1 90 2 10 20 30 5 6 7 -1 -2 -3\r\n"
    "1.5 91 2.5 11 21 31 6 7 8 -2 -3 -4\r\n";

std::string expectError(const std::string& text) {
  try {
    parseBvh(text, "bad.bvh", {0.01});
  } catch (const Error& e) {
    return e.what();
  }
  ADD_FAILURE() << "no error for:\n" << text.substr(0, 400);
  return "";
}

TEST(Bvh, ParsesChannelsOrdersAndUnits) {
  BvhClip c = parseBvh(kSmall, "small.bvh", {0.01});
  const Motion& m = c.motion;
  ASSERT_EQ(m.joints(), 3);
  EXPECT_EQ(m.frames, 2);
  EXPECT_NEAR(m.fps(), 30.0, 1e-3);
  EXPECT_EQ(m.skeleton.names[2], "Head");
  EXPECT_EQ(m.skeleton.parents[2], 1);
  EXPECT_TRUE(m.skeleton.has_end_site[2]);
  EXPECT_NEAR(m.skeleton.end_sites[2].y, 0.10, 1e-12);
  EXPECT_NEAR(m.skeleton.offsets[1].y, 0.10, 1e-12);
  EXPECT_NEAR(m.position(1, 0).y, 0.91, 1e-12);
  EXPECT_EQ(c.channels[1].rotationOrder().name()[0], 'Y');
  // Spine: Yrotation Xrotation Zrotation = q_Y(5) q_X(6) q_Z(7).
  Quat expect = quatFromAxisAngle({0, 1, 0}, degToRad(5)) * quatFromAxisAngle({1, 0, 0}, degToRad(6)) *
                quatFromAxisAngle({0, 0, 1}, degToRad(7));
  EXPECT_LT(angleBetween(m.rotation(0, 1), expect), 1e-12);
}

void expectSameMotion(const Motion& a, const Motion& b, double rot_deg, double pos_m) {
  ASSERT_EQ(a.joints(), b.joints());
  ASSERT_EQ(a.frames, b.frames);
  EXPECT_NEAR(a.frame_time, b.frame_time, 1e-9);
  for (int j = 0; j < a.joints(); ++j) {
    EXPECT_EQ(a.skeleton.names[j], b.skeleton.names[j]);
    EXPECT_EQ(a.skeleton.parents[j], b.skeleton.parents[j]);
    EXPECT_LT(length(a.skeleton.offsets[j] - b.skeleton.offsets[j]), pos_m);
  }
  double worst_rot = 0, worst_pos = 0;
  for (int f = 0; f < a.frames; ++f)
    for (int j = 0; j < a.joints(); ++j) {
      worst_rot = std::max(worst_rot, radToDeg(angleBetween(a.rotation(f, j), b.rotation(f, j))));
      Vec3 d = a.position(f, j) - b.position(f, j);
      worst_pos = std::max({worst_pos, std::abs(d.x), std::abs(d.y), std::abs(d.z)});
    }
  EXPECT_LT(worst_rot, rot_deg);
  EXPECT_LT(worst_pos, pos_m);
}

TEST(Bvh, RoundTripKeepsRotationsAndPositions) {
  Motion m = test::syntheticMotion(test::mochaSkeleton(), 90, 60);
  for (double units : {0.01, 1.0, 0.0254}) {
    BvhWriteOptions wo;
    wo.metres_per_unit = units;
    std::string text = formatBvh(m, nullptr, wo);
    BvhClip back = parseBvh(text, "rt.bvh", {units});
    expectSameMotion(m, back.motion, 1e-4, 1e-6);
    // And again with the layout read from the file (a second generation is identical).
    std::string text2 = formatBvh(back.motion, &back.channels, wo);
    EXPECT_EQ(text, text2);
  }
}

TEST(Bvh, RoundTripMixedOrdersThroughAFile) {
  BvhClip c = parseBvh(kSmall, "small.bvh", {0.01});
  std::string dir = test::tempDir("bvh");
  std::string path = dir + "/out.bvh";
  writeBvh(path, c.motion, &c.channels, {});
  BvhClip back = readBvh(path, {0.01});
  expectSameMotion(c.motion, back.motion, 1e-4, 1e-6);
  for (int j = 0; j < 3; ++j) EXPECT_EQ(back.channels[j].describe(), c.channels[j].describe());
  // Nothing but the file itself is left in the folder (no temporary file).
  int files = 0;
  for (auto& e : std::filesystem::directory_iterator(dir)) files += e.is_regular_file();
  EXPECT_EQ(files, 1);
}

TEST(Bvh, DetectsUnitsFromHeight) {
  Motion m = test::syntheticMotion(test::mochaSkeleton(), 10, 30);
  for (const char* unit : {"m", "cm", "inch", "cmu", "mm"}) {
    BvhUnits u;
    ASSERT_TRUE(parseUnits(unit, u));
    BvhWriteOptions wo;
    wo.metres_per_unit = u.metres_per_unit;
    wo.decimals = 8;
    BvhClip c = parseBvh(formatBvh(m, nullptr, wo), "u.bvh", {});
    EXPECT_TRUE(c.units_detected);
    EXPECT_EQ(c.units.name, unit);
    EXPECT_NEAR(c.motion.skeleton.offsets[2].y, m.skeleton.offsets[2].y, 1e-6);
  }
  BvhUnits u;
  EXPECT_TRUE(parseUnits("0.5", u));
  EXPECT_FALSE(parseUnits("furlong", u));
  EXPECT_FALSE(parseUnits("-1", u));
  EXPECT_FALSE(parseUnits("1e-300", u));  // must be from 1e-6 to 1000 metres per unit
  EXPECT_FALSE(parseUnits("1e9", u));
  EXPECT_FALSE(parseUnits("nan", u));
}

// The writer never writes a number a reader cannot take back: a NaN anywhere refuses the whole
// motion, naming the frame and joint, and leaves no file.
TEST(Bvh, WriterRefusesNonFiniteMotion) {
  Motion m = test::syntheticMotion(test::mochaSkeleton(), 5, 30);
  const std::string path = test::tempDir("bvh-nan") + "/out.bvh";
  m.position(3, 2).y = std::nan("");
  try {
    writeBvh(path, m, nullptr);
    ADD_FAILURE() << "wrote a NaN";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(path + ": frame 4, joint '" + m.skeleton.names[2] + "': the position is not finite"), std::string::npos)
        << e.what();
  }
  EXPECT_FALSE(std::filesystem::exists(path));
  m.position(3, 2).y = 0;
  m.rotation(1, 0).x = std::numeric_limits<double>::infinity();
  EXPECT_THROW(formatBvh(m, nullptr), Error);
}

TEST(Bvh, ARecordingFrameByFrameReadsBackAsTheMotion) {
  const std::string dir = test::tempDir("bvh-rec"), path = dir + "/rec.bvh";
  const Motion m = test::syntheticMotion(test::mochaSkeleton(), 25, 60, 3);
  {
    BvhRecorder r(path, m.skeleton, m.frame_time);
    for (int f = 0; f < m.frames; ++f) {
      r.append(&m.rotations[size_t(f) * m.joints()], &m.positions[size_t(f) * m.joints()]);
      EXPECT_FALSE(std::filesystem::exists(path));  // in place only once closed
    }
    std::vector<Quat> bad(m.rotations.begin(), m.rotations.begin() + m.joints());
    bad[3].x = std::nan("");
    EXPECT_THROW(r.append(bad.data(), m.positions.data()), Error);  // refused, nothing of it written
    EXPECT_EQ(r.frames(), 25);
  }  // closed by the destructor
  const BvhClip c = readBvh(path, BvhReadOptions{0.01});  // written in centimetres
  ASSERT_EQ(c.motion.frames, 25);
  EXPECT_NEAR(c.motion.frame_time, m.frame_time, 1e-9);
  for (int f = 0; f < m.frames; ++f)
    for (int j = 0; j < m.joints(); ++j) EXPECT_LT(angleBetween(c.motion.rotation(f, j), m.rotation(f, j)), 1e-5);
  EXPECT_LT(length(c.motion.position(7, 0) - m.position(7, 0)), 1e-6);
}

TEST(Bvh, MalformedInputsNameFileAndLine) {
  const std::string good = kSmall;
  auto replace = [&](const std::string& from, const std::string& to) {
    std::string s = good;
    size_t p = s.find(from);
    EXPECT_NE(p, std::string::npos) << from;
    return s.replace(p, from.size(), to);
  };
  struct Case { std::string text; std::string needle; };
  const std::vector<Case> cases = {
      {"", "empty file"},
      {good.substr(0, good.size() / 2), "bad.bvh:"},
      {replace("1.5 91 2.5", "1.5 91"), "has 11 values, expected 12"},
      {replace("1.5 91 2.5", "1.5 91 2.5 7"), "more than 12 values"},
      {replace("1.5 91", "1.5 abc"), "not a number: 'abc'"},
      {replace("1.5 91", "1.5 nan"), "not finite"},
      {replace("1.5 91", "1.5 inf"), "not finite"},
      {replace("OFFSET 0 10 0", "OFFSET 0 x 0"), "expected a number for OFFSET"},
      {replace("CHANNELS 3 Yrotation Xrotation Zrotation", "CHANNELS 4 Yrotation Xrotation Zrotation Wrotation"), "only 3"},
      {replace("Yrotation Xrotation Zrotation", "Yrotation Xrotation Xrotation"), "repeated"},
      {replace("Yrotation Xrotation Zrotation", "Yrotation Xrotation Qrotation"), "unknown channel"},
      {replace("JOINT Spine", "BONE Spine"), "unknown keyword 'BONE'"},
      {replace("\t}\r\n}\r\nMOTION", "\t}\r\nMOTION"), "unbalanced braces"},
      {replace("}\r\nMOTION", "}\r\n}\r\nMOTION"), "expected 'MOTION'"},
      {replace("Frames: 2", "Frames: 3"), "Frames says 3 but the file has 2"},
      {replace("Frames: 2", "Frames: 1"), "Frames says 1 but the file has 2"},
      {replace("Frames: 2", "Frames: -2"), "Frames must be a whole number from 1 to 100000000"},
      {replace("Frames: 2", "Frames: 2147483647"), "Frames must be a whole number from 1 to 100000000, found '2147483647'"},
      {replace("Frame Time: 0.0333333", "Frame Time: 0"), "Frame Time must be from 0.0001 to 10 seconds"},
      {replace("Frame Time: 0.0333333", "Frame Time: -0.1"), "Frame Time must be from 0.0001 to 10 seconds"},
      {replace("Frame Time: 0.0333333", "Frame Time: 4.9e-324"), "Frame Time must be from 0.0001 to 10 seconds"},
      {replace("Frame Time: 0.0333333", "Frame Time: 11"), "Frame Time must be from 0.0001 to 10 seconds"},
      // Finite but absurd values: refused with the frame, joint and channel, not turned into NaN.
      {replace("31 6 7", "31 1e38 7"), "bad.bvh:25: frame 2, joint 'Spine', Yrotation: value 1e+38 is out of range (rotations must be within +-1e6 degrees)"},
      {replace("1.5 91 2.5", "1e30 91 2.5"), "frame 2, joint 'Hips', Xposition: value 1e+30 is out of range (positions must be within +-1e7 file units)"},
      {replace("OFFSET 0 30 0", "OFFSET 0 3e7 0"), "OFFSET value 3e7 is out of range"},
      {replace("JOINT Head", "JOINT Spine"), "duplicate joint name 'Spine'"},
      {replace("HIERARCHY", "HIERARCHX"), "expected 'HIERARCHY'"},
      {std::string("\x7f" "ELF\x01\x02\x03\0\0garbage", 16), "binary data"},
      {replace("OFFSET 0 30 0", "OFFSET 0 30 \x01"), "control character"},
  };
  for (const auto& c : cases) {
    std::string msg = expectError(c.text);
    EXPECT_NE(msg.find("bad.bvh"), std::string::npos) << msg;
    EXPECT_NE(msg.find(c.needle), std::string::npos) << "wanted '" << c.needle << "' in: " << msg;
  }
  // The line number is the data line that is wrong (line 24 is the second frame).
  EXPECT_NE(expectError(replace("1.5 91", "1.5 abc")).find("bad.bvh:25:"), std::string::npos);
}

TEST(Bvh, RandomCorruptionsGiveAnErrorOrAValidParse) {
  Motion m = test::syntheticMotion(test::mochaSkeleton(), 12, 30);
  const std::string good = formatBvh(m, nullptr, {});
  std::mt19937 rng(11);
  int errors = 0, parses = 0;
  for (int i = 0; i < 400; ++i) {
    std::string s = good;
    const int edits = 1 + int(rng() % 4);
    for (int e = 0; e < edits; ++e) {
      size_t p = rng() % s.size();
      switch (rng() % 6) {
        case 0: s[p] = char(rng() % 256); break;                        // random byte
        case 1: s.erase(p, 1 + rng() % 20); break;                      // deletion
        case 2: s.insert(p, std::string(1 + rng() % 5, char(rng() % 256))); break;
        case 3: s.resize(p); break;                                      // truncation
        case 4: { size_t q = rng() % s.size(); s.insert(p, s.substr(q, rng() % 60)); break; }  // duplication
        case 5: s[p] = "{}\n -.e9"[rng() % 8]; break;                   // structural characters
      }
      if (s.empty()) break;
    }
    try {
      BvhClip c = parseBvh(s, "fuzz.bvh", {0.01});
      ++parses;
      ASSERT_GT(c.motion.frames, 0);
      for (const auto& q : c.motion.rotations) ASSERT_TRUE(std::isfinite(q.w + q.x + q.y + q.z));
      for (const auto& p : c.motion.positions) ASSERT_TRUE(std::isfinite(p.x + p.y + p.z));
    } catch (const Error& e) {
      ++errors;
      ASSERT_NE(std::string(e.what()).find("fuzz.bvh"), std::string::npos) << e.what();
    }
  }
  EXPECT_GT(errors, 200);  // most corruptions must be caught
  EXPECT_EQ(errors + parses, 400);
}

TEST(Bvh, MissingFileIsAnError) {
  try {
    readBvh("/nonexistent/dir/x.bvh");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/dir/x.bvh"), std::string::npos);
  }
}

TEST(Bvh, RealDataParsesAndRoundTrips) {
  const std::string root = test::datasetsDir();
  if (root.empty()) GTEST_SKIP() << "../shared/datasets not found: real-data test skipped";
  int files = 0;
  for (const char* sub : {"bandai-namco-1/data", "xia-subset"}) {
    for (auto& e : std::filesystem::recursive_directory_iterator(root + "/" + sub)) {
      if (e.path().extension() != ".bvh") continue;
      BvhClip c = readBvh(e.path().string());
      ASSERT_GT(c.motion.frames, 10) << e.path();
      // Bandai is in centimetres, Xia in CMU units: detection must agree.
      EXPECT_EQ(c.units.name, std::string(sub).rfind("xia", 0) == 0 ? "cmu" : "cm") << e.path();
      BvhWriteOptions wo;
      wo.metres_per_unit = c.units.metres_per_unit;
      BvhClip back = parseBvh(formatBvh(c.motion, &c.channels, wo), e.path().string(), {c.units.metres_per_unit});
      expectSameMotion(c.motion, back.motion, 1e-4, 1e-6);
      ++files;
    }
  }
  EXPECT_EQ(files, 174 + 32);
}

}  // namespace
}  // namespace mocha
