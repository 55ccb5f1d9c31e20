#include "options.h"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <string>

namespace mocha::cli {

namespace {

std::string show(const std::string& text) { return "'" + text.substr(0, 40) + (text.size() > 40 ? "...'" : "'"); }

std::string shortReal(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

// Parses all of `text` as a finite real number.
bool parseReal(const std::string& text, double& v) {
  const char* b = text.data();
  const char* e = b + text.size();
  if (b != e && *b == '+') ++b;
  const auto r = std::from_chars(b, e, v);
  return b != e && r.ec == std::errc() && r.ptr == e && std::isfinite(v);
}

// Parses all of `text` as decimal digits, with a leading '-' when `negative_ok`.
template <class T>
bool parseWhole(const std::string& text, T& v) {
  const char* b = text.data();
  const char* e = b + text.size();
  if (b != e && *b == '+') ++b;
  if (b == e || (*b != '-' && (*b < '0' || *b > '9'))) return false;
  const auto r = std::from_chars(b, e, v);
  return r.ec == std::errc() && r.ptr == e;  // an overflow is std::errc::result_out_of_range
}

}  // namespace

CLI::Validator RealIn(double lo, double hi) {
  const std::string rule = "a number from " + shortReal(lo) + " to " + shortReal(hi);
  return CLI::Validator(
      [lo, hi, rule](std::string& text) -> std::string {
        double v;
        if (!parseReal(text, v) || v < lo || v > hi) return "must be " + rule + ", not " + show(text);
        return "";
      },
      "[" + shortReal(lo) + " - " + shortReal(hi) + "]", "RealIn");
}

CLI::Validator PositiveReal(double hi) {
  const std::string rule = "a number > 0 and at most " + shortReal(hi);
  return CLI::Validator(
      [hi, rule](std::string& text) -> std::string {
        double v;
        if (!parseReal(text, v) || !(v > 0) || v > hi) return "must be " + rule + ", not " + show(text);
        return "";
      },
      "POSITIVE", "PositiveReal");
}

CLI::Validator WholeIn(int64_t lo, int64_t hi) {
  const std::string rule = "a whole number from " + std::to_string(lo) + " to " + std::to_string(hi);
  return CLI::Validator(
      [lo, hi, rule](std::string& text) -> std::string {
        int64_t v;
        if (!parseWhole(text, v) || v < lo || v > hi) return "must be " + rule + ", not " + show(text);
        return "";
      },
      "[" + std::to_string(lo) + " - " + std::to_string(hi) + "]", "WholeIn");
}

CLI::Validator Seed() {
  return CLI::Validator(
      [](std::string& text) -> std::string {
        uint64_t v;
        if (text.empty() || text[0] == '-' || !parseWhole(text, v))
          return "must be a whole number from 0 to 18446744073709551615, not " + show(text);
        return "";
      },
      "[0 - 2^64-1]", "Seed");
}

}  // namespace mocha::cli
