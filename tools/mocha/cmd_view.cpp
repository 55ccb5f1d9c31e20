// mocha view: BVH files side by side (or overlaid) in one offline HTML page (src/mocha/view).
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "commands.h"
#include "options.h"
#include "mocha/runtime/bvh.h"
#include "mocha/runtime/error.h"
#include "mocha/runtime/io.h"
#include "mocha/view/page.h"

namespace mocha::cli {

namespace {

struct ViewArgs {
  std::vector<std::string> inputs, names;
  std::string out, units = "auto";
  ViewerOptions page;  // the library's defaults
};

void runView(const ViewArgs& a) {
  if (!a.names.empty() && a.names.size() != a.inputs.size())
    fail("view: --names gives " + std::to_string(a.names.size()) + " names for " + std::to_string(a.inputs.size()) + " files");
  BvhUnits u;
  if (!parseUnits(a.units, u)) fail("--units: '" + a.units + "' is not one of auto, m, cm, mm, inch, cmu or a number of metres per unit");
  std::vector<ViewerMotion> motions;
  for (size_t i = 0; i < a.inputs.size(); ++i) {
    refuseOverwritingInput(a.out, "-o", a.inputs[i]);
    motions.push_back(loadViewerMotion(a.inputs[i], a.names.empty() ? "" : a.names[i], u.metres_per_unit));
  }
  writeViewerPage(a.out, motions, a.page);
  std::printf("wrote %s: %zu motion(s)", a.out.c_str(), motions.size());
  for (const ViewerMotion& m : motions) std::printf("%s %s (%d frames at %.4g fps)", &m == &motions[0] ? ":" : ",", m.name.c_str(), m.frames, 1.0 / m.frame_time);
  std::printf("\n");
}

}  // namespace

void addViewCommands(CLI::App& app) {
  auto a = std::make_shared<ViewArgs>();
  auto* v = app.add_subcommand("view", "Write one HTML page that plays BVH files side by side (opens offline in a browser)");
  v->add_option("inputs", a->inputs, "BVH files (at most 12; different skeletons and frame rates are fine)")->required()->check(CLI::ExistingFile);
  v->add_option("-o,--out", a->out, "HTML file to write")->required();
  v->add_option("--names", a->names, "Labels, comma-separated, one per file (default: the file names)")->delimiter(',');
  v->add_flag("--overlay", a->page.overlay, "Draw every motion in one place instead of side by side");
  v->add_flag("--contacts", a->page.contacts, "Show foot-contact marks from the start");
  v->add_option("--title", a->page.title, "Page title")->capture_default_str();
  v->add_option("--units", a->units, "Input units: auto, m, cm, mm, inch, cmu or metres per unit")->capture_default_str();
  v->callback([a] { runView(*a); });
}

}  // namespace mocha::cli
