#include "mocha/core/file.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include "mocha/core/error.h"

namespace mocha {

namespace {

PathKind kindOf(mode_t mode) {
  if (S_ISREG(mode)) return PathKind::Regular;
  if (S_ISDIR(mode)) return PathKind::Folder;
  if (S_ISFIFO(mode)) return PathKind::Fifo;
  if (S_ISCHR(mode)) return PathKind::CharDevice;
  if (S_ISBLK(mode)) return PathKind::BlockDevice;
  if (S_ISSOCK(mode)) return PathKind::Socket;
  return PathKind::Other;
}

std::string errnoText(int e) { return std::strerror(e); }

}  // namespace

PathKind pathKind(const std::string& path) {
  struct stat st;
  if (::stat(path.c_str(), &st) != 0) return PathKind::Missing;
  return kindOf(st.st_mode);
}

const char* pathKindName(PathKind kind) {
  switch (kind) {
    case PathKind::Missing: return "missing";
    case PathKind::Regular: return "a regular file";
    case PathKind::Folder: return "a folder";
    case PathKind::Fifo: return "a FIFO (named pipe)";
    case PathKind::CharDevice: return "a character device";
    case PathKind::BlockDevice: return "a block device";
    case PathKind::Socket: return "a socket";
    case PathKind::Other: break;
  }
  return "not a regular file";
}

std::string readFile(const std::string& path, uint64_t max_bytes) {
  // Refuse what is not a regular file before opening it: opening a FIFO blocks until a writer
  // comes, and a device may never end. fstat() below catches a swap between the two looks.
  struct stat st;
  if (::stat(path.c_str(), &st) != 0) fail(path + ": cannot open for reading (" + errnoText(errno) + ")");
  auto refuse = [&](mode_t mode) {
    const PathKind k = kindOf(mode);
    if (k == PathKind::Folder) fail(path + ": is a folder, not a file");
    fail(path + ": is " + pathKindName(k) + ", not a regular file; mocha reads only regular files");
  };
  if (!S_ISREG(st.st_mode)) refuse(st.st_mode);
  const int fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) fail(path + ": cannot open for reading (" + errnoText(errno) + ")");
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  if (::fstat(fd, &st) != 0) fail(path + ": cannot read (" + errnoText(errno) + ")");
  if (!S_ISREG(st.st_mode)) refuse(st.st_mode);
  auto tooLarge = [&](uint64_t bytes) {
    fail(path + ": " + std::to_string(bytes) + " bytes, more than the " + std::to_string(max_bytes) + " this reader accepts");
  };
  if (uint64_t(st.st_size) > max_bytes) tooLarge(uint64_t(st.st_size));
  std::string data;
  data.reserve(size_t(st.st_size));
  char buf[1 << 16];
  for (;;) {
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n == 0) break;
    if (n < 0) {
      if (errno == EINTR) continue;
      fail(path + ": read error (" + errnoText(errno) + ")");
    }
    data.append(buf, size_t(n));
    if (data.size() > max_bytes) tooLarge(data.size());  // it grew while being read
  }
  return data;
}

bool sameFile(const std::string& a, const std::string& b) {
  struct stat sa, sb;
  if (::stat(a.c_str(), &sa) != 0 || ::stat(b.c_str(), &sb) != 0) return false;
  return sa.st_dev == sb.st_dev && sa.st_ino == sb.st_ino;
}

void refuseOverwritingInput(const std::string& output, const std::string& what, const std::string& input) {
  if (!sameFile(output, input)) return;
  // /dev/null and other devices may be named as both, harmlessly.
  if (pathKind(output) == PathKind::CharDevice) return;
  fail(what + " " + output + " is the input " + input + (output == input ? "" : " (the same file)") +
       ": writing it would destroy the input; choose another output");
}

void writeFileAtomic(const std::string& path, std::string_view data) {
  AtomicFile f(path);
  f.write(data.data(), data.size());
  f.commit();
}

namespace {

// Where writing `path` puts the bytes, and what is there now; throws for what cannot be written.
struct OutputTarget {
  std::string path;  // symbolic links resolved
  PathKind kind;
  mode_t mode = 0;   // of the existing file
};

OutputTarget resolveOutput(const std::string& path) {
  if (path.empty()) fail("an output path is empty");
  OutputTarget t{path, PathKind::Missing};
  struct stat st;
  if (::lstat(path.c_str(), &st) == 0 && S_ISLNK(st.st_mode)) {
    // Replace what the link points at, not the link.
    char* real = ::realpath(path.c_str(), nullptr);
    if (!real) fail(path + ": a symbolic link whose target cannot be reached (" + errnoText(errno) + ")");
    t.path = real;
    std::free(real);
  }
  if (::stat(t.path.c_str(), &st) == 0) {
    t.kind = kindOf(st.st_mode);
    t.mode = st.st_mode;
  }
  if (t.kind == PathKind::Folder) fail(path + ": is a folder; give a file name to write");
  if (t.kind != PathKind::Missing && t.kind != PathKind::Regular && t.kind != PathKind::CharDevice && t.kind != PathKind::Fifo)
    fail(path + ": is " + std::string(pathKindName(t.kind)) + "; mocha writes regular files, character devices and pipes only");
  if (t.kind == PathKind::Missing) {
    const size_t slash = t.path.find_last_of('/');
    const std::string dir = slash == std::string::npos ? "." : slash == 0 ? "/" : t.path.substr(0, slash);
    if (pathKind(dir) != PathKind::Folder) fail(path + ": the output folder does not exist");
  }
  return t;
}

}  // namespace

void checkWritable(const std::string& path) { (void)resolveOutput(path); }

AtomicFile::AtomicFile(const std::string& path) : path_(path) {
  const OutputTarget t = resolveOutput(path);
  target_ = t.path;
  const PathKind kind = t.kind;
  if (kind == PathKind::CharDevice || kind == PathKind::Fifo) {
    // Written through: renaming a file over /dev/null (as root) would replace the device. A FIFO
    // is opened without blocking, so one that nobody reads is an error instead of a hang.
    const int fd = ::open(target_.c_str(), O_WRONLY | O_CLOEXEC | (kind == PathKind::Fifo ? O_NONBLOCK : 0));
    if (fd < 0) {
      if (errno == ENXIO) fail(path + ": a FIFO (named pipe) that no process is reading");
      fail(path + ": cannot write (" + errnoText(errno) + ")");
    }
    if (kind == PathKind::Fifo) ::fcntl(fd, F_SETFL, ::fcntl(fd, F_GETFL) & ~O_NONBLOCK);
    file_ = ::fdopen(fd, "wb");
    if (!file_) {
      ::close(fd);
      fail(path + ": cannot write (" + errnoText(errno) + ")");
    }
    return;
  }
  tmp_ = target_ + ".tmp." + std::to_string(::getpid());
  int fd = -1;
  for (int attempt = 0; attempt < 2 && fd < 0; ++attempt) {
    // O_EXCL: never write through a file or link someone else put at the temporary name.
    fd = ::open(tmp_.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
    if (fd < 0 && errno == EEXIST && attempt == 0) ::unlink(tmp_.c_str());  // left by a crash of a process with our pid
  }
  if (fd < 0) fail(path + ": cannot write (" + errnoText(errno) + ")");
  if (kind == PathKind::Regular) (void)::fchmod(fd, t.mode & 07777);  // the replaced file's permissions
  file_ = ::fdopen(fd, "wb");
  if (!file_) {
    ::close(fd);
    ::unlink(tmp_.c_str());
    fail(path + ": cannot write (" + errnoText(errno) + ")");
  }
}

AtomicFile::~AtomicFile() {
  if (file_) {
    std::fclose(static_cast<std::FILE*>(file_));
    if (!tmp_.empty()) ::unlink(tmp_.c_str());
  }
}

void AtomicFile::write(const void* data, size_t bytes) {
  if (ok_ && bytes && std::fwrite(data, 1, bytes, static_cast<std::FILE*>(file_)) != bytes) ok_ = false;
}

void AtomicFile::patch(size_t offset, const void* data, size_t bytes) {
  if (tmp_.empty()) fail(path_ + ": a device or pipe cannot be patched after writing");
  std::FILE* f = static_cast<std::FILE*>(file_);
  if (!f) fail(path_ + ": already committed");
  const long end = std::ftell(f);
  if (end < 0 || offset + bytes > size_t(end)) fail(path_ + ": patch outside what was written");
  if (ok_ && (std::fseek(f, long(offset), SEEK_SET) != 0 || std::fwrite(data, 1, bytes, f) != bytes || std::fseek(f, end, SEEK_SET) != 0)) ok_ = false;
}

void AtomicFile::commit() {
  std::FILE* f = static_cast<std::FILE*>(file_);
  file_ = nullptr;
  bool ok = ok_ && std::fflush(f) == 0;
  if (tmp_.empty()) {
    // A device or pipe: nothing to sync or rename.
    ok = (std::fclose(f) == 0) && ok;
    if (!ok) fail(path_ + ": write failed (" + errnoText(errno) + ")");
    return;
  }
  ok = (::fsync(::fileno(f)) == 0) && ok;
  ok = (std::fclose(f) == 0) && ok;
  if (!ok) {
    ::unlink(tmp_.c_str());
    fail(path_ + ": write failed (disk full?)");
  }
  if (std::rename(tmp_.c_str(), target_.c_str()) != 0) {
    int e = errno;
    ::unlink(tmp_.c_str());
    fail(path_ + ": cannot rename temporary file into place (" + errnoText(e) + ")");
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

}  // namespace mocha
