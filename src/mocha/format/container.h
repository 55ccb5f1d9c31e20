// The one binary framing of mocha's files (model bundles, checkpoints, classifiers, dataset
// caches): a magic, a format version, a JSON header and a body, checksummed. Validated on load,
// written atomically.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

namespace mocha {

// The container of checkpoints and classifiers (little-endian): an 8-byte magic, u32 format
// version, u64 header bytes, header (JSON), u64 body bytes, body, u64 FNV-1a checksum of
// everything before it, "MOCHAEND". Written atomically.
void writeContainer(const std::string& path, const char (&magic)[8], uint32_t version, const std::string& header,
                    const std::string& body);
struct Container {
  std::string header, body;
};
// Validates magic, version, sizes and checksum; errors name the path and `kind` ("checkpoint").
Container readContainer(const std::string& path, const char (&magic)[8], uint32_t version, const std::string& kind);
// The same on bytes already read; `path` names them in messages.
Container parseContainer(std::string_view bytes, const std::string& path, const char (&magic)[8], uint32_t version, const std::string& kind);

}  // namespace mocha
