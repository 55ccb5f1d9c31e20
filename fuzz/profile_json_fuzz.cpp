// Skeleton profiles (JSON): parsed, written back, parsed again to the same profile.
#include "mocha/core/profile.h"
#include "fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace mocha;
  fuzz::expectParsedOrRefused(fuzz::bytesOf(data, size), [](const std::string& text) {
    const SkeletonProfile p = SkeletonProfile::fromJson(text, "fuzz.json");
    const std::string again = p.toJson();
    if (SkeletonProfile::fromJson(again, "fuzz-again.json").toJson() != again) __builtin_trap();
  });
  return 0;
}
