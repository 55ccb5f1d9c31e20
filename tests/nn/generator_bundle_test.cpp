// The generator's weights in a model bundle: written, read back, refused by a mismatched network.
#include <gtest/gtest.h>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/format/model_bundle.h"
#include "mocha/nn/generator.h"
#include "mocha/nn/serialize.h"
#include "test_util.h"

namespace mocha {
namespace {

TEST(GeneratorBundle, RoundTripWithGeneratorWeights) {
  const SkeletonMap map = mapSkeleton(findProfile("mocha24"), test::mochaSkeleton(), "t");
  nn::GeneratorOptions o;
  o.channels = 16;
  o.encoder_dim_head = o.decoder_dim_head = 8;
  o.mlp_dim = 32;
  o.depth = 1;
  nn::Generator g(o, map);
  g->eval();
  ModelBundle b;
  b.generator_json = o.toJson();
  b.profile = map.profile;
  b.skeleton = map.skeleton;
  const size_t n = size_t(map.joints()) * kJointChannels;
  b.stats = {std::vector<float>(n, 0.5f), std::vector<float>(n, 2.f), std::vector<float>(n, 0.f), std::vector<float>(n, 1.f),
             std::vector<float>(6, 0.f), std::vector<float>(6, 1.f)};
  b.metadata_json = R"({"note": "test"})";
  b.sections["generator"] = nn::moduleToBytes(*g);
  const std::string path = test::tempDir("bundle") + "/m.mocha";
  writeModelBundle(path, b);
  ModelBundle r = readModelBundle(path);
  EXPECT_EQ(r.profile.name, "mocha24");
  EXPECT_EQ(r.skeleton.size(), 24);
  EXPECT_EQ(r.stats.x_std[3], 2.f);
  EXPECT_EQ(r.skeletonMap().joints(), 24);
  nn::Generator g2(nn::GeneratorOptions::fromJson(r.generator_json, "m"), r.skeletonMap());
  nn::moduleFromBytes(*g2, r.sections.at("generator"), "m");
  g2->eval();
  torch::NoGradGuard ng;
  // What the bundle promises: the same weights, bit for bit.
  const auto params = g->named_parameters(), params2 = g2->named_parameters();
  ASSERT_EQ(params.size(), params2.size());
  for (const auto& p : params) {
    ASSERT_TRUE(params2.contains(p.key())) << p.key();
    EXPECT_TRUE(torch::equal(p.value(), params2[p.key()])) << p.key();
  }
  const auto buffers = g->named_buffers(), buffers2 = g2->named_buffers();
  ASSERT_EQ(buffers.size(), buffers2.size());
  for (const auto& b : buffers) EXPECT_TRUE(torch::equal(b.value(), buffers2[b.key()])) << b.key();
  // The same network: kernels chosen at run time (and the tensors' alignment) may change the
  // summation order, so the outputs agree to rounding, not bit for bit.
  auto x = torch::randn({1, 60, 24, 15});
  const auto y = g->forward(x, x), y2 = g2->forward(x, x);
  EXPECT_LT((y - y2).abs().max().item<float>(), 1e-4f * (1.f + y.abs().max().item<float>()));

  // Truncated, flipped and foreign files are refused with the path in the message.
  const std::string bytes = readFile(path);
  auto expectError = [&](const std::string& data, const std::string& needle) {
    writeFileAtomic(path + ".bad", data);
    try {
      readModelBundle(path + ".bad");
      ADD_FAILURE() << needle;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  expectError(bytes.substr(0, bytes.size() - 30), "m.mocha.bad");
  std::string flip = bytes;
  flip[bytes.size() - 100] ^= 1;
  expectError(flip, "checksum");
  expectError("MOCHADS", "not a mocha model");
  // Weights of another size do not load.
  nn::GeneratorOptions big = o;
  big.channels = 32;
  nn::Generator g3(big, map);
  EXPECT_THROW(nn::moduleFromBytes(*g3, r.sections.at("generator"), "m"), Error);
}

}  // namespace
}  // namespace mocha
