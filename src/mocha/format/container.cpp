#include "mocha/format/container.h"

#include <cstring>

#include "mocha/core/error.h"
#include "mocha/core/file.h"

namespace mocha {

namespace {

const char kContainerEnd[8] = {'M', 'O', 'C', 'H', 'A', 'E', 'N', 'D'};

uint64_t u64At(std::string_view d, size_t at) {
  uint64_t v;
  std::memcpy(&v, d.data() + at, 8);
  return v;
}

}  // namespace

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

uint32_t containerVersion(std::string_view d, const std::string& path, const char (&magic)[8], const std::string& kind) {
  if (d.size() < 12 || std::memcmp(d.data(), magic, 8) != 0) fail(path + ": not a mocha " + kind);
  uint32_t version;
  std::memcpy(&version, d.data() + 8, 4);
  return version;
}

ContainerView viewContainer(std::string_view d, const std::string& path, const char (&magic)[8], uint32_t min_version,
                            uint32_t max_version, const std::string& kind) {
  if (d.size() < 36) containerVersion({}, path, magic, kind);  // "not a mocha <kind>"
  ContainerView v;
  v.version = containerVersion(d, path, magic, kind);
  if (v.version < min_version || v.version > max_version)
    fail(path + ": " + kind + " format version " + std::to_string(v.version) + ", this mocha reads " +
         (min_version == max_version ? std::to_string(min_version)
                                     : "versions " + std::to_string(min_version) + " to " + std::to_string(max_version)));
  const uint64_t hl = u64At(d, 12);
  if (hl > d.size() - 36) fail(path + ": truncated " + kind);
  const uint64_t bl = u64At(d, 20 + hl);
  const size_t body_at = 28 + hl;
  if (bl > d.size() - 36 - hl || body_at + bl + 16 != d.size() || std::memcmp(d.data() + d.size() - 8, kContainerEnd, 8) != 0)
    fail(path + ": truncated or corrupt " + kind);
  if (fnv1a(d.data() + body_at, bl, fnv1a(d.data(), body_at)) != u64At(d, body_at + bl))
    fail(path + ": corrupt " + kind + " (checksum mismatch)");
  v.header = d.substr(20, hl);
  v.body = d.substr(body_at, bl);
  return v;
}

ContainerView viewLegacyContainer(std::string_view d, const std::string& path, const char (&magic)[8], size_t header_bytes_at,
                                  const std::string& kind) {
  const size_t fixed = header_bytes_at + 8 + 16;  // the fields before the header, checksum, end marker
  if (d.size() < fixed) containerVersion({}, path, magic, kind);
  ContainerView v;
  v.version = containerVersion(d, path, magic, kind);
  const uint64_t hl = u64At(d, header_bytes_at);
  if (hl > d.size() - fixed) fail(path + ": truncated " + kind);
  if (std::memcmp(d.data() + d.size() - 8, kContainerEnd, 8) != 0) fail(path + ": truncated or corrupt " + kind + " (end marker missing)");
  const size_t body_at = header_bytes_at + 8 + hl;
  const size_t body_bytes = d.size() - 16 - body_at;
  if (fnv1a(d.data() + body_at, body_bytes, fnv1a(d.data(), body_at)) != u64At(d, d.size() - 16))
    fail(path + ": corrupt " + kind + " (checksum mismatch)");
  v.header = d.substr(header_bytes_at + 8, hl);
  v.body = d.substr(body_at, body_bytes);
  return v;
}

Container readContainer(const std::string& path, const char (&magic)[8], uint32_t expected, const std::string& kind) {
  return parseContainer(readFile(path), path, magic, expected, kind);
}

Container parseContainer(std::string_view d, const std::string& path, const char (&magic)[8], uint32_t expected, const std::string& kind) {
  const ContainerView v = viewContainer(d, path, magic, expected, expected, kind);
  return {std::string(v.header), std::string(v.body)};
}

}  // namespace mocha
