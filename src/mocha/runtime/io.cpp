#include "mocha/runtime/io.h"

#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>

#include "mocha/runtime/error.h"

namespace mocha {

std::string readFile(const std::string& path) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) fail(path + ": cannot open for reading (" + std::strerror(errno) + ")");
  std::string data;
  char buf[1 << 16];
  if (std::fseek(f, 0, SEEK_END) == 0) {
    long size = std::ftell(f);
    if (size > 0) data.reserve(size_t(size));
    std::rewind(f);
  }
  size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) data.append(buf, n);
  const bool bad = std::ferror(f) != 0;
  std::fclose(f);
  if (bad) fail(path + ": read error (is it a folder?)");
  return data;
}

void writeFileAtomic(const std::string& path, std::string_view data) {
  AtomicFile f(path);
  f.write(data.data(), data.size());
  f.commit();
}

AtomicFile::AtomicFile(const std::string& path) : path_(path), tmp_(path + ".tmp." + std::to_string(::getpid())) {
  file_ = std::fopen(tmp_.c_str(), "wb");
  if (!file_) fail(path + ": cannot write (" + std::strerror(errno) + ")");
}

AtomicFile::~AtomicFile() {
  if (file_) {
    std::fclose(static_cast<std::FILE*>(file_));
    std::remove(tmp_.c_str());
  }
}

void AtomicFile::write(const void* data, size_t bytes) {
  if (bytes && std::fwrite(data, 1, bytes, static_cast<std::FILE*>(file_)) != bytes) ok_ = false;
}

void AtomicFile::commit() {
  std::FILE* f = static_cast<std::FILE*>(file_);
  file_ = nullptr;
  bool ok = ok_ && std::fflush(f) == 0;
  ok = (::fsync(::fileno(f)) == 0) && ok;
  ok = (std::fclose(f) == 0) && ok;
  if (!ok) {
    std::remove(tmp_.c_str());
    fail(path_ + ": write failed (disk full?)");
  }
  if (std::rename(tmp_.c_str(), path_.c_str()) != 0) {
    int e = errno;
    std::remove(tmp_.c_str());
    fail(path_ + ": cannot rename temporary file into place (" + std::strerror(e) + ")");
  }
}

uint64_t fnv1a(const void* data, size_t bytes, uint64_t h) {
  // FNV-1a over 8-byte little-endian words (then the tail bytes): 8x faster than byte-wise and
  // as good at catching truncation and flipped bits, which is all our files need.
  const unsigned char* p = static_cast<const unsigned char*>(data);
  size_t i = 0;
  for (; i + 8 <= bytes; i += 8) {
    uint64_t w;
    std::memcpy(&w, p + i, 8);
    h ^= w;
    h *= 1099511628211ull;
  }
  for (; i < bytes; ++i) {
    h ^= p[i];
    h *= 1099511628211ull;
  }
  return h;
}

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
  const std::string d = readFile(path);
  if (d.size() < 36 || std::memcmp(d.data(), magic, 8) != 0) fail(path + ": not a mocha " + kind);
  uint32_t version;
  uint64_t hl, bl;
  std::memcpy(&version, d.data() + 8, 4);
  if (version != expected)
    fail(path + ": " + kind + " format version " + std::to_string(version) + ", this mocha reads " + std::to_string(expected));
  std::memcpy(&hl, d.data() + 12, 8);
  if (hl > d.size() || 20 + hl + 8 > d.size()) fail(path + ": truncated " + kind);
  std::memcpy(&bl, d.data() + 20 + hl, 8);
  const size_t body_at = 28 + hl;
  if (bl > d.size() || body_at + bl + 16 != d.size() || std::memcmp(d.data() + d.size() - 8, kContainerEnd, 8) != 0)
    fail(path + ": truncated or corrupt " + kind);
  uint64_t stored;
  std::memcpy(&stored, d.data() + body_at + bl, 8);
  if (fnv1a(d.data() + body_at, bl, fnv1a(d.data(), body_at)) != stored) fail(path + ": corrupt " + kind + " (checksum mismatch)");
  return {d.substr(20, hl), d.substr(body_at, bl)};
}

}  // namespace mocha
