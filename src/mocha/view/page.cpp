#include "mocha/view/page.h"

#include <algorithm>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <utility>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/core/profile.h"
#include "mocha/format/bvh.h"

namespace mocha {

// viewer/ files and three.js's, embedded by src/CMakeLists.txt (cmake/EmbedFiles.cmake).
const std::vector<std::pair<std::string, std::string>>& builtinViewerFiles();

namespace {

using json = nlohmann::json;

const std::string& viewerFile(const std::string& name) {
  for (const auto& [n, text] : builtinViewerFiles())
    if (n == name) return text;
  fail("viewer: '" + name + "' is not built into this mocha");
}

std::string base64(const std::string& in) {
  static const char* k = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((in.size() + 2) / 3 * 4);
  size_t i = 0;
  for (; i + 2 < in.size(); i += 3) {
    const unsigned v = (unsigned char)in[i] << 16 | (unsigned char)in[i + 1] << 8 | (unsigned char)in[i + 2];
    out += {k[v >> 18], k[(v >> 12) & 63], k[(v >> 6) & 63], k[v & 63]};
  }
  if (i + 1 == in.size()) {
    const unsigned v = (unsigned char)in[i] << 16;
    out += {k[v >> 18], k[(v >> 12) & 63], '=', '='};
  } else if (i + 2 == in.size()) {
    const unsigned v = (unsigned char)in[i] << 16 | (unsigned char)in[i + 1] << 8;
    out += {k[v >> 18], k[(v >> 12) & 63], k[(v >> 6) & 63], '='};
  }
  return out;
}

std::string htmlEscape(const std::string& s) {
  std::string out;
  for (char c : s) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      default: out += c;
    }
  }
  return out;
}

// JSON that can sit inside <script>: "</" never appears ("<\/" is the same JSON string).
std::string scriptSafe(std::string s) {
  for (size_t p = 0; (p = s.find("</", p)) != std::string::npos; p += 3) s.replace(p, 2, "<\\/");
  return s;
}

void replaceAll(std::string& s, const std::string& what, const std::string& with) {
  for (size_t p = 0; (p = s.find(what, p)) != std::string::npos; p += with.size()) s.replace(p, what.size(), with);
}

}  // namespace

ViewerMotion loadViewerMotion(const std::string& path, const std::string& name, double metres_per_unit) {
  BvhReadOptions ro;
  ro.metres_per_unit = metres_per_unit;
  const BvhClip clip = readBvh(path, ro);
  ViewerMotion m;
  m.name = name.empty() ? std::filesystem::path(path).stem().string() : name;
  m.bvh = readFile(path);
  m.metres_per_unit = clip.units.metres_per_unit;
  m.frame_time = clip.motion.frame_time;
  m.frames = clip.motion.frames;
  // Joints whose translation moves (by more than 2 cm over the clip) are not held by a bone
  // (Bandai's hips under its ground-level root); every joint of some files has position channels.
  const Motion& mo = clip.motion;
  for (int j = 1; j < mo.joints(); ++j) {
    double moved = 0;
    for (int f = 1; f < mo.frames; ++f) moved = std::max(moved, length(mo.position(f, j) - mo.position(0, j)));
    if (moved > 0.02) m.loose.push_back(mo.skeleton.names[size_t(j)]);
  }
  for (int j = 0; j < mo.joints(); ++j)
    if (clip.channels[size_t(j)].hasPosition()) m.positioned.push_back(mo.skeleton.names[size_t(j)]);
  SkeletonMap map;
  if (detectProfile(clip.motion.skeleton, &map) >= 0 && map.left_toe >= 0 && map.right_toe >= 0)
    m.toes = {clip.motion.skeleton.names[size_t(map.source_index[size_t(map.left_toe)])],
              clip.motion.skeleton.names[size_t(map.source_index[size_t(map.right_toe)])]};
  return m;
}

std::string viewerPage(const std::vector<ViewerMotion>& motions, const ViewerOptions& options) {
  if (motions.empty()) fail("view: no motion to show");
  if (int(motions.size()) > kMaxViewerMotions)
    fail("view: " + std::to_string(motions.size()) + " motions; a page shows at most " + std::to_string(kMaxViewerMotions));
  json data;
  data["title"] = options.title;
  data["overlay"] = options.overlay;
  if (options.capture.width > 0) {
    const ViewerCapture& c = options.capture;
    if (c.height <= 0 || c.width > 8192 || c.height > 8192) fail("view: capture size " + std::to_string(c.width) + "x" + std::to_string(c.height) + " is not 1-8192 pixels a side");
    data["capture"] = {{"width", c.width}, {"height", c.height}, {"start", c.start}, {"end", c.end}, {"fps", c.fps},
                       {"follow", c.follow}, {"probe", c.probe_times}, {"timing", c.timing}};
  }
  data["contacts"] = options.contacts;
  data["in_place"] = options.in_place;
  data["motions"] = json::array();
  for (const ViewerMotion& m : motions)
    data["motions"].push_back({{"name", m.name}, {"bvh", m.bvh}, {"metres_per_unit", m.metres_per_unit}, {"frame_time", m.frame_time},
                               {"frames", m.frames}, {"toes", m.toes}, {"loose", m.loose}, {"positioned", m.positioned}});
  auto module = [](const std::string& file) { return "data:text/javascript;base64," + base64(viewerFile(file)); };
  const json imports = {{"imports",
                         {{"three", module("three.module.min.js")},
                          {"three/addons/loaders/BVHLoader.js", module("BVHLoader.js")},
                          {"three/addons/controls/OrbitControls.js", module("OrbitControls.js")},
                          {"mocha-viewer", module("viewer.js")}}}};
  std::string page = viewerFile("page.html");
  replaceAll(page, "@TITLE@", htmlEscape(options.title));
  // The data last: the files' text may contain the other markers.
  replaceAll(page, "@IMPORTMAP@", imports.dump());
  const size_t at = page.find("@DATA@");
  if (at == std::string::npos) fail("viewer: page.html has no @DATA@ marker");
  page.replace(at, 6, scriptSafe(data.dump(-1, ' ', false, json::error_handler_t::replace)));
  return page;
}

void writeViewerPage(const std::string& path, const std::vector<ViewerMotion>& motions, const ViewerOptions& options) {
  writeFileAtomic(path, viewerPage(motions, options));
}

}  // namespace mocha
