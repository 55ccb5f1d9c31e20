#include "mocha/live/udp.h"

#include <gtest/gtest.h>

#include <string>

#include "mocha/core/error.h"
#include "mocha/live/vmc.h"

namespace mocha::live {
namespace {

TEST(Udp, AddressesAreParsedOrRefusedByPart) {
  UdpAddress a;
  std::string error, scheme;
  ASSERT_TRUE(parseUdpAddress("vmc://127.0.0.1:39539", a, error, &scheme)) << error;
  EXPECT_EQ(scheme, "vmc");
  EXPECT_EQ(a.host, "127.0.0.1");
  EXPECT_EQ(a.port, 39539);
  ASSERT_TRUE(parseUdpAddress("localhost:9763", a, error, &scheme));
  EXPECT_EQ(scheme, "");
  for (const char* bad : {"vmc://127.0.0.1", "vmc://:39539", "host:0", "host:65536", "host:12x", "host:"}) {
    EXPECT_FALSE(parseUdpAddress(bad, a, error)) << bad;
    EXPECT_NE(error.find(bad), std::string::npos) << error;
  }
}

TEST(Udp, AVmcFrameCrossesTheLoopbackAndSilenceTimesOut) {
  UdpSocket rx({"127.0.0.1", 0}), tx({"127.0.0.1", 0});
  ASSERT_GT(rx.port(), 0);
  char buf[2048];
  EXPECT_EQ(rx.receive(buf, sizeof buf, 20), -1);  // nothing sent: returns after the timeout
  VmcFrame f;
  f.bones = {{"Hips", {0, 0.9, 0}, Quat()}};
  f.time = 3;
  const std::string d = encodeVmcFrame(f);
  tx.sendTo({"127.0.0.1", rx.port()}, d.data(), d.size());
  bool cut = true;
  const long n = rx.receive(buf, sizeof buf, 2000, &cut);
  ASSERT_EQ(n, long(d.size()));
  EXPECT_FALSE(cut);
  VmcFrame g;
  VmcCounts c;
  EXPECT_TRUE(readVmcDatagram(buf, size_t(n), g, c));
  ASSERT_NE(g.bone("Hips"), nullptr);
  // A datagram longer than the buffer is cut and says so.
  tx.sendTo({"127.0.0.1", rx.port()}, d.data(), d.size());
  EXPECT_EQ(rx.receive(buf, 16, 2000, &cut), 16);
  EXPECT_TRUE(cut);
  // A port in use is refused by address.
  try {
    UdpSocket again({"127.0.0.1", rx.port()});
    ADD_FAILURE() << "bound twice";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(std::to_string(rx.port())), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace mocha::live
