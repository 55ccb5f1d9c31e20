// Files written by the BVH writer open in Blender's BVH importer with default options. Runs when
// `blender` is installed (apt-get install blender); skipped otherwise.
#include <gtest/gtest.h>

#include <string>

#include "mocha/format/bvh.h"
#include "model_fixtures.h"
#include "test_util.h"

namespace mocha {
namespace {

TEST(BlenderImport, WrittenFilesImportWithDefaultOptions) {
  if (test::runCommand("command -v blender").code != 0) GTEST_SKIP() << "blender not installed: Blender import test skipped";
  const std::string dir = test::tempDir("blender");
  Motion m = test::syntheticMotion(test::mochaSkeleton(), 45, 30);
  writeBvh(dir + "/cm.bvh", m, nullptr, {});
  BvhWriteOptions metres;
  metres.metres_per_unit = 1.0;
  writeBvh(dir + "/m.bvh", m, nullptr, metres);
  const std::string cmd = "blender -b --factory-startup --python " + std::string(MOCHA_SOURCE_DIR) + "/tests/tools/blender_import.py -- " +
                          dir + "/cm.bvh " + dir + "/m.bvh";
  const std::string out = test::runCommand(cmd).output;
  for (const char* f : {"/cm.bvh", "/m.bvh"})
    EXPECT_NE(out.find("IMPORT " + dir + f + " FINISHED 24 1 45"), std::string::npos) << out.substr(out.size() > 3000 ? out.size() - 3000 : 0);
}

TEST(BlenderImport, CharacterizedOutputImportsWithDefaultOptions) {
  if (test::runCommand("command -v blender").code != 0) GTEST_SKIP() << "blender not installed: Blender import test skipped";
  const std::string dir = test::tempDir("blender-chz");
  writeBvh(dir + "/in.bvh", test::syntheticMotion(test::mochaSkeleton(), 40, 30, 3), nullptr, {});
  const test::CommandResult r = test::runCommand(std::string(MOCHA_TOOL_PATH) + " characterize " + dir + "/in.bvh -q --model " +
                                                 test::toyCharacterBundle() + " --character giant -o " + dir + "/out.bvh");
  ASSERT_EQ(r.code, 0) << r.output;
  const std::string cmd = "blender -b --factory-startup --python " + std::string(MOCHA_SOURCE_DIR) + "/tests/tools/blender_import.py -- " +
                          dir + "/out.bvh";
  const std::string out = test::runCommand(cmd).output;
  EXPECT_NE(out.find("IMPORT " + dir + "/out.bvh FINISHED 24 1 40"), std::string::npos) << out.substr(out.size() > 3000 ? out.size() - 3000 : 0);
}

}  // namespace
}  // namespace mocha
