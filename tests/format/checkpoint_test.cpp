#include "mocha/format/checkpoint.h"

#include <gtest/gtest.h>

#include "mocha/core/error.h"

namespace mocha::train {
namespace {

std::string errorOf(const std::string& json) {
  try {
    CheckpointHeader::fromJson(json, "c.mck");
  } catch (const Error& e) {
    return e.what();
  }
  return "no error";
}

TEST(CheckpointHeader, RoundTripsAndValidatesEveryField) {
  CheckpointHeader h;
  h.task = "stage2";
  h.identity = "stage2, character 'proud'";
  h.step = 40;
  h.steps = 100;
  h.seed = 18446744073709551615ull;
  h.rng.discard(12345);
  h.seconds = 5025.25;
  const CheckpointHeader back = CheckpointHeader::fromJson(h.toJson(), "c.mck");
  EXPECT_EQ(back.task, h.task);
  EXPECT_EQ(back.identity, h.identity);
  EXPECT_EQ(back.step, 40);
  EXPECT_EQ(back.steps, 100);
  EXPECT_EQ(back.seed, h.seed);
  EXPECT_TRUE(back.rng == h.rng);
  EXPECT_DOUBLE_EQ(back.seconds, 5025.25);
  // Each field is checked before anything is restored, and the message names it.
  const std::string good = h.toJson();
  auto edit = [&](const std::string& from, const std::string& to) {
    std::string s = good;
    const size_t p = s.find(from);
    EXPECT_NE(p, std::string::npos) << from;
    return s.replace(p, from.size(), to);
  };
  EXPECT_NE(errorOf("{").find("c.mck: corrupt checkpoint header"), std::string::npos);
  EXPECT_NE(errorOf("[1]").find("not a JSON object"), std::string::npos);
  EXPECT_NE(errorOf(edit("\"step\":40", "\"step\":-1")).find("'step' must be a whole number >= 0"), std::string::npos);
  EXPECT_NE(errorOf(edit("\"step\":40", "\"step\":\"40\"")).find("'step'"), std::string::npos);
  EXPECT_NE(errorOf(edit("\"task\":\"stage2\"", "\"task\":7")).find("'task' must be a string"), std::string::npos);
  EXPECT_NE(errorOf(edit("\"rng\":\"", "\"rng\":\"x")).find("'rng' is not a random generator's state"), std::string::npos);
  EXPECT_NE(errorOf(edit("mocha-checkpoint", "mocha-model")).find("'format'"), std::string::npos);
  EXPECT_NE(errorOf(edit("\"seconds\":5025.25", "\"seconds\":-3")).find("'seconds' must be a number of seconds"), std::string::npos);
  EXPECT_NE(errorOf(edit("\"seconds\":5025.25", "\"seconds\":\"1\"")).find("'seconds'"), std::string::npos);
  // A header without "identity" or "seconds" (written before they existed) is accepted.
  EXPECT_EQ(CheckpointHeader::fromJson(edit(",\"identity\":\"stage2, character 'proud'\"", ""), "old.mck").identity, "");
  EXPECT_EQ(CheckpointHeader::fromJson(edit(",\"seconds\":5025.25", ""), "old.mck").seconds, 0);
}

}  // namespace
}  // namespace mocha::train
