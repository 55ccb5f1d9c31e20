// mocha view: BVH files side by side (or overlaid) in one offline HTML page (src/mocha/view).
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/format/bvh.h"
#include "mocha/view/page.h"
#include "mocha/view/render.h"
#include "commands.h"
#include "options.h"

namespace mocha::cli {

namespace {

struct ViewArgs {
  std::vector<std::string> inputs, names;
  std::string out, units = "auto";
  ViewerOptions page;  // the library's defaults
};

// The files of `mocha view` / `mocha render`, checked against the output path.
std::vector<ViewerMotion> loadMotions(const ViewArgs& a) {
  if (!a.names.empty() && a.names.size() != a.inputs.size())
    fail("--names gives " + std::to_string(a.names.size()) + " names for " + std::to_string(a.inputs.size()) + " files");
  BvhUnits u;
  if (!parseUnits(a.units, u)) fail("--units: '" + a.units + "' is not one of auto, m, cm, mm, inch, cmu or a number of metres per unit");
  std::vector<ViewerMotion> motions;
  for (size_t i = 0; i < a.inputs.size(); ++i) {
    refuseOverwritingInput(a.out, "-o", a.inputs[i]);
    motions.push_back(loadViewerMotion(a.inputs[i], a.names.empty() ? "" : a.names[i], u.metres_per_unit));
  }
  return motions;
}

void runView(const ViewArgs& a) {
  const std::vector<ViewerMotion> motions = loadMotions(a);
  writeViewerPage(a.out, motions, a.page);
  std::printf("wrote %s: %zu motion(s)", a.out.c_str(), motions.size());
  for (const ViewerMotion& m : motions) std::printf("%s %s (%d frames at %.4g fps)", &m == &motions[0] ? ":" : ",", m.name.c_str(), m.frames, 1.0 / m.frame_time);
  std::printf("\n");
}

struct RenderArgs : ViewArgs {
  std::string frames, size;
  RenderOptions render;  // the library's defaults
};

// "A:B", "A:" or "A" (timeline frames from 0) into first/last.
void parseFrames(const std::string& s, RenderOptions& r) {
  auto number = [&](const std::string& t) {
    if (t.empty() || t.size() > 9 || t.find_first_not_of("0123456789") != std::string::npos)
      fail("--frames: '" + s + "' is not FIRST:LAST, FIRST: or FIRST (frames from 0)");
    return std::stoi(t);
  };
  const size_t colon = s.find(':');
  r.first_frame = number(s.substr(0, colon));
  r.last_frame = colon == std::string::npos ? r.first_frame : colon + 1 == s.size() ? -1 : number(s.substr(colon + 1));
}

void runRender(RenderArgs a) {
  if (!a.frames.empty()) parseFrames(a.frames, a.render);
  if (!a.size.empty()) {
    const size_t x = a.size.find('x');
    const auto digits = [](const std::string& t) { return !t.empty() && t.size() < 6 && t.find_first_not_of("0123456789") == std::string::npos; };
    if (x == std::string::npos || !digits(a.size.substr(0, x)) || !digits(a.size.substr(x + 1)))
      fail("--size: '" + a.size + "' is not WIDTHxHEIGHT in pixels, such as 800x450");
    a.render.width = std::stoi(a.size.substr(0, x));
    a.render.height = std::stoi(a.size.substr(x + 1));
  }
  const std::vector<ViewerMotion> motions = loadMotions(a);
  a.render.page = a.page;
  const int frames = renderMotions(a.out, motions, a.render);
  std::printf("wrote %s: %d frame(s) of %zu motion(s), %dx%d\n", a.out.c_str(), frames, motions.size(), a.render.width, a.render.height);
}

// The options `view` and `render` share.
void addPageOptions(CLI::App* v, ViewArgs* a) {
  v->add_option("inputs", a->inputs, "BVH files (at most 12; different skeletons and frame rates are fine)")->required()->check(CLI::ExistingFile);
  v->add_option("--names", a->names, "Labels, comma-separated, one per file (default: the file names)")->delimiter(',');
  v->add_flag("--overlay", a->page.overlay, "Draw every motion in one place instead of side by side");
  v->add_flag("--contacts", a->page.contacts, "Show foot-contact marks from the start");
  v->add_flag("--in-place", a->page.in_place, "Take each motion's travel out, so it walks on the spot");
  v->add_option("--title", a->page.title, "Page title")->capture_default_str();
  v->add_option("--units", a->units, "Input units: auto, m, cm, mm, inch, cmu or metres per unit")->capture_default_str();
}

}  // namespace

void addViewCommands(CLI::App& app) {
  auto a = std::make_shared<ViewArgs>();
  auto* v = app.add_subcommand("view", "Write one HTML page that plays BVH files side by side (opens offline in a browser)");
  addPageOptions(v, a.get());
  v->add_option("-o,--out", a->out, "HTML file to write")->required();
  v->callback([a] { runView(*a); });

  auto r = std::make_shared<RenderArgs>();
  auto* rc = app.add_subcommand("render", "Pictures of BVH files side by side: a GIF or MP4 (ffmpeg) or a PNG, drawn by headless Chromium");
  addPageOptions(rc, r.get());
  rc->add_option("-o,--out", r->out, "Picture to write: .gif, .mp4 or .png (one frame)")->required();
  rc->add_option("--frames", r->frames, "FIRST:LAST timeline frames from 0, FIRST: to the end, or one frame (default: all)");
  rc->add_option("--size", r->size, "WIDTHxHEIGHT in pixels (default " + std::to_string(r->render.width) + "x" + std::to_string(r->render.height) + ")");
  rc->add_option("--fps", r->render.fps, "Frames a second written (0 = the motions' rate, at most 30)")->capture_default_str()->check(RealIn(0, 240));
  rc->add_option("--follow", r->render.follow, "The camera follows the motions (true/false)")->capture_default_str();
  rc->add_option("--timeout", r->render.timeout_s, "Seconds the browser and ffmpeg may take")->capture_default_str()->check(RealIn(1, 86400));
  rc->callback([r] { runRender(*r); });
}

}  // namespace mocha::cli
