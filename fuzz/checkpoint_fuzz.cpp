// Checkpoints: the container (format/container.h) and the header the trainer validates before libtorch reads
// the body. The body itself is libtorch's archive format, read by libtorch (not fuzzed here).
#include "mocha/format/checkpoint.h"
#include "mocha/format/container.h"
#include "fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace mocha;
  std::string bytes = fuzz::bytesOf(data, size);
  auto parse = [](const std::string& b) {
    const Container c = parseContainer(b, "fuzz.mck", train::kCheckpointMagic, train::kCheckpointVersion, "checkpoint");
    const train::CheckpointHeader h = train::CheckpointHeader::fromJson(c.header, "fuzz.mck");
    if (train::CheckpointHeader::fromJson(h.toJson(), "fuzz-again.mck").step != h.step) __builtin_trap();
  };
  fuzz::expectParsedOrRefused(bytes, parse);
  // Repaired: the body length made to fit the file, then the checksum over head and body.
  const uint64_t header_bytes = fuzz::u64At(bytes, 12);
  if (bytes.size() >= 36 && header_bytes <= bytes.size() - 36) {
    const uint64_t body = bytes.size() - 36 - header_bytes;
    std::memcpy(&bytes[20 + header_bytes], &body, 8);
    fuzz::expectParsedOrRefused(fuzz::withChecksum(bytes, 28 + header_bytes), parse);
  }
  return 0;
}
