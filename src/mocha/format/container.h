// The one binary framing of mocha's files: model bundles, checkpoints, classifiers, encoded
// feature sets and dataset caches. Validated on load, written atomically.
//
// Layout (little-endian): an 8-byte magic naming the kind of file, u32 format version of that
// kind, u64 header bytes, the header (JSON), u64 body bytes, the body, u64 FNV-1a checksum of
// everything before it, "MOCHAEND". A kind with several parts (a bundle's sections, a cache's
// arrays) lists them in its header as offsets into the body.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

namespace mocha {

void writeContainer(const std::string& path, const char (&magic)[8], uint32_t version, const std::string& header,
                    const std::string& body);

struct Container {
  std::string header, body;
};
// Validates magic, version, sizes and checksum; errors name the path and `kind` ("checkpoint").
Container readContainer(const std::string& path, const char (&magic)[8], uint32_t version, const std::string& kind);
// The same on bytes already read; `path` names them in messages.
Container parseContainer(std::string_view bytes, const std::string& path, const char (&magic)[8], uint32_t version, const std::string& kind);

// The same without copying: header and body are views into `bytes`, and any version from
// `min_version` to `max_version` is accepted (returned in `version`).
struct ContainerView {
  uint32_t version = 0;
  std::string_view header, body;
};
ContainerView viewContainer(std::string_view bytes, const std::string& path, const char (&magic)[8], uint32_t min_version,
                            uint32_t max_version, const std::string& kind);

// The u32 version after the magic; throws "not a mocha <kind>" when the magic is not `magic`.
uint32_t containerVersion(std::string_view bytes, const std::string& path, const char (&magic)[8], const std::string& kind);

// Files written before the container framing, read for compatibility (model bundles version 1,
// dataset caches version 1): magic, u32 version, then the u64 header bytes at offset
// `header_bytes_at` (12, or 16 after a u32 of padding), the header, the body up to the checksum
// (no length of its own), u64 FNV-1a checksum of everything before it, "MOCHAEND".
ContainerView viewLegacyContainer(std::string_view bytes, const std::string& path, const char (&magic)[8],
                                  size_t header_bytes_at, const std::string& kind);

}  // namespace mocha
