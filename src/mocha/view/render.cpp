#include "mocha/view/render.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <thread>

#include "mocha/core/error.h"
#include "mocha/core/file.h"

namespace mocha {

namespace fs = std::filesystem;

namespace {

// A temporary folder removed when it goes out of scope.
struct TempDir {
  std::string path;
  TempDir() {
    std::string t = (fs::temp_directory_path() / "mocha-render-XXXXXX").string();
    if (!mkdtemp(t.data())) fail("render: cannot make a temporary folder in " + fs::temp_directory_path().string() + " (" + std::strerror(errno) + ")");
    path = t;
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
};

// Runs argv[0] (a path) with stdout and stderr into files, in a process group of its own that is
// killed after timeout_s. Returns the exit status (128 + signal when killed by one); -1 on timeout.
int runProgram(const std::vector<std::string>& argv, const std::string& out_path, const std::string& err_path, double timeout_s) {
  std::vector<char*> args;
  for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  const pid_t pid = fork();
  if (pid < 0) fail("render: cannot start " + argv[0] + " (" + std::strerror(errno) + ")");
  if (pid == 0) {
    setpgid(0, 0);
    const int in = open("/dev/null", O_RDONLY);
    const int out = open(out_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
    const int err = open(err_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
    if (in < 0 || out < 0 || err < 0) _exit(126);
    dup2(in, 0);
    dup2(out, 1);
    dup2(err, 2);
    execv(args[0], args.data());
    _exit(127);
  }
  setpgid(pid, pid);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  for (;;) {
    int status = 0;
    const pid_t r = waitpid(pid, &status, WNOHANG);
    if (r == pid) {
      kill(-pid, SIGKILL);  // helpers it left behind
      return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    }
    if (r < 0 && errno != EINTR) fail("render: lost " + argv[0] + " (" + std::strerror(errno) + ")");
    if (std::chrono::steady_clock::now() > deadline) {
      kill(-pid, SIGKILL);
      waitpid(pid, &status, 0);
      return -1;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
}

// The last lines of what a program printed, for an error message.
std::string tail(const std::string& path, size_t max_chars = 1500) {
  std::string s;
  try {
    s = readFile(path);
  } catch (const Error&) {
    return "";
  }
  if (s.size() > max_chars) s = "..." + s.substr(s.size() - max_chars);
  return s.empty() ? "" : "\n" + s;
}

std::string unescapeHtml(const std::string& s) {
  std::string out;
  out.reserve(s.size());
  static const std::pair<const char*, char> entities[] = {{"&amp;", '&'}, {"&lt;", '<'}, {"&gt;", '>'}, {"&quot;", '"'}, {"&#39;", '\''}, {"&nbsp;", ' '}};
  for (size_t i = 0; i < s.size(); ++i) {
    bool done = false;
    if (s[i] == '&')
      for (const auto& [e, c] : entities)
        if (s.compare(i, std::strlen(e), e) == 0) {
          out += c;
          i += std::strlen(e) - 1;
          done = true;
          break;
        }
    if (!done) out += s[i];
  }
  return out;
}

std::string decodeBase64(const std::string& in, size_t from) {
  auto value = [](char c) -> int {
    if (c >= 'A' && c <= 'Z') return c - 'A';
    if (c >= 'a' && c <= 'z') return c - 'a' + 26;
    if (c >= '0' && c <= '9') return c - '0' + 52;
    if (c == '+') return 62;
    if (c == '/') return 63;
    return -1;
  };
  std::string out;
  out.reserve((in.size() - from) / 4 * 3);
  unsigned acc = 0;
  int bits = 0;
  for (size_t i = from; i < in.size(); ++i) {
    if (in[i] == '=') break;
    const int v = value(in[i]);
    if (v < 0) fail("render: the page's frame is not base64 (byte " + std::to_string(i) + ")");
    acc = acc << 6 | unsigned(v);
    bits += 6;
    if (bits >= 8) {
      bits -= 8;
      out += char((acc >> bits) & 0xff);
    }
  }
  return out;
}

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return s;
}

}  // namespace

std::string findProgram(const std::string& name) {
  if (name.find('/') != std::string::npos) return access(name.c_str(), X_OK) == 0 ? name : "";
  const char* path = std::getenv("PATH");
  std::string p = path ? path : "/usr/local/bin:/usr/bin:/bin";
  size_t a = 0;
  while (a <= p.size()) {
    size_t b = p.find(':', a);
    if (b == std::string::npos) b = p.size();
    const std::string dir = p.substr(a, b - a);
    const std::string full = (dir.empty() ? std::string(".") : dir) + "/" + name;
    struct stat st {};
    if (stat(full.c_str(), &st) == 0 && S_ISREG(st.st_mode) && access(full.c_str(), X_OK) == 0) return full;
    a = b + 1;
  }
  return "";
}

std::string findBrowser() {
  if (const char* b = std::getenv("MOCHA_BROWSER"); b && *b) return findProgram(b);
  for (const char* name : {"chromium", "chromium-browser", "google-chrome", "google-chrome-stable"})
    if (std::string p = findProgram(name); !p.empty()) return p;
  return "";
}

CaptureResult capturePage(const std::vector<ViewerMotion>& motions, const ViewerOptions& page, const CaptureOptions& options) {
  if (page.capture.width <= 0) fail("render: the page has no capture size");
  const std::string browser = options.browser.empty() ? findBrowser() : findProgram(options.browser);
  if (browser.empty())
    fail("render: no Chromium found (looked for $MOCHA_BROWSER, chromium, chromium-browser, google-chrome on PATH); "
         "install Debian's: apt-get install chromium");
  TempDir tmp;
  const std::string html = tmp.path + "/page.html";
  writeViewerPage(html, motions, page);
  const std::string out = tmp.path + "/dom.html", err = tmp.path + "/browser.log";
  const ViewerCapture& c = page.capture;
  const std::vector<std::string> argv = {browser, "--headless=new", "--no-sandbox", "--no-first-run", "--no-default-browser-check",
                                         "--disable-extensions", "--disable-dev-shm-usage", "--hide-scrollbars", "--mute-audio",
                                         "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
                                         "--user-data-dir=" + tmp.path + "/profile",
                                         "--window-size=" + std::to_string(c.width) + "," + std::to_string(c.height),
                                         "--virtual-time-budget=10000", "--dump-dom", "file://" + html};
  const int rc = runProgram(argv, out, err, options.timeout_s);
  if (rc == -1) fail("render: " + browser + " did not finish within " + std::to_string(int(options.timeout_s)) + " s" + tail(err));
  if (rc != 0) fail("render: " + browser + " failed (exit " + std::to_string(rc) + ")" + tail(err));
  const std::string dom = readFile(out);
  const std::string open = "<pre id=\"mocha-capture\">";
  const size_t a = dom.find(open);
  const size_t b = a == std::string::npos ? a : dom.find("</pre>", a);
  if (a == std::string::npos || b == std::string::npos)
    fail("render: the page drew nothing (no capture in what " + browser + " printed: its WebGL or module scripts may be off)" + tail(err));
  const std::string text = dom.substr(a + open.size(), b - a - open.size());
  CaptureResult r;
  size_t line_end = text.find('\n');
  r.report = unescapeHtml(text.substr(0, line_end));
  nlohmann::json report;
  try {
    report = nlohmann::json::parse(r.report);
  } catch (const std::exception& e) {
    fail(std::string("render: the page's report is not JSON (") + e.what() + ")");
  }
  if (report.contains("error")) fail("render: the page failed: " + report["error"].get<std::string>());
  const std::string prefix = "data:image/png;base64,";
  while (line_end != std::string::npos) {
    const size_t next = text.find('\n', line_end + 1);
    const std::string line = text.substr(line_end + 1, next == std::string::npos ? std::string::npos : next - line_end - 1);
    line_end = next;
    if (line.empty()) continue;
    if (line.compare(0, prefix.size(), prefix) != 0) fail("render: a frame of the page is not a PNG data URL");
    r.frames.push_back(decodeBase64(line, prefix.size()));
  }
  return r;
}

Timeline viewerTimeline(const std::vector<ViewerMotion>& motions) {
  Timeline t;
  if (motions.empty()) return t;
  double duration = 0;
  t.frame_time = motions[0].frame_time;
  for (const ViewerMotion& m : motions) {
    t.frame_time = std::min(t.frame_time, m.frame_time);
    duration = std::max(duration, (m.frames - 1) * m.frame_time);
  }
  t.frames = int(std::lround(duration / t.frame_time)) + 1;
  return t;
}

int renderMotions(const std::string& path, const std::vector<ViewerMotion>& motions, const RenderOptions& options) {
  const std::string ext = lower(fs::path(path).extension().string());
  if (ext != ".png" && ext != ".gif" && ext != ".mp4") fail("render: " + path + ": the output must end in .png, .gif or .mp4");
  if (options.width < 16 || options.height < 16 || options.width > 4096 || options.height > 4096)
    fail("render: --size " + std::to_string(options.width) + "x" + std::to_string(options.height) + " is not 16-4096 pixels a side");
  const Timeline tl = viewerTimeline(motions);
  const int first = options.first_frame, last = options.last_frame < 0 ? tl.frames - 1 : options.last_frame;
  if (first < 0 || first >= tl.frames || last < first || last >= tl.frames)
    fail("render: frames " + std::to_string(first) + ":" + std::to_string(last) + " are not within the timeline's 0:" + std::to_string(tl.frames - 1) +
         " (" + std::to_string(tl.frames) + " frames at " + std::to_string(int(std::lround(1 / tl.frame_time))) + " fps)");
  std::string ffmpeg;
  if (ext != ".png") {
    ffmpeg = options.ffmpeg.empty() ? findProgram("ffmpeg") : findProgram(options.ffmpeg);
    if (ffmpeg.empty()) fail("render: " + ext.substr(1) + " needs ffmpeg, which is not on PATH; install Debian's: apt-get install ffmpeg");
  }
  checkWritable(path);  // before the work
  ViewerOptions page = options.page;
  ViewerCapture& c = page.capture;
  c.width = options.width;
  c.height = options.height;
  c.follow = options.follow;
  c.start = first * tl.frame_time;
  c.end = ext == ".png" ? c.start : last * tl.frame_time;
  c.fps = options.fps > 0 ? options.fps : std::min(30.0, 1 / tl.frame_time);
  CaptureOptions co;
  co.browser = options.browser;
  co.timeout_s = options.timeout_s;
  const CaptureResult r = capturePage(motions, page, co);
  if (r.frames.empty()) fail("render: the page drew no frame");
  if (ext == ".png") {
    writeFileAtomic(path, r.frames[0]);
    return 1;
  }
  TempDir tmp;
  for (size_t i = 0; i < r.frames.size(); ++i) {
    char name[32];
    std::snprintf(name, sizeof name, "/f%05zu.png", i);
    writeFileAtomic(tmp.path + name, r.frames[i]);
  }
  const std::string fps = std::to_string(c.fps);
  std::vector<std::string> argv = {ffmpeg, "-hide_banner", "-loglevel", "error", "-y", "-framerate", fps, "-i", tmp.path + "/f%05d.png"};
  if (ext == ".gif")
    argv.insert(argv.end(), {"-vf", "split[a][b];[a]palettegen=stats_mode=diff[p];[b][p]paletteuse=dither=bayer:bayer_scale=3", "-loop", "0", "-f", "gif"});
  else
    argv.insert(argv.end(), {"-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264", "-pix_fmt", "yuv420p", "-crf", "20", "-movflags", "+faststart", "-f", "mp4"});
  const std::string encoded = tmp.path + "/out" + ext;
  argv.push_back(encoded);
  const int rc = runProgram(argv, tmp.path + "/ffmpeg.out", tmp.path + "/ffmpeg.log", options.timeout_s);
  if (rc != 0) fail("render: ffmpeg failed" + (rc == -1 ? std::string(" (timed out)") : " (exit " + std::to_string(rc) + ")") + tail(tmp.path + "/ffmpeg.log"));
  writeFileAtomic(path, readFile(encoded));
  return int(r.frames.size());
}

}  // namespace mocha
