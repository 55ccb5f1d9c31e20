// Pictures of viewer pages (`mocha render`, tests/view/render_test.cpp): headless Chromium opens
// the page of view/page.h with a capture set, the page draws the frames itself (labels included)
// and leaves them in its document, which Chromium prints (--dump-dom); ffmpeg (Debian's) turns
// the frames into a GIF or an MP4. Both programs are found on PATH; neither is needed to build.
#pragma once

#include <string>
#include <vector>

#include "mocha/view/page.h"

namespace mocha {

// A program on PATH ("" when absent). findBrowser: $MOCHA_BROWSER when set, else the first of
// chromium, chromium-browser, google-chrome, google-chrome-stable on PATH.
std::string findProgram(const std::string& name);
std::string findBrowser();

struct CaptureResult {
  std::string report;               // the page's report (JSON: motions, camera, joints at the probe times, filled shares)
  std::vector<std::string> frames;  // PNG files' bytes, in timeline order
};

struct CaptureOptions {
  std::string browser;     // "" = findBrowser()
  double timeout_s = 600;  // the browser is killed after this long
};

// Opens the page of `motions` with `page.capture` (width > 0) in headless Chromium. Throws
// mocha::Error when there is no browser, it fails or times out (with what it printed), or the
// page reports an error.
CaptureResult capturePage(const std::vector<ViewerMotion>& motions, const ViewerOptions& page, const CaptureOptions& options = {});

// The page's timeline: frames at the finest frame time of the motions, to the end of the longest.
struct Timeline {
  double frame_time = 1.0 / 30;
  int frames = 1;
};
Timeline viewerTimeline(const std::vector<ViewerMotion>& motions);

struct RenderOptions {
  ViewerOptions page;       // title, overlay, contacts; capture: width, height, follow (start/end/fps are set from below)
  int width = 800, height = 450;
  int first_frame = 0;      // timeline frames, from 0; last_frame -1 = the timeline's last
  int last_frame = -1;
  double fps = 0;           // frames a second written (0 = the timeline's rate, at most 30); a .png is one frame
  bool follow = true;
  std::string browser, ffmpeg;  // "" = found on PATH
  double timeout_s = 600;
};

// Writes `path`: .png (the first frame), .gif or .mp4 (ffmpeg), atomically; returns the number
// of frames in it. Throws mocha::Error naming what is wrong (extension, frames, a missing program).
int renderMotions(const std::string& path, const std::vector<ViewerMotion>& motions, const RenderOptions& options);

}  // namespace mocha
