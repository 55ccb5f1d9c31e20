#include "mocha/format/bvh.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>

#include "mocha/core/error.h"
#include "mocha/core/file.h"

namespace mocha {

// ---- channels ---------------------------------------------------------------------------------

bool BvhChannels::hasPosition() const {
  for (int i = 0; i < count; ++i)
    if (kind[i] < 3) return true;
  return false;
}

EulerOrder BvhChannels::rotationOrder() const {
  EulerOrder o;
  int n = 0;
  for (int i = 0; i < count; ++i)
    if (kind[i] >= 3) o.axes[n++] = kind[i] - 3;
  return o;
}

BvhChannels BvhChannels::rotationOnly(const EulerOrder& order) {
  BvhChannels c;
  c.count = 3;
  c.kind = {-1, -1, -1, -1, -1, -1};
  for (int i = 0; i < 3; ++i) c.kind[i] = static_cast<signed char>(3 + order.axes[i]);
  return c;
}

BvhChannels BvhChannels::positionAndRotation(const EulerOrder& order) {
  BvhChannels c;
  c.count = 6;
  c.kind = {0, 1, 2, -1, -1, -1};
  for (int i = 0; i < 3; ++i) c.kind[3 + i] = static_cast<signed char>(3 + order.axes[i]);
  return c;
}

static const char* kChannelNames[6] = {"Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation"};

std::string BvhChannels::describe() const {
  std::string s;
  for (int i = 0; i < count; ++i) {
    if (i) s += ' ';
    s += kChannelNames[kind[i]];
  }
  return s;
}

bool parseUnits(const std::string& text, BvhUnits& out) {
  struct Named { const char* name; double m; };
  static const Named names[] = {{"m", 1.0}, {"cm", 0.01}, {"mm", 0.001}, {"inch", 0.0254}, {"cmu", 0.0254 / 0.45}};
  if (text == "auto") { out = {0.0, "auto"}; return true; }
  for (const auto& n : names)
    if (text == n.name) { out = {n.m, n.name}; return true; }
  double v = 0;
  auto r = std::from_chars(text.data(), text.data() + text.size(), v);
  if (r.ec != std::errc() || r.ptr != text.data() + text.size() || !(v >= 1e-6 && v <= 1000)) return false;
  out = {v, "custom"};
  return true;
}

// ---- reader -----------------------------------------------------------------------------------

namespace {

struct Token {
  std::string_view text;
  int line;
};

// Splits the hierarchy part into tokens (whitespace separated; '{' and '}' always stand alone).
class Lexer {
 public:
  Lexer(std::string_view text, const std::string& file) : s_(text), file_(file) {}

  bool atEnd() {
    skipSpace();
    return pos_ >= s_.size();
  }
  int line() const { return line_; }
  size_t pos() const { return pos_; }

  Token next(const char* expecting) {
    skipSpace();
    if (pos_ >= s_.size()) fail(file_, line_, std::string("unexpected end of file, expected ") + expecting);
    size_t start = pos_;
    unsigned char c = static_cast<unsigned char>(s_[pos_]);
    if (c == '{' || c == '}') {
      ++pos_;
      return {s_.substr(start, 1), line_};
    }
    while (pos_ < s_.size()) {
      c = static_cast<unsigned char>(s_[pos_]);
      if (c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '{' || c == '}') break;
      if (c < 0x20 || c == 0x7f) fail(file_, line_, "unexpected control character (binary data?)");
      ++pos_;
    }
    return {s_.substr(start, pos_ - start), line_};
  }

  // The rest of the current line (trimmed), stopping before a '{'. Used for joint names.
  Token restOfLine(const char* expecting) {
    while (pos_ < s_.size() && (s_[pos_] == ' ' || s_[pos_] == '\t')) ++pos_;
    size_t start = pos_;
    while (pos_ < s_.size() && s_[pos_] != '\n' && s_[pos_] != '\r' && s_[pos_] != '{') {
      unsigned char c = static_cast<unsigned char>(s_[pos_]);
      if ((c < 0x20 && c != '\t') || c == 0x7f) fail(file_, line_, "unexpected control character (binary data?)");
      ++pos_;
    }
    size_t end = pos_;
    while (end > start && (s_[end - 1] == ' ' || s_[end - 1] == '\t')) --end;
    if (end == start) fail(file_, line_, std::string("missing ") + expecting);
    return {s_.substr(start, end - start), line_};
  }

 private:
  void skipSpace() {
    while (pos_ < s_.size()) {
      char c = s_[pos_];
      if (c == '\n') ++line_;
      else if (c != ' ' && c != '\t' && c != '\r') break;
      ++pos_;
    }
  }
  std::string_view s_;
  const std::string& file_;
  size_t pos_ = 0;
  int line_ = 1;
};

bool iequals(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i)
    if (std::tolower(static_cast<unsigned char>(a[i])) != std::tolower(static_cast<unsigned char>(b[i]))) return false;
  return true;
}

bool parseNumber(std::string_view t, double& v) {
  const char* b = t.data();
  const char* e = b + t.size();
  if (b != e && *b == '+') ++b;
  auto r = std::from_chars(b, e, v);
  return r.ec == std::errc() && r.ptr == e;
}

std::string shortNumber(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

double number(const Token& t, const std::string& file, const char* what) {
  double v = 0;
  if (!parseNumber(t.text, v)) fail(file, t.line, std::string("expected a number for ") + what + ", found '" + std::string(t.text.substr(0, 40)) + "'");
  if (!std::isfinite(v)) fail(file, t.line, std::string(what) + " is not finite");
  return v;
}

struct RawJoint {
  std::string name;
  int parent;
  Vec3 offset;
  BvhChannels channels;
  int first_channel;
};

class Parser {
 public:
  Parser(std::string_view text, const std::string& file) : text_(text), file_(file), lex_(text, file) {}

  void parseHierarchy(Skeleton& sk, std::vector<BvhChannels>& channels, int& channel_count) {
    Token t = lex_.next("'HIERARCHY'");
    if (!iequals(t.text, "HIERARCHY")) fail(file_, t.line, "expected 'HIERARCHY' at the start of a BVH file");
    t = lex_.next("'ROOT'");
    if (!iequals(t.text, "ROOT")) fail(file_, t.line, "expected 'ROOT', found '" + std::string(t.text.substr(0, 40)) + "'");
    parseJoint(-1, 0);
    t = lex_.next("'MOTION'");
    if (iequals(t.text, "ROOT")) fail(file_, t.line, "more than one ROOT: only single-rooted hierarchies are supported");
    if (!iequals(t.text, "MOTION")) fail(file_, t.line, "expected 'MOTION' after the hierarchy, found '" + std::string(t.text.substr(0, 40)) + "'");
    for (const auto& j : joints_) {
      sk.addJoint(j.name, j.parent, j.offset);
      channels.push_back(j.channels);
    }
    for (const auto& [joint, off] : end_sites_) {
      sk.end_sites[joint] = off;
      sk.has_end_site[joint] = 1;
    }
    channel_count = channel_count_;
  }

  // Parses "Frames:" and "Frame Time:", then returns the byte offset of the first data line.
  size_t parseMotionHeader(int& frames, double& frame_time, int& data_line) {
    Token t = lex_.next("'Frames:'");
    if (iequals(t.text, "Frames")) {
      Token colon = lex_.next("':'");
      if (colon.text != ":") fail(file_, colon.line, "expected ':' after 'Frames'");
    } else if (!iequals(t.text, "Frames:")) {
      fail(file_, t.line, "expected 'Frames:', found '" + std::string(t.text.substr(0, 40)) + "'");
    }
    Token n = lex_.next("the frame count");
    double fv = number(n, file_, "Frames");
    if (fv < 1 || fv > BvhLimits::kMaxFrames || fv != std::floor(fv))
      fail(file_, n.line, "Frames must be a whole number from 1 to 100000000, found '" + std::string(n.text.substr(0, 40)) + "'");
    frames = int(fv);
    Token a = lex_.next("'Frame Time:'");
    Token b = lex_.next("'Frame Time:'");
    std::string_view bt = b.text;
    if (!iequals(a.text, "Frame")) fail(file_, a.line, "expected 'Frame Time:', found '" + std::string(a.text.substr(0, 40)) + "'");
    if (iequals(bt, "Time")) {
      Token colon = lex_.next("':'");
      if (colon.text != ":") fail(file_, colon.line, "expected ':' after 'Frame Time'");
    } else if (!iequals(bt, "Time:")) {
      fail(file_, b.line, "expected 'Frame Time:'");
    }
    Token ft = lex_.next("the frame time");
    frame_time = number(ft, file_, "Frame Time");
    if (!(frame_time >= BvhLimits::kMinFrameTime && frame_time <= BvhLimits::kMaxFrameTime))
      fail(file_, ft.line, "Frame Time must be from 0.0001 to 10 seconds (10000 to 0.1 frames per second), found '" + std::string(ft.text.substr(0, 40)) + "'");
    // Data starts on the line after Frame Time.
    size_t p = lex_.pos();
    while (p < text_.size() && text_[p] != '\n') {
      if (text_[p] != ' ' && text_[p] != '\t' && text_[p] != '\r') fail(file_, ft.line, "unexpected text after the frame time");
      ++p;
    }
    data_line = ft.line + 1;
    return p < text_.size() ? p + 1 : p;
  }

 private:
  void parseJoint(int parent, int depth) {
    if (depth > 256) fail(file_, lex_.line(), "hierarchy nested too deeply");
    Token name = lex_.restOfLine("joint name");
    std::string nm(name.text);
    for (const auto& j : joints_)
      if (j.name == nm) fail(file_, name.line, "duplicate joint name '" + nm + "'");
    if (joints_.size() >= 4096) fail(file_, name.line, "too many joints (more than 4096)");
    expect("{");
    RawJoint j;
    j.name = nm;
    j.parent = parent;
    j.first_channel = channel_count_;
    const int index = int(joints_.size());
    bool have_offset = false, have_channels = false;
    joints_.push_back(j);
    for (;;) {
      Token t = lex_.next("'}'");
      if (t.text == "}") break;
      if (iequals(t.text, "OFFSET")) {
        if (have_offset) fail(file_, t.line, "second OFFSET in joint '" + nm + "'");
        joints_[index].offset = readVec3("OFFSET");
        have_offset = true;
      } else if (iequals(t.text, "CHANNELS")) {
        if (have_channels) fail(file_, t.line, "second CHANNELS in joint '" + nm + "'");
        joints_[index].channels = readChannels(t.line, nm);
        channel_count_ += joints_[index].channels.count;
        have_channels = true;
      } else if (iequals(t.text, "JOINT")) {
        requireHeader(have_offset, have_channels, t.line, nm);
        parseJoint(index, depth + 1);
      } else if (iequals(t.text, "End")) {
        requireHeader(have_offset, have_channels, t.line, nm);
        Token site = lex_.next("'Site'");
        if (!iequals(site.text, "Site")) fail(file_, site.line, "expected 'End Site'");
        expect("{");
        Token o = lex_.next("'OFFSET'");
        if (!iequals(o.text, "OFFSET")) fail(file_, o.line, "expected OFFSET in End Site of '" + nm + "'");
        Vec3 off = readVec3("OFFSET");
        expect("}");
        end_sites_.emplace_back(index, off);
      } else if (iequals(t.text, "MOTION") || iequals(t.text, "ROOT")) {
        fail(file_, t.line, "unbalanced braces: '" + std::string(t.text) + "' inside joint '" + nm + "' (missing '}')");
      } else if (t.text == "{") {
        fail(file_, t.line, "unexpected '{' in joint '" + nm + "'");
      } else {
        fail(file_, t.line, "unknown keyword '" + std::string(t.text.substr(0, 40)) + "' in joint '" + nm + "'");
      }
    }
    requireHeader(have_offset, have_channels, lex_.line(), nm);
  }

  void requireHeader(bool offset, bool channels, int line, const std::string& nm) {
    if (!offset) fail(file_, line, "joint '" + nm + "' has no OFFSET");
    if (!channels) fail(file_, line, "joint '" + nm + "' has no CHANNELS");
  }

  void expect(const char* what) {
    Token t = lex_.next(what);
    if (t.text != what) fail(file_, t.line, std::string("expected '") + what + "', found '" + std::string(t.text.substr(0, 40)) + "'");
  }

  Vec3 readVec3(const char* what) {
    Vec3 v;
    for (int i = 0; i < 3; ++i) {
      const Token t = lex_.next("a number");
      v[i] = number(t, file_, what);
      if (std::abs(v[i]) > BvhLimits::kMaxLength)
        fail(file_, t.line, std::string(what) + " value " + std::string(t.text.substr(0, 40)) + " is out of range: lengths must be within +-1e7 file units");
    }
    return v;
  }

  BvhChannels readChannels(int line, const std::string& nm) {
    Token n = lex_.next("the channel count");
    double c = number(n, file_, "CHANNELS");
    if (c != 3 && c != 6)
      fail(file_, n.line, "joint '" + nm + "' has " + std::string(n.text) + " channels; only 3 (rotations) or 6 (positions and rotations) are supported");
    BvhChannels ch;
    ch.count = int(c);
    ch.kind = {-1, -1, -1, -1, -1, -1};
    int seen = 0;
    for (int i = 0; i < ch.count; ++i) {
      Token t = lex_.next("a channel name");
      int k = -1;
      for (int q = 0; q < 6; ++q)
        if (iequals(t.text, kChannelNames[q])) k = q;
      if (k < 0) fail(file_, t.line, "unknown channel '" + std::string(t.text.substr(0, 40)) + "' in joint '" + nm + "'");
      if (seen & (1 << k)) fail(file_, t.line, "channel '" + std::string(t.text) + "' repeated in joint '" + nm + "'");
      seen |= 1 << k;
      ch.kind[i] = static_cast<signed char>(k);
    }
    const int rot = (seen >> 3) & 7, pos = seen & 7;
    if (rot != 7) fail(file_, line, "joint '" + nm + "' must have all three rotation channels");
    if (ch.count == 6 && pos != 7) fail(file_, line, "joint '" + nm + "' with 6 channels must have X, Y and Z position");
    return ch;
  }

  std::string_view text_;
  const std::string& file_;
  Lexer lex_;
  std::vector<RawJoint> joints_;
  std::vector<std::pair<int, Vec3>> end_sites_;
  int channel_count_ = 0;
};

// Vertical extent (in file units) of the joints over a few frames, for unit detection.
double standingHeight(const Motion& m) {
  std::vector<Vec3> gp;
  std::vector<Quat> gr;
  double best = 0;
  const int samples = std::min(m.frames, 8);
  for (int s = 0; s < samples; ++s) {
    int f = samples > 1 ? int(int64_t(s) * (m.frames - 1) / (samples - 1)) : 0;
    forwardKinematics(m, f, gp, gr);
    double lo = 1e300, hi = -1e300;
    for (const auto& p : gp) { lo = std::min(lo, p.y); hi = std::max(hi, p.y); }
    best = std::max(best, hi - lo);
  }
  return best;
}

}  // namespace

BvhClip parseBvh(std::string_view text, const std::string& name, const BvhReadOptions& options) {
  if (text.empty()) fail(name + ": empty file");
  if (options.metres_per_unit != 0 && !(options.metres_per_unit >= 1e-6 && options.metres_per_unit <= 1000))
    fail(name + ": units of " + shortNumber(options.metres_per_unit) + " metres per unit; they must be from 1e-6 to 1000");
  BvhClip clip;
  clip.path = name;
  Parser parser(text, name);
  Motion& m = clip.motion;
  int channel_count = 0;
  parser.parseHierarchy(m.skeleton, clip.channels, channel_count);
  int frames = 0, line = 0;
  size_t p = parser.parseMotionHeader(frames, m.frame_time, line);

  const int J = m.skeleton.size();
  // Count data lines first so that a wrong `Frames` cannot make us allocate wildly.
  int data_lines = 0;
  for (size_t q = p; q < text.size();) {
    size_t e = text.find('\n', q);
    if (e == std::string_view::npos) e = text.size();
    std::string_view l = text.substr(q, e - q);
    if (l.find_first_not_of(" \t\r") != std::string_view::npos) ++data_lines;
    q = e + 1;
  }
  if (data_lines != frames)
    fail(name, line, "Frames says " + std::to_string(frames) + " but the file has " + std::to_string(data_lines) + " lines of motion data");

  m.resize(frames);
  std::vector<double> values(channel_count);
  int f = 0;
  const char* s = text.data();
  const char* end = text.data() + text.size();
  const char* c = s + p;
  while (c < end && f < frames) {
    const char* e = static_cast<const char*>(std::memchr(c, '\n', size_t(end - c)));
    if (!e) e = end;
    // Parse values on [c, e).
    int n = 0;
    const char* q = c;
    bool blank = true;
    for (;;) {
      while (q < e && (*q == ' ' || *q == '\t' || *q == '\r')) ++q;
      if (q >= e) break;
      blank = false;
      if (n >= channel_count) fail(name, line, "frame " + std::to_string(f + 1) + " has more than " + std::to_string(channel_count) + " values");
      if (*q == '+') ++q;
      double v = 0;
      auto r = std::from_chars(q, e, v);
      if (r.ec != std::errc() || (r.ptr < e && *r.ptr != ' ' && *r.ptr != '\t' && *r.ptr != '\r')) {
        const char* te = q;
        while (te < e && *te != ' ' && *te != '\t' && *te != '\r' && te - q < 40) ++te;
        fail(name, line, "value " + std::to_string(n + 1) + " of frame " + std::to_string(f + 1) + " is not a number: '" + std::string(q, size_t(te - q)) + "'");
      }
      if (!std::isfinite(v)) fail(name, line, "value " + std::to_string(n + 1) + " of frame " + std::to_string(f + 1) + " is not finite");
      values[n++] = v;
      q = r.ptr;
    }
    if (!blank) {
      if (n != channel_count)
        fail(name, line, "frame " + std::to_string(f + 1) + " has " + std::to_string(n) + " values, expected " + std::to_string(channel_count));
      int k = 0;
      for (int j = 0; j < J; ++j) {
        const BvhChannels& ch = clip.channels[j];
        Vec3 pos = m.skeleton.offsets[j], euler;
        int r = 0;
        for (int i = 0; i < ch.count; ++i) {
          double v = values[k++];
          const bool position = ch.kind[i] < 3;
          if (std::abs(v) > (position ? BvhLimits::kMaxLength : BvhLimits::kMaxAngle))
            fail(name, line, "frame " + std::to_string(f + 1) + ", joint '" + m.skeleton.names[j] + "', " + kChannelNames[ch.kind[i]] + ": value " +
                                 shortNumber(v) + " is out of range (" +
                                 (position ? "positions must be within +-1e7 file units)" : "rotations must be within +-1e6 degrees)"));
          if (position) pos[ch.kind[i]] = v;
          else euler[r++] = degToRad(v);
        }
        m.position(f, j) = pos;
        m.rotation(f, j) = quatFromEuler(euler, ch.rotationOrder());
      }
      ++f;
    }
    ++line;
    c = e + 1;
  }

  // Units.
  double mpu = options.metres_per_unit;
  if (mpu > 0) {
    clip.units = {mpu, "custom"};
    BvhUnits named;
    for (const char* u : {"m", "cm", "mm", "inch", "cmu"})
      if (parseUnits(u, named) && std::abs(named.metres_per_unit - mpu) < 1e-12) clip.units = named;
  } else {
    double h = standingHeight(m);
    double best = 1e300;
    for (const char* u : {"m", "cm", "mm", "inch", "cmu"}) {
      BvhUnits cand;
      parseUnits(u, cand);
      double err = std::abs(std::log(std::max(h * cand.metres_per_unit, 1e-12) / 1.5));
      if (err < best) { best = err; clip.units = cand; }
    }
    clip.units_detected = true;
    mpu = clip.units.metres_per_unit;
  }
  for (auto& o : m.skeleton.offsets) o *= mpu;
  for (auto& o : m.skeleton.end_sites) o *= mpu;
  for (auto& o : m.positions) o *= mpu;
  return clip;
}

BvhClip readBvh(const std::string& path, const BvhReadOptions& options) {
  std::string text = readFile(path);
  return parseBvh(text, path, options);
}

// ---- writer -----------------------------------------------------------------------------------

namespace {

void appendNumber(std::string& out, double v, int decimals) {
  char buf[64];
  if (std::abs(v) < 0.5 * std::pow(10.0, -decimals)) v = 0.0;  // no "-0.000000"
  int n = std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  // Trim trailing zeros (and the point) to keep files small.
  while (n > 1 && buf[n - 1] == '0') --n;
  if (n > 0 && buf[n - 1] == '.') --n;
  out.append(buf, size_t(n));
}

void writeJoint(std::string& out, const Skeleton& s, const std::vector<BvhChannels>& layout,
                const std::vector<std::vector<int>>& children, int j, int depth, double upm, int dec) {
  std::string ind(size_t(depth), '\t');
  out += ind + (j == 0 ? "ROOT " : "JOINT ") + s.names[j] + "\n" + ind + "{\n";
  out += ind + "\tOFFSET ";
  for (int i = 0; i < 3; ++i) {
    if (i) out += ' ';
    appendNumber(out, s.offsets[j][i] * upm, dec);
  }
  out += "\n" + ind + "\tCHANNELS " + std::to_string(layout[j].count) + " " + layout[j].describe() + "\n";
  for (int c : children[j]) writeJoint(out, s, layout, children, c, depth + 1, upm, dec);
  if (s.has_end_site[j]) {
    Vec3 e = s.end_sites[j];
    out += ind + "\tEnd Site\n" + ind + "\t{\n" + ind + "\t\tOFFSET ";
    for (int i = 0; i < 3; ++i) {
      if (i) out += ' ';
      appendNumber(out, e[i] * upm, dec);
    }
    out += "\n" + ind + "\t}\n";
  }
  out += ind + "}\n";
}

// One frame's channels, as one line.
void appendFrameLine(std::string& out, const Quat* rot, const Vec3* pos, const std::vector<BvhChannels>& layout, double upm, int dec) {
  bool first = true;
  for (size_t j = 0; j < layout.size(); ++j) {
    const BvhChannels& ch = layout[j];
    Vec3 e = eulerFromQuat(rot[j], ch.rotationOrder());
    Vec3 p = pos[j] * upm;
    int r = 0;
    for (int i = 0; i < ch.count; ++i) {
      if (!first) out += ' ';
      first = false;
      if (ch.kind[i] < 3) appendNumber(out, p[ch.kind[i]], dec);
      else appendNumber(out, radToDeg(e[r++]), dec);
    }
  }
  out += '\n';
}

}  // namespace

std::string formatBvh(const Motion& m, const std::vector<BvhChannels>* given, const BvhWriteOptions& options) {
  m.skeleton.validate("BVH writer");
  // Never write a number a reader cannot take back: refuse the whole motion instead.
  for (int f = 0; f < m.frames; ++f)
    for (int j = 0; j < m.joints(); ++j) {
      const Vec3& p = m.position(f, j);
      const Quat& q = m.rotation(f, j);
      if (!std::isfinite(p.x + p.y + p.z))
        fail("frame " + std::to_string(f + 1) + ", joint '" + m.skeleton.names[j] + "': the position is not finite (NaN or infinite); nothing was written");
      if (!std::isfinite(q.w + q.x + q.y + q.z))
        fail("frame " + std::to_string(f + 1) + ", joint '" + m.skeleton.names[j] + "': the rotation is not finite (NaN or infinite); nothing was written");
    }
  if (!(m.frame_time > 0) || !std::isfinite(m.frame_time)) fail("the frame time is " + shortNumber(m.frame_time) + "; nothing was written");
  const int J = m.joints();
  if (!(options.metres_per_unit > 0)) fail("BVH writer: units must be positive");
  const double upm = 1.0 / options.metres_per_unit;
  const int dec = std::clamp(options.decimals, 1, 12);
  std::vector<BvhChannels> layout(static_cast<size_t>(J));
  EulerOrder zyx;
  for (int j = 0; j < J; ++j) {
    if (given && int(given->size()) == J) layout[j] = (*given)[j];
    else layout[j] = j == 0 ? BvhChannels::positionAndRotation(zyx) : BvhChannels::rotationOnly(zyx);
    if (!layout[j].hasPosition()) {
      // Add position channels if the translation moves away from the offset.
      const double tol = 0.25 * std::pow(10.0, -dec) * options.metres_per_unit;
      for (int f = 0; f < m.frames; ++f) {
        Vec3 d = m.position(f, j) - m.skeleton.offsets[j];
        if (std::abs(d.x) > tol || std::abs(d.y) > tol || std::abs(d.z) > tol) {
          layout[j] = BvhChannels::positionAndRotation(layout[j].rotationOrder());
          break;
        }
      }
    }
  }
  std::string out;
  out.reserve(size_t(m.frames) * size_t(J) * 40 + 4096);
  out += "HIERARCHY\n";
  writeJoint(out, m.skeleton, layout, m.skeleton.children(), 0, 0, upm, dec);
  out += "MOTION\nFrames: " + std::to_string(m.frames) + "\nFrame Time: ";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.9g", m.frame_time);
  out += buf;
  out += "\n";
  for (int f = 0; f < m.frames; ++f) appendFrameLine(out, &m.rotations[size_t(f) * J], &m.positions[size_t(f) * J], layout, upm, dec);
  return out;
}

void writeBvh(const std::string& path, const Motion& m, const std::vector<BvhChannels>* layout, const BvhWriteOptions& options) {
  std::string text;
  try {
    text = formatBvh(m, layout, options);
  } catch (const Error& e) {
    fail(path + ": " + e.what());
  }
  writeFileAtomic(path, text);
}

// ---- recorder --------------------------------------------------------------------------------

namespace {
constexpr int kFrameCountWidth = 10;  // "Frames:" then the count, right-aligned in this many characters
}

BvhRecorder::BvhRecorder(const std::string& path, const Skeleton& skeleton, double frame_time, const BvhWriteOptions& options)
    : skeleton_(skeleton), file_(std::make_unique<AtomicFile>(path)), file_path_(path) {
  skeleton_.validate("BVH recorder");
  if (!(frame_time > 0) || !std::isfinite(frame_time)) fail(path + ": the frame time is " + shortNumber(frame_time));
  if (!(options.metres_per_unit > 0)) fail(path + ": units must be positive");
  upm_ = 1.0 / options.metres_per_unit;
  dec_ = std::clamp(options.decimals, 1, 12);
  EulerOrder zyx;
  for (int j = 0; j < skeleton_.size(); ++j)
    layout_.push_back(skeleton_.parents[j] < 0 ? BvhChannels::positionAndRotation(zyx) : BvhChannels::rotationOnly(zyx));
  std::string head = "HIERARCHY\n";
  writeJoint(head, skeleton_, layout_, skeleton_.children(), 0, 0, upm_, dec_);
  head += "MOTION\nFrames:";
  count_at_ = head.size();
  head += std::string(size_t(kFrameCountWidth), ' ') + "0\nFrame Time: ";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.9g\n", frame_time);
  head += buf;
  file_->write(head.data(), head.size());
}

BvhRecorder::~BvhRecorder() {
  try {
    close();
  } catch (const Error&) {
    // The destructor of a recording that could not be written leaves no file (AtomicFile).
  }
}

void BvhRecorder::append(const Quat* rot, const Vec3* pos) {
  if (!file_) fail(file_path_ + ": the recording is closed");
  for (int j = 0; j < skeleton_.size(); ++j)
    if (!std::isfinite(rot[j].w + rot[j].x + rot[j].y + rot[j].z + pos[j].x + pos[j].y + pos[j].z))
      fail(file_->path() + ": frame " + std::to_string(frames_ + 1) + ", joint '" + skeleton_.names[j] + "' is not finite");
  line_.clear();
  appendFrameLine(line_, rot, pos, layout_, upm_, dec_);
  file_->write(line_.data(), line_.size());
  ++frames_;
}

void BvhRecorder::close() {
  if (!file_) return;
  std::unique_ptr<AtomicFile> f = std::move(file_);
  char buf[32];
  std::snprintf(buf, sizeof buf, " %*d", kFrameCountWidth, frames_);
  f->patch(count_at_, buf, std::strlen(buf));
  f->commit();
}

}  // namespace mocha
