// OSC datagrams as `mocha live` receives them from the network: the OSC reader, then the VMC
// reader on the same bytes. Neither may throw or read out of bounds; what the OSC reader accepts
// must re-encode to a datagram that reads to as many messages.
#include <string>
#include <vector>

#include "mocha/live/osc.h"
#include "mocha/live/vmc.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace mocha::live;
  std::vector<OscMessage> out, again;
  std::string error;
  if (decodeOsc(data, size, out, error)) {
    const std::string re = encodeOscBundle(out);
    if (!decodeOsc(re.data(), re.size(), again, error) || again.size() != out.size()) __builtin_trap();
  } else if (error.empty()) {
    __builtin_trap();
  }
  VmcFrame frame;
  VmcCounts counts;
  readVmcDatagram(data, size, frame, counts);
  if (counts.datagrams != 1) __builtin_trap();
  return 0;
}
