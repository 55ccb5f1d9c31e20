// Open Sound Control 1.0 (the opensoundcontrol.org 1.0 specification), the framing VMC streams use:
// messages and bundles in UDP datagrams, written and read by this small codec (why not liblo:
// VMC needs six argument types and bundles, and network input is hostile, so the reader is ours
// to bound: every size checked against the datagram, nesting and counts limited, no exceptions,
// no allocation beyond the limits).
//
// A message: the address ("/VMC/Ext/Bone/Pos"), a type-tag string (",sfffffff") and the arguments,
// each padded to 4 bytes, numbers big-endian. A bundle: "#bundle", a 64-bit time tag, then
// elements, each an int32 size and a message or bundle.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace mocha::live {

struct OscArg {
  // i int32, f float32, s string, b blob, h int64, d float64, t time tag, T true, F false, N nil,
  // I impulse.
  char type = 'N';
  int64_t i = 0;       // i, h, t
  double f = 0;        // f, d
  std::string s;       // s, b (bytes)
  static OscArg int32(int32_t v);
  static OscArg float32(float v);
  static OscArg string(std::string v);
};

struct OscMessage {
  std::string address;
  std::vector<OscArg> args;
  // The argument's value where it has that type; false otherwise (or past the end).
  bool getFloat(size_t k, float& v) const;
  bool getInt(size_t k, int32_t& v) const;
  bool getString(size_t k, std::string& v) const;
};

// A datagram holding one message, or a bundle of them (time tag 1: "immediately").
std::string encodeOsc(const OscMessage& m);
std::string encodeOscBundle(const std::vector<OscMessage>& messages, uint64_t time_tag = 1);

struct OscLimits {
  int max_depth = 4;            // bundles within bundles
  size_t max_messages = 4096;   // per datagram
  size_t max_args = 256;        // per message
};

// Every message of a datagram, bundles flattened in order. False, with `error` saying what and at
// which byte, on anything malformed: a truncated or unterminated string, a size past the end, an
// unknown type tag, an address not starting with '/', nesting or counts past the limits. Never
// throws; `out` then holds the messages before the fault.
bool decodeOsc(const void* data, size_t size, std::vector<OscMessage>& out, std::string& error, const OscLimits& limits = {});

}  // namespace mocha::live
