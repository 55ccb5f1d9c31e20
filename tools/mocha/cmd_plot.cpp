// mocha plot: line plots of CSV columns from several runs in one SVG (the time-to-quality curves:
// validation.csv of `mocha train`, quality curves of `mocha eval --curve`).
#include <cmath>
#include <cstdio>
#include <memory>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/data/plot.h"
#include "commands.h"
#include "options.h"

namespace mocha::cli {

namespace {

struct PlotArgs {
  std::vector<std::string> series;  // LABEL=CSV
  std::string out, x = "hours", y, title, x_label, y_label;
  double y_scale = 1;
  bool log_y = false;
};

void runPlot(const PlotArgs& a) {
  std::vector<Curve> curves;
  for (const std::string& s : a.series) {
    const size_t eq = s.find('=');
    if (eq == std::string::npos || eq == 0 || eq + 1 == s.size()) fail("plot: a series must be LABEL=CSV, not '" + s + "'");
    const std::string label = s.substr(0, eq), path = s.substr(eq + 1);
    refuseOverwritingInput(a.out, "-o", path);
    const CsvTable t = readCsvTable(path);
    for (const std::string& col : {a.x, a.y})
      if (!t.has(col)) {
        std::string names;
        for (const auto& n : t.names) names += (names.empty() ? "" : ", ") + n;
        fail(path + ": no column '" + col + "' (it has " + names + ")");
      }
    Curve c{label, t.columns.at(a.x), t.columns.at(a.y)};
    for (double& v : c.y) v *= a.y_scale;
    curves.push_back(std::move(c));
  }
  LinePlotOptions o;
  o.title = a.title.empty() ? a.y + " against " + a.x : a.title;
  o.x_label = a.x_label.empty() ? a.x : a.x_label;
  o.y_label = a.y_label.empty() ? a.y : a.y_label;
  o.log_y = a.log_y;
  if (!writeLinePlot(a.out, curves, o)) fail("plot: no point to draw (every " + a.x + "/" + a.y + " pair is empty or not a number)");
  std::printf("wrote %s: %zu series\n", a.out.c_str(), curves.size());
}

}  // namespace

void addPlotCommands(CLI::App& app) {
  auto a = std::make_shared<PlotArgs>();
  auto* p = app.add_subcommand("plot", "Plot a CSV column against another for several runs (SVG): time-to-quality curves");
  p->add_option("series", a->series, "LABEL=CSV, one per curve (validation.csv, a quality curve from 'mocha eval --curve')")->required();
  p->add_option("-o,--out", a->out, "SVG file to write")->required();
  p->add_option("--x", a->x, "Column on the x axis")->capture_default_str();
  p->add_option("--y", a->y, "Column on the y axis (e.g. identity_mpjpe_cm, reconstruction_sra1)")->required();
  p->add_option("--y-scale", a->y_scale, "Factor applied to y (100: fractions as %)")->capture_default_str()->check(RealIn(-1e9, 1e9));
  p->add_option("--title", a->title, "Title (default: Y against X)");
  p->add_option("--x-label", a->x_label, "x-axis label (default: the column)");
  p->add_option("--y-label", a->y_label, "y-axis label (default: the column)");
  p->add_flag("--log-y", a->log_y, "Logarithmic y axis");
  p->callback([a] { runPlot(*a); });
}

}  // namespace mocha::cli
