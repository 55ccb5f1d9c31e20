#include "mocha/live/osc.h"

#include <gtest/gtest.h>

#include <random>
#include <string>
#include <vector>

namespace mocha::live {
namespace {

std::vector<OscMessage> decode(const std::string& bytes, bool expect_ok = true) {
  std::vector<OscMessage> out;
  std::string error;
  EXPECT_EQ(decodeOsc(bytes.data(), bytes.size(), out, error), expect_ok) << error;
  return out;
}

std::string decodeError(const std::string& bytes) {
  std::vector<OscMessage> out;
  std::string error;
  EXPECT_FALSE(decodeOsc(bytes.data(), bytes.size(), out, error));
  EXPECT_FALSE(error.empty());
  return error;
}

TEST(Osc, AMessageHasTheSpecificationsBytes) {
  // The OSC 1.0 specification's example: "/foo" with 1000, -1, "hello", 1.234, 5.678.
  OscMessage m;
  m.address = "/foo";
  m.args = {OscArg::int32(1000), OscArg::int32(-1), OscArg::string("hello"), OscArg::float32(1.234f), OscArg::float32(5.678f)};
  const std::string bytes = encodeOsc(m);
  const unsigned char want[] = {0x2f, 0x66, 0x6f, 0x6f, 0, 0, 0, 0, 0x2c, 0x69, 0x69, 0x73, 0x66, 0x66, 0, 0,
                                0, 0, 0x03, 0xe8, 0xff, 0xff, 0xff, 0xff, 0x68, 0x65, 0x6c, 0x6c, 0x6f, 0, 0, 0,
                                0x3f, 0x9d, 0xf3, 0xb6, 0x40, 0xb5, 0xb2, 0x2d};
  ASSERT_EQ(bytes.size(), sizeof want);
  for (size_t k = 0; k < sizeof want; ++k) EXPECT_EQ(uint8_t(bytes[k]), want[k]) << "byte " << k;
  const auto back = decode(bytes);
  ASSERT_EQ(back.size(), 1u);
  EXPECT_EQ(back[0].address, "/foo");
  int32_t i;
  float f;
  std::string s;
  EXPECT_TRUE(back[0].getInt(0, i) && i == 1000);
  EXPECT_TRUE(back[0].getInt(1, i) && i == -1);
  EXPECT_TRUE(back[0].getString(2, s) && s == "hello");
  EXPECT_TRUE(back[0].getFloat(3, f) && f == 1.234f);
  EXPECT_FALSE(back[0].getFloat(2, f));  // a string is not a float
  EXPECT_FALSE(back[0].getFloat(9, f));  // past the end
}

TEST(Osc, BundlesNestAndKeepTheirOrder) {
  OscMessage a, b;
  a.address = "/a";
  a.args = {OscArg::float32(1)};
  b.address = "/b";
  OscArg blob;
  blob.type = 'b';
  blob.s = std::string("\x01\x02\x03", 3);
  OscArg big;
  big.type = 'h';
  big.i = -5000000000LL;
  OscArg t;
  t.type = 'T';
  b.args = {blob, big, t};
  const std::string inner = encodeOscBundle({a, b});
  // A bundle holding a message and the inner bundle.
  std::string outer = std::string("#bundle") + '\0' + std::string(8, '\0');
  const std::string m = encodeOsc(b);
  for (const std::string* e : {&m, &inner}) {
    const uint32_t n = uint32_t(e->size());
    for (int s = 24; s >= 0; s -= 8) outer.push_back(char((n >> s) & 0xff));
    outer += *e;
  }
  const auto got = decode(outer);
  ASSERT_EQ(got.size(), 3u);
  EXPECT_EQ(got[0].address, "/b");
  EXPECT_EQ(got[1].address, "/a");
  EXPECT_EQ(got[2].address, "/b");
  EXPECT_EQ(got[2].args[0].s, std::string("\x01\x02\x03", 3));
  EXPECT_EQ(got[2].args[1].i, -5000000000LL);
  EXPECT_EQ(got[2].args[2].type, 'T');
  // Nesting past the limit is refused.
  OscLimits shallow;
  shallow.max_depth = 1;
  std::vector<OscMessage> out;
  std::string error;
  EXPECT_FALSE(decodeOsc(outer.data(), outer.size(), out, error, shallow));
  EXPECT_NE(error.find("nested"), std::string::npos) << error;
}

TEST(Osc, MalformedDatagramsAreRefusedWithWhereAndWhat) {
  OscMessage m;
  m.address = "/VMC/Ext/T";
  m.args = {OscArg::float32(2.5f)};
  const std::string good = encodeOsc(m);
  EXPECT_NE(decodeError(good.substr(0, good.size() - 4)).find("cut off"), std::string::npos);
  EXPECT_NE(decodeError(good.substr(0, 6)).find("multiple of 4"), std::string::npos);
  EXPECT_NE(decodeError(std::string("nope\0\0\0\0", 8)).find("'/'"), std::string::npos);
  EXPECT_NE(decodeError(std::string("/abc", 4)).find("unterminated address"), std::string::npos);
  std::string bad_tag = good;
  bad_tag[good.find(",f") + 1] = 'q';
  EXPECT_NE(decodeError(bad_tag).find("unknown type tag 'q'"), std::string::npos);
  EXPECT_NE(decodeError(good + std::string(4, '\0')).find("after the last argument"), std::string::npos);
  // A bundle element whose size runs past the datagram.
  std::string bundle = encodeOscBundle({m});
  bundle[19] = char(0x7f);
  EXPECT_NE(decodeError(bundle).find("runs past the end"), std::string::npos);
  std::vector<OscMessage> out;
  std::string error;
  EXPECT_FALSE(decodeOsc(nullptr, 0, out, error));
  // Counts past the limits.
  OscLimits few;
  few.max_messages = 2;
  EXPECT_FALSE(decodeOsc(encodeOscBundle({m, m, m}).data(), encodeOscBundle({m, m, m}).size(), out, error, few));
  EXPECT_NE(error.find("more than 2 messages"), std::string::npos) << error;
}

TEST(Osc, TenThousandRandomAndMutatedDatagramsNeverBreakTheReader) {
  // Random bytes, and real VMC-like bundles with bytes flipped, cut or extended: each is read or
  // refused with a reason; what is read re-encodes to a datagram that reads the same.
  std::mt19937 rng(20);
  OscMessage bone;
  bone.address = "/VMC/Ext/Bone/Pos";
  bone.args = {OscArg::string("LeftUpperLeg")};
  for (int k = 0; k < 7; ++k) bone.args.push_back(OscArg::float32(0.1f * float(k)));
  const std::string seed = encodeOscBundle({bone, bone, bone});
  int read = 0, refused = 0;
  for (int n = 0; n < 10000; ++n) {
    std::string d;
    if (n % 2 == 0) {
      d.resize(size_t(rng() % 200));
      for (char& c : d) c = char(rng() % 4 == 0 ? '#' : rng() & 0xff);
      if (n % 8 == 0 && d.size() >= 8) d.replace(0, 8, std::string("#bundle\0", 8));
    } else {
      d = seed;
      for (int flips = 1 + int(rng() % 4); flips > 0; --flips) d[rng() % d.size()] = char(rng() & 0xff);
      if (n % 3 == 0) d.resize(rng() % d.size());
      if (n % 5 == 0) d += std::string(size_t(rng() % 9), char(rng() & 0xff));
    }
    std::vector<OscMessage> out;
    std::string error;
    if (decodeOsc(d.data(), d.size(), out, error)) {
      ++read;
      std::vector<OscMessage> again;
      const std::string re = encodeOscBundle(out);
      ASSERT_TRUE(decodeOsc(re.data(), re.size(), again, error)) << error;
      ASSERT_EQ(again.size(), out.size());
    } else {
      ++refused;
      ASSERT_FALSE(error.empty());
    }
  }
  EXPECT_GT(read, 0);
  EXPECT_GT(refused, 5000);
}

}  // namespace
}  // namespace mocha::live
