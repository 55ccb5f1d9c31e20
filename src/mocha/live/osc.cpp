#include "mocha/live/osc.h"

#include <cstring>

namespace mocha::live {

namespace {

void putU32(std::string& out, uint32_t v) {
  for (int s = 24; s >= 0; s -= 8) out.push_back(char((v >> s) & 0xff));
}
void putU64(std::string& out, uint64_t v) {
  putU32(out, uint32_t(v >> 32));
  putU32(out, uint32_t(v));
}
void pad(std::string& out) {
  while (out.size() % 4) out.push_back('\0');
}
// An OSC string: the bytes, at least one NUL, padded to 4.
void putString(std::string& out, const std::string& s) {
  out += s;
  out.push_back('\0');
  pad(out);
}

void encodeMessage(std::string& out, const OscMessage& m) {
  putString(out, m.address);
  std::string tags = ",";
  for (const OscArg& a : m.args) tags.push_back(a.type);
  putString(out, tags);
  for (const OscArg& a : m.args) {
    switch (a.type) {
      case 'i': putU32(out, uint32_t(int32_t(a.i))); break;
      case 'f': {
        const float f = float(a.f);
        uint32_t u;
        std::memcpy(&u, &f, 4);
        putU32(out, u);
        break;
      }
      case 'h': case 't': putU64(out, uint64_t(a.i)); break;
      case 'd': {
        uint64_t u;
        std::memcpy(&u, &a.f, 8);
        putU64(out, u);
        break;
      }
      case 's': putString(out, a.s); break;
      case 'b':
        putU32(out, uint32_t(a.s.size()));
        out += a.s;
        pad(out);
        break;
      default: break;  // T F N I: no data
    }
  }
}

// The reader: a bounded cursor over the datagram.
class Reader {
 public:
  Reader(const uint8_t* p, size_t n, const OscLimits& l, std::vector<OscMessage>& out) : base_(p), limits_(l), out_(out) { (void)n; }

  bool packet(size_t begin, size_t end, int depth) {
    if (end - begin < 4 || (end - begin) % 4) return fault(begin, "a packet of " + std::to_string(end - begin) + " bytes (OSC packets are a positive multiple of 4)");
    if (base_[begin] == '#') return bundle(begin, end, depth);
    return message(begin, end);
  }

  std::string error;

 private:
  bool fault(size_t at, const std::string& what) {
    error = "byte " + std::to_string(at) + ": " + what;
    return false;
  }
  uint32_t u32(size_t at) const {
    return (uint32_t(base_[at]) << 24) | (uint32_t(base_[at + 1]) << 16) | (uint32_t(base_[at + 2]) << 8) | uint32_t(base_[at + 3]);
  }
  // A padded string from `at` before `end`; advances `at`.
  bool string(size_t& at, size_t end, std::string& s, const char* what) {
    const uint8_t* nul = static_cast<const uint8_t*>(std::memchr(base_ + at, 0, end - at));
    if (!nul) return fault(at, std::string("unterminated ") + what);
    const size_t len = size_t(nul - (base_ + at));
    s.assign(reinterpret_cast<const char*>(base_ + at), len);
    const size_t next = at + ((len + 4) & ~size_t(3));
    if (next > end) return fault(at, std::string(what) + " padding runs past the end");
    at = next;
    return true;
  }
  bool bundle(size_t at, size_t end, int depth) {
    if (depth >= limits_.max_depth) return fault(at, "bundles nested deeper than " + std::to_string(limits_.max_depth));
    if (end - at < 16 || std::memcmp(base_ + at, "#bundle\0", 8) != 0) return fault(at, "not a bundle (\"#bundle\" and a time tag expected)");
    at += 16;
    while (at < end) {
      if (end - at < 4) return fault(at, "a bundle element's size is cut off");
      const uint32_t n = u32(at);
      at += 4;
      if (n > end - at) return fault(at - 4, "a bundle element of " + std::to_string(n) + " bytes runs past the end");
      if (!packet(at, at + n, depth + 1)) return false;
      at += n;
    }
    return true;
  }
  bool message(size_t at, size_t end) {
    if (out_.size() >= limits_.max_messages) return fault(at, "more than " + std::to_string(limits_.max_messages) + " messages");
    OscMessage m;
    const size_t start = at;
    if (!string(at, end, m.address, "address")) return false;
    if (m.address.empty() || m.address[0] != '/') return fault(start, "an address that does not start with '/'");
    std::string tags;
    if (at == end) {  // OSC 1.0 allows a message without a type-tag string: no arguments
      out_.push_back(std::move(m));
      return true;
    }
    const size_t tag_at = at;
    if (!string(at, end, tags, "type tags")) return false;
    if (tags.empty() || tags[0] != ',') return fault(tag_at, "type tags that do not start with ','");
    if (tags.size() - 1 > limits_.max_args) return fault(tag_at, "more than " + std::to_string(limits_.max_args) + " arguments");
    for (size_t k = 1; k < tags.size(); ++k) {
      OscArg a;
      a.type = tags[k];
      auto need = [&](size_t n) { return end - at >= n ? true : fault(at, std::string("argument '") + a.type + "' is cut off"); };
      switch (a.type) {
        case 'i':
          if (!need(4)) return false;
          a.i = int32_t(u32(at));
          at += 4;
          break;
        case 'f': {
          if (!need(4)) return false;
          const uint32_t u = u32(at);
          float f;
          std::memcpy(&f, &u, 4);
          a.f = f;
          at += 4;
          break;
        }
        case 'h': case 't': case 'd': {
          if (!need(8)) return false;
          const uint64_t u = (uint64_t(u32(at)) << 32) | u32(at + 4);
          if (a.type == 'd') std::memcpy(&a.f, &u, 8);
          else a.i = int64_t(u);
          at += 8;
          break;
        }
        case 's': case 'S':
          a.type = 's';
          if (!string(at, end, a.s, "string argument")) return false;
          break;
        case 'b': {
          if (!need(4)) return false;
          const uint32_t n = u32(at);
          at += 4;
          const size_t padded = (size_t(n) + 3) & ~size_t(3);
          if (padded > end - at) return fault(at - 4, "a blob of " + std::to_string(n) + " bytes runs past the end");
          a.s.assign(reinterpret_cast<const char*>(base_ + at), n);
          at += padded;
          break;
        }
        case 'T': case 'F': case 'N': case 'I': break;
        default: return fault(tag_at, std::string("unknown type tag '") + (a.type >= 32 && a.type < 127 ? std::string(1, a.type) : "\\x" + std::to_string(int(uint8_t(a.type)))) + "'");
      }
      m.args.push_back(std::move(a));
    }
    if (at != end) return fault(at, std::to_string(end - at) + " bytes after the last argument");
    out_.push_back(std::move(m));
    return true;
  }

  const uint8_t* base_;
  OscLimits limits_;
  std::vector<OscMessage>& out_;
};

}  // namespace

OscArg OscArg::int32(int32_t v) {
  OscArg a;
  a.type = 'i';
  a.i = v;
  return a;
}
OscArg OscArg::float32(float v) {
  OscArg a;
  a.type = 'f';
  a.f = v;
  return a;
}
OscArg OscArg::string(std::string v) {
  OscArg a;
  a.type = 's';
  a.s = std::move(v);
  return a;
}

bool OscMessage::getFloat(size_t k, float& v) const {
  if (k >= args.size() || args[k].type != 'f') return false;
  v = float(args[k].f);
  return true;
}
bool OscMessage::getInt(size_t k, int32_t& v) const {
  if (k >= args.size() || args[k].type != 'i') return false;
  v = int32_t(args[k].i);
  return true;
}
bool OscMessage::getString(size_t k, std::string& v) const {
  if (k >= args.size() || args[k].type != 's') return false;
  v = args[k].s;
  return true;
}

std::string encodeOsc(const OscMessage& m) {
  std::string out;
  encodeMessage(out, m);
  return out;
}

std::string encodeOscBundle(const std::vector<OscMessage>& messages, uint64_t time_tag) {
  std::string out = std::string("#bundle") + '\0';
  putU64(out, time_tag);
  for (const OscMessage& m : messages) {
    std::string e;
    encodeMessage(e, m);
    putU32(out, uint32_t(e.size()));
    out += e;
  }
  return out;
}

bool decodeOsc(const void* data, size_t size, std::vector<OscMessage>& out, std::string& error, const OscLimits& limits) {
  out.clear();
  error.clear();
  if (!data || size == 0) {
    error = "an empty datagram";
    return false;
  }
  Reader r(static_cast<const uint8_t*>(data), size, limits, out);
  const bool ok = r.packet(0, size, 0);
  error = r.error;
  return ok;
}

}  // namespace mocha::live
