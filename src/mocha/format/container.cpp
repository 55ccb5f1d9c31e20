#include "mocha/format/container.h"

#include <cstring>

#include "mocha/core/error.h"
#include "mocha/core/file.h"

namespace mocha {

namespace {
const char kContainerEnd[8] = {'M', 'O', 'C', 'H', 'A', 'E', 'N', 'D'};
}

void writeContainer(const std::string& path, const char (&magic)[8], uint32_t version, const std::string& header,
                    const std::string& body) {
  std::string head(magic, 8);
  const uint64_t hl = header.size(), bl = body.size();
  head.append(reinterpret_cast<const char*>(&version), 4);
  head.append(reinterpret_cast<const char*>(&hl), 8);
  head += header;
  head.append(reinterpret_cast<const char*>(&bl), 8);
  const uint64_t sum = fnv1a(body.data(), body.size(), fnv1a(head.data(), head.size()));
  AtomicFile f(path);
  f.write(head.data(), head.size());
  f.write(body.data(), body.size());
  f.write(&sum, 8);
  f.write(kContainerEnd, 8);
  f.commit();
}

Container readContainer(const std::string& path, const char (&magic)[8], uint32_t expected, const std::string& kind) {
  return parseContainer(readFile(path), path, magic, expected, kind);
}

Container parseContainer(std::string_view d, const std::string& path, const char (&magic)[8], uint32_t expected, const std::string& kind) {
  if (d.size() < 36 || std::memcmp(d.data(), magic, 8) != 0) fail(path + ": not a mocha " + kind);
  uint32_t version;
  uint64_t hl, bl;
  std::memcpy(&version, d.data() + 8, 4);
  if (version != expected)
    fail(path + ": " + kind + " format version " + std::to_string(version) + ", this mocha reads " + std::to_string(expected));
  std::memcpy(&hl, d.data() + 12, 8);
  if (hl > d.size() - 36) fail(path + ": truncated " + kind);
  std::memcpy(&bl, d.data() + 20 + hl, 8);
  const size_t body_at = 28 + hl;
  if (bl > d.size() - 36 - hl || body_at + bl + 16 != d.size() || std::memcmp(d.data() + d.size() - 8, kContainerEnd, 8) != 0)
    fail(path + ": truncated or corrupt " + kind);
  uint64_t stored;
  std::memcpy(&stored, d.data() + body_at + bl, 8);
  if (fnv1a(d.data() + body_at, bl, fnv1a(d.data(), body_at)) != stored) fail(path + ": corrupt " + kind + " (checksum mismatch)");
  return {std::string(d.substr(20, hl)), std::string(d.substr(body_at, bl))};
}

}  // namespace mocha
