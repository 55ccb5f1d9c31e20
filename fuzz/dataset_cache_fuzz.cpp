// Dataset caches: "MOCHADS", version, header JSON (profile, skeleton, characters, clips),
// payload (per-clip translations, rotations, contacts; statistics), checksum, end.
#include "mocha/data/dataset_cache.h"
#include "fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace mocha;
  const std::string bytes = fuzz::bytesOf(data, size);
  auto parse = [](const std::string& b) {
    CacheReadOptions o;
    o.allow_stale = true;  // the sources named inside are not files here
    const DatasetCache c = parseDatasetCache(b, "fuzz.mdc", o);
    (void)c.totalFrames();
  };
  fuzz::expectParsedOrRefused(bytes, parse);
  fuzz::expectParsedOrRefused(fuzz::withChecksum(bytes, 24 + fuzz::u64At(bytes, 16)), parse);
  return 0;
}
