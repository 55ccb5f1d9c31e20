// Validators for the command line's numeric options.
//
// CLI11's own (Range, PositiveNumber) compare after converting, so NaN passes every comparison and
// an out-of-range integer ("-1" into an unsigned seed, 10^23 into a 64-bit count) wraps or
// saturates silently. These read the text themselves: a real number must be finite and in range,
// a whole number must be digits (a '-' only where the range allows it) within range, and each
// message states the rule.
#pragma once

#include <cstdint>

#include <CLI/CLI.hpp>

namespace mocha::cli {

// A finite real number from lo to hi.
CLI::Validator RealIn(double lo, double hi);
// A finite real number > 0 (at most hi).
CLI::Validator PositiveReal(double hi = 1e12);
// A whole number from lo to hi (decimal digits, no fraction or exponent).
CLI::Validator WholeIn(int64_t lo, int64_t hi);
// A seed: a whole number from 0 to 2^64 - 1.
CLI::Validator Seed();

}  // namespace mocha::cli
