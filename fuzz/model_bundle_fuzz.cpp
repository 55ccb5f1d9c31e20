// Model bundles: "MOCHAMDL", u32 version, u64 header bytes, header JSON, sections, checksum, end.
#include "mocha/format/model_bundle.h"
#include "mocha/format/network_motion.h"
#include "fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace mocha;
  const std::string bytes = fuzz::bytesOf(data, size);
  auto parse = [](const std::string& b) {
    const ModelBundle m = parseModelBundle(b, "fuzz.mocha");
    (void)m.skeletonMap();
    (void)modelFloor(m);  // the metadata's recorded floor: a number, or refused
  };
  fuzz::expectParsedOrRefused(bytes, parse);
  fuzz::expectParsedOrRefused(fuzz::withChecksum(bytes, 20 + fuzz::u64At(bytes, 12)), parse);
  return 0;
}
