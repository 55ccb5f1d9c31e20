// Character files (JSON): parsed, written back, parsed again to the same character.
#include "mocha/data/character.h"
#include "fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace mocha;
  fuzz::expectParsedOrRefused(fuzz::bytesOf(data, size), [](const std::string& text) {
    const Character c = Character::fromJson(text, "fuzz.json");
    const std::string again = c.toJson();
    if (Character::fromJson(again, "fuzz-again.json").toJson() != again) __builtin_trap();
  });
  return 0;
}
