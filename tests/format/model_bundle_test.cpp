#include "mocha/format/model_bundle.h"

#include <gtest/gtest.h>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "test_util.h"

namespace mocha {
namespace {

// A bundle with a valid header on the mocha24 skeleton and no sections yet.
ModelBundle headerOnlyBundle() {
  ModelBundle b;
  b.generator_json = R"({"channels": 16})";  // opaque to the bundle
  const SkeletonMap map = mapSkeleton(findProfile("mocha24"), test::mochaSkeleton(), "t");
  b.profile = map.profile;
  b.skeleton = map.skeleton;
  const size_t n = size_t(map.joints()) * kJointChannels;
  b.stats = {std::vector<float>(n, 0.f), std::vector<float>(n, 1.f), std::vector<float>(n, 0.f), std::vector<float>(n, 1.f),
             std::vector<float>(6, 0.f), std::vector<float>(6, 1.f)};
  return b;
}

TEST(ModelBundle, SectionsOfAnySizeAndCharactersRoundTrip) {
  ModelBundle b = headerOnlyBundle();
  // Odd sizes: the checksum must not depend on how the sections split the bytes.
  b.sections["generator"] = std::string(13, 'g');
  b.sections["character/a"] = std::string(7, 'a');
  b.sections["character/b"] = std::string(1, 'b');
  b.characters["a"] = R"({"description": "first"})";
  b.characters["b"] = R"({"description": "second"})";
  const std::string path = test::tempDir("bundle2") + "/m.mocha";
  writeModelBundle(path, b);
  ModelBundle r = readModelBundle(path);
  EXPECT_EQ(r.sections, b.sections);
  ASSERT_EQ(r.characters.size(), 2u);
  EXPECT_NE(r.characters.at("b").find("second"), std::string::npos);
  // A character without its section is refused when writing.
  b.characters["c"] = "{}";
  EXPECT_THROW(writeModelBundle(path, b), Error);
}

// Characters of another run on the same networks join a bundle, replacing those of their name;
// a bundle of other networks, or a character it does not hold, is refused.
TEST(ModelBundle, CharactersOfAnotherRunOnTheSameNetworksJoin) {
  ModelBundle base = headerOnlyBundle();
  base.sections["generator"] = "weights";
  base.sections["character/a"] = "old a";
  base.sections["character/b"] = "old b";
  base.characters["a"] = R"({"v": 1})";
  base.characters["b"] = R"({"v": 1})";
  ModelBundle other = base;
  other.sections["character/a"] = "new a";
  other.sections["character/c"] = "new c";
  other.characters["a"] = R"({"v": 2})";
  other.characters["c"] = R"({"v": 2})";
  const ModelBundle one = withCharactersOf(base, other, {"a"}, "other.mocha");
  EXPECT_EQ(one.sections.at("character/a"), "new a");
  EXPECT_EQ(one.sections.at("character/b"), "old b");
  EXPECT_EQ(one.characters.count("c"), 0u);
  const ModelBundle all = withCharactersOf(base, other, {}, "other.mocha");
  EXPECT_EQ(all.characters.size(), 3u);
  EXPECT_EQ(all.sections.at("character/c"), "new c");
  EXPECT_EQ(all.sections.at("character/b"), "old b");
  try {
    withCharactersOf(base, other, {"d"}, "other.mocha");
    FAIL() << "took a character the bundle does not hold";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("other.mocha: no character 'd'"), std::string::npos) << e.what();
  }
  other.sections["generator"] = "retrained";
  try {
    withCharactersOf(base, other, {"a"}, "other.mocha");
    FAIL() << "took characters trained on other networks";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("other.mocha: its generator is not the base bundle's"), std::string::npos) << e.what();
  }
}

// Bundles written before the container framing (version 1, the shipped model's) still load;
// damage to them is still found.
TEST(ModelBundle, VersionOneFilesStillLoad) {
  ModelBundle b = headerOnlyBundle();
  b.sections["generator"] = std::string(13, 'g');
  b.sections["character/a"] = std::string(7, 'a');
  b.characters["a"] = R"({"description": "first"})";
  const std::string dir = test::tempDir("bundle-v1");
  writeModelBundle(dir + "/current.mocha", b);
  const std::string v1 = test::legacyFraming(test::containerParts(readFile(dir + "/current.mocha")), false);
  writeFileAtomic(dir + "/v1.mocha", v1);
  const ModelBundle r = readModelBundle(dir + "/v1.mocha");
  EXPECT_EQ(r.sections, b.sections);
  EXPECT_EQ(r.characters.size(), 1u);
  std::string damaged = v1;
  damaged[v1.size() - 20] ^= 1;
  writeFileAtomic(dir + "/bad.mocha", damaged);
  try {
    readModelBundle(dir + "/bad.mocha");
    FAIL() << "a damaged version-1 bundle was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("checksum"), std::string::npos) << e.what();
  }
  std::string future = readFile(dir + "/current.mocha");
  future[8] = 7;
  writeFileAtomic(dir + "/future.mocha", future);
  try {
    readModelBundle(dir + "/future.mocha");
    FAIL() << "a version-7 bundle was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("format version 7, this mocha reads versions 1 to 3"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace mocha
