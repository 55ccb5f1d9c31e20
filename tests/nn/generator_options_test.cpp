#include "mocha/nn/generator_options.h"

#include <gtest/gtest.h>

#include <string>

#include "mocha/core/error.h"

namespace mocha::nn {
namespace {

TEST(GeneratorOptions, BadConfigurationsAreRejected) {
  EXPECT_THROW(GeneratorOptions::preset("huge"), Error);
  GeneratorOptions o;
  o.window = 62;
  EXPECT_THROW(o.validate(), Error);
  o = GeneratorOptions();
  o.dropout = 1.5;
  EXPECT_THROW(o.validate(), Error);
}

TEST(GeneratorOptions, RoundTripThroughJsonAndBadJsonNamesTheFileAndField) {
  GeneratorOptions o = GeneratorOptions::preset("cpu");
  o.context = ContextMapping::MlpInstanceNorm;
  o.adain = false;
  o.joint_kernel = 7;
  const GeneratorOptions back = GeneratorOptions::fromJson(o.toJson(), "m.mocha");
  EXPECT_EQ(back.channels, 128);
  EXPECT_EQ(back.context, ContextMapping::MlpInstanceNorm);
  EXPECT_FALSE(back.adain);
  EXPECT_EQ(back.joint_kernel, 7);
  EXPECT_EQ(back.toJson(), o.toJson());
  auto expectError = [](const std::string& text, const std::string& needle) {
    try {
      GeneratorOptions::fromJson(text, "m.mocha");
      ADD_FAILURE() << text;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("m.mocha"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  std::string text = o.toJson();
  expectError(text.substr(0, text.size() / 2), "m.mocha");
  expectError(R"({"channels": 128})", "window");
  std::string context = text;
  context.replace(context.find("mlp-instance-norm"), 17, "layer-norm");
  expectError(context, "layer-norm");
  std::string odd = text;
  odd.replace(odd.find("\"joint_kernel\":7"), 16, "\"joint_kernel\":6");
  expectError(odd, "odd");
}

}  // namespace
}  // namespace mocha::nn
