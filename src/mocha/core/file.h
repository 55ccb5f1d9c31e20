// File helpers shared by every reader and writer: what a path is, bounded whole-file reads,
// atomic writes, checksums.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

namespace mocha {

// What a path names (symbolic links followed), for refusing the wrong kind of file by name.
enum class PathKind { Missing, Regular, Folder, Fifo, CharDevice, BlockDevice, Socket, Other };
PathKind pathKind(const std::string& path);
const char* pathKindName(PathKind kind);  // "a folder", "a FIFO (named pipe)", ...

// The most bytes readFile() takes by default: far above any motion, model or dataset cache, far
// below what would exhaust memory.
constexpr uint64_t kMaxReadBytes = uint64_t(8) << 30;

// Whole file as bytes. Only regular files are read: a folder, FIFO, device or socket is refused by
// name before it is opened (a FIFO would block, /dev/zero would never end), and so is a file
// larger than `max_bytes`. Throws mocha::Error naming the path.
std::string readFile(const std::string& path, uint64_t max_bytes = kMaxReadBytes);

// True when both paths exist and name the same file (through symbolic links and hard links).
bool sameFile(const std::string& a, const std::string& b);

// Throws when `output` is the same file as `input`, naming both: writing it would destroy the
// input. `what` names the output's flag ("-o").
void refuseOverwritingInput(const std::string& output, const std::string& what, const std::string& input);

// Fails now, before any work, where writing `path` would fail for what the path is: a folder, a
// block device or socket, a link to nowhere, or a folder that does not exist. Names the path.
void checkWritable(const std::string& path);

// Writes `data` to `path`, so that a reader never sees half a file and a failed write leaves no
// partial output: to a temporary file beside it that is flushed and then renamed over it. A
// symbolic link is followed (its target is replaced, the link stays). A character device or a
// pipe (/dev/null, /dev/stdout, a FIFO with a reader) is written through, never renamed over; a
// folder, block device or socket is refused. Throws mocha::Error naming the path.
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
  // Overwrites `bytes` already written at `offset` (a count in a header, once known); a file
  // written through to a device or pipe cannot be patched (throws).
  void patch(size_t offset, const void* data, size_t bytes);
  void commit();
  const std::string& path() const { return path_; }

 private:
  std::string path_;    // as given, for messages
  std::string target_;  // where the bytes go: path_ with symbolic links resolved
  std::string tmp_;     // empty when writing through to a device or pipe
  void* file_ = nullptr;
  bool ok_ = true;
};

// 64-bit FNV-1a (over 8-byte words), for content checksums in our binary files.
uint64_t fnv1a(const void* data, size_t bytes, uint64_t seed = 14695981039346656037ull);

}  // namespace mocha
