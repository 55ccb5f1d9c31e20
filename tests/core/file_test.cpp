#include "mocha/core/file.h"

#include <gtest/gtest.h>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <thread>

#include "mocha/core/error.h"
#include "test_util.h"

namespace mocha {
namespace {

TEST(Io, AWriteThatNeverCommitsLeavesNothing) {
  const std::string dir = test::tempDir("io");
  // A write that never commits leaves nothing behind.
  {
    AtomicFile f(dir + "/never.bin");
    f.write("x", 1);
  }
  EXPECT_FALSE(std::filesystem::exists(dir + "/never.bin"));
}

TEST(Io, APatchOverwritesWhatWasWrittenAndNothingElse) {
  const std::string dir = test::tempDir("io-patch"), path = dir + "/counted.txt";
  {
    AtomicFile f(path);
    f.write("count:    0\n", 12);
    f.write("rest\n", 5);
    f.patch(6, "   42", 5);
    f.write("more\n", 5);
    EXPECT_THROW(f.patch(21, "xx", 2), Error);  // past the 22 bytes written
    f.commit();
  }
  EXPECT_EQ(readFile(path), "count:   42\nrest\nmore\n");
}

std::string errorOfRead(const std::string& path, uint64_t max = kMaxReadBytes) {
  try {
    readFile(path, max);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

std::string errorOfWrite(const std::string& path) {
  try {
    writeFileAtomic(path, "data");
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

// Only regular files are read: the other kinds are refused by name, at once (a FIFO would block,
// a device would never end), and so is a file over the size limit.
TEST(Io, ReadsOnlyRegularFilesOfBoundedSize) {
  const std::string dir = test::tempDir("io-read");
  EXPECT_NE(errorOfRead(dir).find(dir + ": is a folder, not a file"), std::string::npos) << errorOfRead(dir);
  const std::string fifo = dir + "/fifo";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  EXPECT_NE(errorOfRead(fifo).find(fifo + ": is a FIFO (named pipe), not a regular file"), std::string::npos) << errorOfRead(fifo);
  EXPECT_EQ(pathKind(fifo), PathKind::Fifo);
  if (pathKind("/dev/zero") == PathKind::CharDevice) {
    EXPECT_NE(errorOfRead("/dev/zero").find("/dev/zero: is a character device, not a regular file"), std::string::npos);
  } else {
    GTEST_LOG_(INFO) << "no /dev/zero here: the device case was skipped";
  }
  writeFileAtomic(dir + "/f", std::string(100, 'x'));
  EXPECT_EQ(readFile(dir + "/f", 100).size(), 100u);
  EXPECT_NE(errorOfRead(dir + "/f", 99).find("100 bytes, more than the 99 this reader accepts"), std::string::npos);
  // Through a symbolic link: the target is read.
  std::filesystem::create_symlink(dir + "/f", dir + "/link");
  EXPECT_EQ(readFile(dir + "/link").size(), 100u);
}

// Outputs: devices and pipes are written through and stay what they are; folders are refused;
// a symbolic link keeps pointing at its target, which gets the new bytes; a replaced file keeps
// its permissions.
TEST(Io, WritesNeverReplaceWhatIsNotARegularFile) {
  const std::string dir = test::tempDir("io-write");
  if (pathKind("/dev/null") == PathKind::CharDevice) {
    writeFileAtomic("/dev/null", "discarded");
    EXPECT_EQ(pathKind("/dev/null"), PathKind::CharDevice);
    checkWritable("/dev/null");
  } else {
    GTEST_LOG_(INFO) << "no /dev/null here: the device case was skipped";
  }
  EXPECT_NE(errorOfWrite(dir).find(dir + ": is a folder"), std::string::npos) << errorOfWrite(dir);
  EXPECT_NE(errorOfWrite(dir + "/none/x").find("the output folder does not exist"), std::string::npos);
  EXPECT_THROW(checkWritable(dir + "/none/x"), Error);
  // A FIFO nobody reads: an error, not a hang. With a reader: written through, still a FIFO.
  const std::string fifo = dir + "/fifo";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  EXPECT_NE(errorOfWrite(fifo).find("a FIFO (named pipe) that no process is reading"), std::string::npos) << errorOfWrite(fifo);
  std::string got;
  std::thread reader([&] {
    std::ifstream in(fifo);  // blocks until the writer opens
    std::getline(in, got);
  });
  bool written = false;
  for (int i = 0; i < 500 && !written; ++i) {
    try {
      writeFileAtomic(fifo, "through the pipe\n");
      written = true;
    } catch (const Error&) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));  // the reader has not opened yet
    }
  }
  if (!written) {
    ADD_FAILURE() << "never written through the FIFO";
    ::close(::open(fifo.c_str(), O_WRONLY));  // release the reader
  }
  reader.join();
  EXPECT_EQ(got, "through the pipe");
  EXPECT_EQ(pathKind(fifo), PathKind::Fifo);
  // A symbolic link: the target is replaced, the link stays a link.
  const std::string target = dir + "/target.txt", link = dir + "/link.txt";
  writeFileAtomic(target, "old");
  ASSERT_EQ(::chmod(target.c_str(), 0640), 0);
  std::filesystem::create_symlink(target, link);
  writeFileAtomic(link, "new");
  EXPECT_TRUE(std::filesystem::is_symlink(link));
  EXPECT_EQ(readFile(target), "new");
  struct stat st;
  ASSERT_EQ(::stat(target.c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0640u);
  // A link to nowhere is refused rather than replaced by a file.
  std::filesystem::create_symlink(dir + "/missing/file", dir + "/dangling");
  EXPECT_NE(errorOfWrite(dir + "/dangling").find("a symbolic link whose target cannot be reached"), std::string::npos);
  EXPECT_TRUE(std::filesystem::is_symlink(dir + "/dangling"));
}

// The same file through another name (a symbolic or a hard link) is recognised, and an output
// that is an input is refused naming both.
TEST(Io, AnOutputThatIsTheInputIsRefused) {
  const std::string dir = test::tempDir("io-same");
  const std::string a = dir + "/a.bvh", sym = dir + "/sym.bvh", hard = dir + "/hard.bvh", b = dir + "/b.bvh";
  writeFileAtomic(a, "a");
  writeFileAtomic(b, "b");
  std::filesystem::create_symlink(a, sym);
  std::filesystem::create_hard_link(a, hard);
  EXPECT_TRUE(sameFile(a, sym));
  EXPECT_TRUE(sameFile(a, hard));
  EXPECT_FALSE(sameFile(a, b));
  EXPECT_FALSE(sameFile(a, dir + "/missing"));
  refuseOverwritingInput(b, "-o", a);
  refuseOverwritingInput(dir + "/new.bvh", "-o", a);
  try {
    refuseOverwritingInput(sym, "-o", a);
    ADD_FAILURE() << "accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("-o " + sym + " is the input " + a + " (the same file)"), std::string::npos) << e.what();
  }
  EXPECT_EQ(readFile(a), "a");
}

}  // namespace
}  // namespace mocha
