#include "mocha/format/container.h"

#include <gtest/gtest.h>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "test_util.h"

namespace mocha {
namespace {

const char kMagic[8] = {'M', 'O', 'C', 'H', 'A', 'T', 'S', 'T'};

std::string errorOf(const std::string& path, uint32_t version = 3) {
  try {
    readContainer(path, kMagic, version, "test file");
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

TEST(Container, RoundTripAndRejectDamage) {
  const std::string dir = test::tempDir("container");
  const std::string path = dir + "/c.bin";
  writeContainer(path, kMagic, 3, R"({"a": 1})", std::string("body\0bytes", 10));
  Container c = readContainer(path, kMagic, 3, "test file");
  EXPECT_EQ(c.header, R"({"a": 1})");
  EXPECT_EQ(c.body, std::string("body\0bytes", 10));
  const std::string bytes = readFile(path);
  EXPECT_NE(errorOf(path, 4).find("test file format version 3, this mocha reads 4"), std::string::npos);
  writeFileAtomic(path, bytes.substr(0, bytes.size() - 3));
  EXPECT_NE(errorOf(path).find(path + ": truncated or corrupt test file"), std::string::npos);
  std::string flip = bytes;
  flip[22] ^= 1;
  writeFileAtomic(path, flip);
  EXPECT_NE(errorOf(path).find("checksum mismatch"), std::string::npos);
  writeFileAtomic(path, "MOCHAXXX" + bytes.substr(8));
  EXPECT_NE(errorOf(path).find("not a mocha test file"), std::string::npos);
  EXPECT_NE(errorOf(dir + "/missing").find("cannot open"), std::string::npos);
}


}  // namespace
}  // namespace mocha
