// Shared by the fuzz targets: each feeds the reader the input as it is (the framing checks), then
// the input with its framing repaired (end marker, lengths, checksum recomputed), so that the
// fuzzer reaches what the checksum guards: the headers, section tables and payloads. Only
// mocha::Error may come out of a reader; anything else (another exception, a crash, a sanitizer
// report, a hang) is a finding.
#pragma once

#include <cstdint>
#include <cstring>
#include <string>
#include <string_view>

#include "mocha/core/error.h"
#include "mocha/core/file.h"

namespace mocha::fuzz {

inline std::string bytesOf(const uint8_t* data, size_t size) { return std::string(reinterpret_cast<const char*>(data), size); }

inline uint64_t u64At(const std::string& d, size_t at) {
  uint64_t v = 0;
  if (at + 8 <= d.size()) std::memcpy(&v, d.data() + at, 8);
  return v;
}

// The end marker and the checksum (FNV-1a of the first `head_bytes` bytes, chained over the rest
// up to the checksum) rewritten so that they pass. Unchanged when the file is too short.
inline std::string withChecksum(std::string d, uint64_t head_bytes) {
  if (d.size() < 16 || head_bytes > d.size() - 16) return d;
  const size_t end = d.size() - 16;
  const uint64_t sum = fnv1a(d.data() + head_bytes, end - head_bytes, fnv1a(d.data(), head_bytes));
  std::memcpy(&d[end], &sum, 8);
  std::memcpy(&d[end + 8], "MOCHAEND", 8);
  return d;
}

// Runs `parse` on the bytes; a mocha::Error is the expected refusal.
template <class Parse>
void expectParsedOrRefused(const std::string& bytes, Parse parse) {
  try {
    parse(bytes);
  } catch (const Error&) {
  }
}

}  // namespace mocha::fuzz
