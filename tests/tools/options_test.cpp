// The command line's numeric validators (tools/mocha/options.h) against every kind of bad text.
#include "mocha/options.h"

#include <gtest/gtest.h>

namespace mocha::cli {
namespace {

// The validator's message for `text`; empty when accepted.
std::string check(const CLI::Validator& v, std::string text) { return v(text); }

TEST(Options, RealNumbersMustBeFiniteAndInRange) {
  const CLI::Validator v = RealIn(0, 2);
  for (const char* ok : {"0", "2", "0.05", "+1", "1e-3", "2.0"}) EXPECT_EQ(check(v, ok), "") << ok;
  for (const char* bad : {"nan", "NaN", "-nan", "inf", "-inf", "infinity", "1e999", "-1e999", "2.0001", "-0.1", "1x", "0x1", "", " 1", "1 ", "--1"}) {
    const std::string msg = check(v, bad);
    EXPECT_NE(msg, "") << "accepted '" << bad << "'";
    EXPECT_NE(msg.find("must be a number from 0 to 2"), std::string::npos) << msg;
  }
  const CLI::Validator p = PositiveReal(1);
  EXPECT_EQ(check(p, "1e-4"), "");
  for (const char* bad : {"0", "-1e-4", "nan", "inf", "1.5"}) EXPECT_NE(check(p, bad), "") << bad;
}

TEST(Options, WholeNumbersMustBeDigitsInRange) {
  const CLI::Validator v = WholeIn(0, 256);
  for (const char* ok : {"0", "256", "+7", "12"}) EXPECT_EQ(check(v, ok), "") << ok;
  for (const char* bad : {"-1", "257", "1.5", "1e2", "nan", "inf", "99999999999999999999999", "-99999999999999999999999", "0x10", "", "7 ", "seven"}) {
    const std::string msg = check(v, bad);
    EXPECT_NE(msg, "") << "accepted '" << bad << "'";
    EXPECT_NE(msg.find("must be a whole number from 0 to 256"), std::string::npos) << msg;
  }
  EXPECT_EQ(check(WholeIn(-5, 5), "-5"), "");
}

TEST(Options, SeedsCoverAllOf64BitsAndNothingElse) {
  const CLI::Validator v = Seed();
  for (const char* ok : {"0", "1777", "18446744073709551615"}) EXPECT_EQ(check(v, ok), "") << ok;
  for (const char* bad : {"-1", "18446744073709551616", "99999999999999999999999", "1.0", "nan", "", "-0"}) {
    const std::string msg = check(v, bad);
    EXPECT_NE(msg, "") << "accepted '" << bad << "'";
    EXPECT_NE(msg.find("must be a whole number from 0 to 18446744073709551615"), std::string::npos) << msg;
  }
}

}  // namespace
}  // namespace mocha::cli
