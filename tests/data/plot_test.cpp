#include "mocha/data/plot.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "test_util.h"

namespace mocha {
namespace {

TEST(Plot, CsvColumnsReadByNameWithGapsAsNaN) {
  const std::string dir = test::tempDir("plot"), path = dir + "/v.csv";
  writeFileAtomic(path, "step,hours,sra\n500,0.25,0.5\n1000,0.5,x\n1500,0.75\n");
  const CsvTable t = readCsvTable(path);
  ASSERT_EQ(t.names, (std::vector<std::string>{"step", "hours", "sra"}));
  ASSERT_EQ(t.rows(), 3u);
  EXPECT_DOUBLE_EQ(t.columns.at("hours")[2], 0.75);
  EXPECT_DOUBLE_EQ(t.columns.at("sra")[0], 0.5);
  EXPECT_TRUE(std::isnan(t.columns.at("sra")[1]));  // not a number
  EXPECT_TRUE(std::isnan(t.columns.at("sra")[2]));  // missing
  try {
    readCsvTable(dir + "/missing.csv");
    ADD_FAILURE() << "a missing file was read";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("missing.csv"), std::string::npos);
  }
}

TEST(Plot, LinePlotDrawsEveryCurveAndRefusesAnEmptyOne) {
  const std::string dir = test::tempDir("plot-svg"), svg = dir + "/p.svg";
  LinePlotOptions o;
  o.title = "error <cm> & hours";
  o.x_label = "hours";
  std::vector<Curve> curves = {{"fast", {0, 1, 2}, {30, 10, 5}}, {"slow", {0, 2, 4}, {35, 20, std::nan("")}}};
  ASSERT_TRUE(writeLinePlot(svg, curves, o));
  const std::string text = readFile(svg);
  EXPECT_EQ(text.rfind("<svg", 0), 0u);
  EXPECT_NE(text.find(">fast<"), std::string::npos);
  EXPECT_NE(text.find(">slow<"), std::string::npos);
  EXPECT_NE(text.find("error &lt;cm&gt; &amp; hours"), std::string::npos);  // escaped
  size_t lines = 0;
  for (size_t p = text.find("<polyline"); p != std::string::npos; p = text.find("<polyline", p + 1)) ++lines;
  EXPECT_EQ(lines, 2u);
  // Nothing to draw: nothing written.
  const std::string empty = dir + "/e.svg";
  EXPECT_FALSE(writeLinePlot(empty, {{"none", {1}, {std::nan("")}}}, o));
  EXPECT_FALSE(std::filesystem::exists(empty));
  o.log_y = true;  // values <= 0 cannot be drawn on a log axis
  EXPECT_FALSE(writeLinePlot(empty, {{"zero", {1, 2}, {0, -1}}}, o));
}

}  // namespace
}  // namespace mocha
