#include "mocha/view/page.h"

#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/format/bvh.h"
#include "test_util.h"

namespace mocha {
namespace {

// The JSON of the page's data block.
nlohmann::json pageData(const std::string& page) {
  const std::string open = "<script type=\"application/json\" id=\"mocha-data\">";
  const size_t a = page.find(open);
  EXPECT_NE(a, std::string::npos);
  const size_t b = page.find("</script>", a);
  return nlohmann::json::parse(page.substr(a + open.size(), b - a - open.size()));
}

TEST(ViewerPage, CarriesEveryFileAndItsUnitsRateAndToes) {
  const std::string dir = test::tempDir("view");
  const Motion m = test::syntheticMotion(test::mochaSkeleton(), 40, 30, 3);
  writeBvh(dir + "/a.bvh", m, nullptr);
  writeBvh(dir + "/b.bvh", test::syntheticMotion(test::mochaSkeleton(), 25, 60, 4), nullptr, {0.001, 6});
  const ViewerMotion a = loadViewerMotion(dir + "/a.bvh"), b = loadViewerMotion(dir + "/b.bvh", "fast </script> one");
  EXPECT_EQ(a.name, "a");
  EXPECT_EQ(a.frames, 40);
  EXPECT_NEAR(a.metres_per_unit, 0.01, 1e-12);
  EXPECT_NEAR(b.metres_per_unit, 0.001, 1e-12);
  EXPECT_NEAR(b.frame_time, 1.0 / 60, 1e-6);
  ASSERT_EQ(a.toes.size(), 2u);  // the mocha profile's toes were found
  ViewerOptions o;
  o.title = "walk <into> feminine";
  o.overlay = true;
  const std::string page = viewerPage({a, b}, o);
  // Every marker replaced, the title escaped, the name's "</script>" unable to end the block.
  for (const char* marker : {"@TITLE@", "@DATA@", "@IMPORTMAP@"}) EXPECT_EQ(page.find(marker), std::string::npos) << marker;
  EXPECT_NE(page.find("<title>walk &lt;into&gt; feminine</title>"), std::string::npos);
  const nlohmann::json d = pageData(page);
  ASSERT_EQ(d["motions"].size(), 2u);
  EXPECT_EQ(d["motions"][0]["bvh"].get<std::string>(), readFile(dir + "/a.bvh"));
  EXPECT_EQ(d["motions"][1]["name"].get<std::string>(), "fast </script> one");
  EXPECT_EQ(d["motions"][1]["frames"].get<int>(), 25);
  EXPECT_TRUE(d["overlay"].get<bool>());
  // three.js, its loaders and the page's script are inlined as modules.
  for (const char* module : {"\"three\":\"data:text/javascript;base64,", "\"three/addons/loaders/BVHLoader.js\":\"data:",
                             "\"three/addons/controls/OrbitControls.js\":\"data:", "\"mocha-viewer\":\"data:"})
    EXPECT_NE(page.find(module), std::string::npos) << module;
}

TEST(ViewerPage, BadInputIsRefusedByName) {
  const std::string dir = test::tempDir("viewbad");
  writeFileAtomic(dir + "/broken.bvh", "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n");
  try {
    loadViewerMotion(dir + "/broken.bvh");
    ADD_FAILURE() << "a broken file was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("broken.bvh"), std::string::npos) << e.what();
  }
  EXPECT_THROW(viewerPage({}, {}), Error);
  const std::string path = dir + "/ok.bvh";
  writeBvh(path, test::syntheticMotion(test::mochaSkeleton(), 5, 30, 1), nullptr);
  const ViewerMotion m = loadViewerMotion(path);
  EXPECT_THROW(viewerPage(std::vector<ViewerMotion>(kMaxViewerMotions + 1, m), {}), Error);
  EXPECT_NO_THROW(viewerPage(std::vector<ViewerMotion>(kMaxViewerMotions, m), {}));
}

}  // namespace
}  // namespace mocha
