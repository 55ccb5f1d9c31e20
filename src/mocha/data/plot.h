// Line plots as SVG files (no libtorch): the trainer's loss curves and the time-to-quality
// curves of `mocha plot`, from CSV files of numbers with a header row.
#pragma once

#include <map>
#include <string>
#include <vector>

namespace mocha {

// A CSV of numbers with a header row, by column name; rows keep their order. Cells that are not
// numbers read as NaN (and are left out of plots). Throws mocha::Error naming the file when it
// cannot be read or has no header.
struct CsvTable {
  std::vector<std::string> names;
  std::map<std::string, std::vector<double>> columns;
  size_t rows() const { return columns.empty() ? 0 : columns.begin()->second.size(); }
  bool has(const std::string& name) const { return columns.count(name) > 0; }
};
CsvTable readCsvTable(const std::string& path);

struct Curve {
  std::string label;
  std::vector<double> x, y;
};

struct LinePlotOptions {
  std::string title, x_label, y_label;
  bool log_y = false;  // decades on the y axis (values <= 0 left out)
  double width = 900, height = 500;  // the legend's column widens the image for long labels
};

// Writes `curves` (NaN points left out) to `svg_path` atomically. Returns false (writing
// nothing) when no curve has a point to draw.
bool writeLinePlot(const std::string& svg_path, const std::vector<Curve>& curves, const LinePlotOptions& options);

}  // namespace mocha
