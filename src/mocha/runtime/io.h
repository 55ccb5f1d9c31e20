// File helpers shared by every reader and writer.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

namespace mocha {

// Whole file as bytes; throws mocha::Error naming the path when it cannot be read.
std::string readFile(const std::string& path);

// Writes `data` to a temporary file beside `path`, flushes it, then renames it over `path`, so a
// reader never sees half a file and a failed write leaves no partial output. Throws mocha::Error.
void writeFileAtomic(const std::string& path, std::string_view data);

// Streaming form of writeFileAtomic for large files: write() appends to the temporary file,
// commit() flushes and renames it into place. Destroyed without commit(), it removes the
// temporary file and leaves any existing file at `path` untouched.
class AtomicFile {
 public:
  explicit AtomicFile(const std::string& path);
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;
  void write(const void* data, size_t bytes);
  void commit();
  const std::string& path() const { return path_; }

 private:
  std::string path_, tmp_;
  void* file_ = nullptr;
  bool ok_ = true;
};

// 64-bit FNV-1a (over 8-byte words), for content checksums in our binary files.
uint64_t fnv1a(const void* data, size_t bytes, uint64_t seed = 14695981039346656037ull);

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

}  // namespace mocha
