// The viewer page (`mocha view`, `characterize --view`, `demo`): one self-contained HTML file that
// shows BVH motions side by side or overlaid on one timeline, opened offline by double-click.
// Built from viewer/page.html and viewer/viewer.js with three.js (the npm package pinned in
// viewer/package-lock.json: its module build, BVHLoader and OrbitControls), all compiled into the
// binary and inlined into the page as ES modules (an import map of data: URLs).
//
// Each file is read here first (runtime/bvh.h: a malformed file is refused naming its line), so
// the page only ever gets files mocha itself reads; their text goes into the page as it is, and the
// page draws them with three.js's own BVH reader (tests/view/page_test.cpp checks the two agree).
#pragma once

#include <string>
#include <vector>

namespace mocha {

struct ViewerMotion {
  std::string name;              // shown above the motion
  std::string bvh;               // the file's text
  double metres_per_unit = 0.01; // the file's units (detected by the BVH reader)
  double frame_time = 1.0 / 30;  // seconds
  int frames = 0;
  std::vector<std::string> toes;  // left and right toe joint names (contact marks), or empty
  std::vector<std::string> loose; // joints below the root whose translation moves: drawn without a bone to their parent
  // Joints with position channels: their values are the joint's translation, as mocha and Blender
  // read them (three.js's BVHLoader adds them to the OFFSET; the page takes the OFFSET back out).
  std::vector<std::string> positioned;
};

// Headless use (view/render.h): once loaded, the page draws these frames itself and leaves them in
// the document as PNG data URLs, with a report of what it loaded and where it drew the joints.
struct ViewerCapture {
  int width = 0, height = 0;       // pixels; 0 = an interactive page, no capture
  double start = 0, end = 0;       // seconds on the page's timeline
  double fps = 30;                 // frames a second between start and end (0 = none: only the report)
  bool follow = true;              // the camera follows the motions' centre
  std::vector<double> probe_times; // the report gives every joint's world and screen position at these times
  int timing = 0;                  // the report times posing and drawing this many frames spread over the timeline
};

struct ViewerOptions {
  std::string title = "mocha";
  bool overlay = false;   // all motions in one place instead of side by side
  bool contacts = false;  // foot-contact marks shown from the start (a checkbox either way)
  bool in_place = false;  // each motion's travel taken out, so it walks on the spot (a checkbox either way)
  ViewerCapture capture;
};

// Reads `path` (any BVH mocha reads; units detected unless metres_per_unit > 0); `name` defaults
// to the file's stem. Throws mocha::Error naming the file.
ViewerMotion loadViewerMotion(const std::string& path, const std::string& name = "", double metres_per_unit = 0);

// The page's HTML. Throws mocha::Error when there is no motion or more than kMaxViewerMotions.
constexpr int kMaxViewerMotions = 12;
std::string viewerPage(const std::vector<ViewerMotion>& motions, const ViewerOptions& options);
// viewerPage written atomically to `path`.
void writeViewerPage(const std::string& path, const std::vector<ViewerMotion>& motions, const ViewerOptions& options);

}  // namespace mocha
