// mocha train classifier as a user runs it (stage 1 and 2 are run in mocha_characterize_test).
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "data_fixtures.h"
#include "test_util.h"

namespace mocha {
namespace {

test::CommandResult run(const std::string& args) { return test::runCommand(std::string(MOCHA_TOOL_PATH) + " " + args); }
bool contains(const std::string& s, const std::string& needle) { return s.find(needle) != std::string::npos; }

TEST(CliTrain, ClassifierTrainsAndSavesAVersionedFile) {
  const std::string data = test::makeBandaiLikeDataset("toy", {"walk", "run"}, {"normal", "proud"}, 3, 60);
  const std::string dir = test::tempDir("cli-cls");
  test::CommandResult r = run("dataset build -q --data " + data + " -o " + dir + "/toy.mdc --fps 30 --window 16");
  ASSERT_EQ(r.code, 0) << r.output;
  r = run("train classifier -q --data " + dir + "/toy.mdc --label content -o " + dir + "/cls --steps 5 --batch 4 --threads 1");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, "classifier: " + dir + "/cls/content.mcl")) << r.output;
  EXPECT_TRUE(std::filesystem::exists(dir + "/cls/losses.csv"));
  r = run("train classifier -q --data " + dir + "/toy.mdc --label mood -o " + dir + "/cls2 --steps 5");
  EXPECT_EQ(r.code, 1);
  EXPECT_TRUE(contains(r.output, "--label must be 'style' or 'content'")) << r.output;
}

}  // namespace
}  // namespace mocha
