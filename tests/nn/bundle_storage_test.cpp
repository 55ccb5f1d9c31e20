// A bundle's networks stored in float16 (`mocha model pack`) or on another generator (`mocha model
// rebase`), and the checked loading that reads either format.
#include "mocha/nn/bundle_storage.h"

#include <gtest/gtest.h>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/nn/character_model.h"
#include "mocha/nn/generator.h"
#include "test_util.h"

namespace mocha::nn {
namespace {

struct SmallBundle {
  ModelBundle bundle;
  Generator generator{nullptr};
  CharacterModel character;
};

// A generator of C = 16 and one character with a random matcher, statistics and database.
SmallBundle smallBundle() {
  torch::manual_seed(11);
  SmallBundle s;
  const SkeletonMap map = mapSkeleton(findProfile("mocha24"), test::mochaSkeleton(), "t");
  GeneratorOptions o;
  o.channels = 16;
  o.encoder_dim_head = o.decoder_dim_head = 8;
  o.mlp_dim = 32;
  o.depth = 1;
  s.generator = Generator(o, map);
  s.generator->eval();
  ModelBundle& b = s.bundle;
  b.generator_json = o.toJson();
  b.profile = map.profile;
  b.skeleton = map.skeleton;
  const size_t n = size_t(map.joints()) * kJointChannels;
  b.stats = {std::vector<float>(n, 0.f), std::vector<float>(n, 1.f), std::vector<float>(n, 0.f), std::vector<float>(n, 1.f),
             std::vector<float>(6, 0.f), std::vector<float>(6, 1.f)};
  b.metadata_json = R"({"note": "test"})";
  b.sections["generator"] = moduleToBytes(*s.generator);

  CharacterModel& c = s.character;
  c.name = "tall";
  c.ncm_options = NcmOptions::forGenerator(o);
  c.ncm_options.feedforward = 32;
  c.ncm_options.depth = 1;
  c.ncm = NeuralContextMatcher(c.ncm_options);
  const int64_t N = c.ncm_options.tokens, C = c.ncm_options.channels;
  c.norm.src_cnt_mean = torch::randn({N, C});
  c.norm.src_cnt_std = torch::rand({N, C}) + 0.5;
  c.norm.z_mean = torch::randn({N, C});
  c.norm.z_std = torch::rand({N, C}) + 0.5;
  c.norm.search_mean = torch::randn({N, C});
  c.norm.search_std = torch::rand({N, C}) + 0.5;
  c.database_z = torch::randn({5, N, C});
  c.database_action = torch::arange(5, torch::kInt64);
  c.skeleton = map.skeleton;
  b.characters[c.name] = c.headerJson();
  b.sections["character/tall"] = c.sectionBytes();
  c = CharacterModel::fromBundle(c.name, b.characters[c.name], b.sections["character/tall"], "m");  // as the runtime has it
  return s;
}

double maxRelativeDifference(torch::nn::Module& a, torch::nn::Module& b) {
  double worst = 0;
  const auto pb = b.named_parameters();
  for (const auto& p : a.named_parameters()) {
    const torch::Tensor& x = p.value();
    const torch::Tensor& y = pb[p.key()];
    EXPECT_EQ(y.scalar_type(), torch::kFloat32) << p.key();  // float32 in memory whatever the file
    worst = std::max(worst, ((x - y).abs().max() / (x.abs().max() + 1e-12)).item<double>());
  }
  return worst;
}

TEST(BundleStorage, Float16HalvesTheWeightsAndLoadsIntoFloat32Networks) {
  SmallBundle s = smallBundle();
  const std::string dir = test::tempDir("bundle-storage"), full = dir + "/full.mocha", half = dir + "/half.mocha";
  writeModelBundle(full, s.bundle);
  writeModelBundle(half, withStoredPrecision(s.bundle, StoredPrecision::Float16, full));
  const ModelBundle h = readModelBundle(half);
  // (A toy network: the archive's own records are a good part of its size; a real one halves.)
  EXPECT_LT(h.sections.at("generator").size(), 0.85 * s.bundle.sections.at("generator").size());
  EXPECT_LT(h.sections.at("character/tall").size(), s.bundle.sections.at("character/tall").size());
  EXPECT_NE(h.metadata_json.find("\"weights\":\"float16\""), std::string::npos) << h.metadata_json;
  EXPECT_NE(h.metadata_json.find("\"note\":\"test\""), std::string::npos);  // the rest kept

  // The generator: every parameter within float16's rounding (2^-11 relative), buffers exact.
  Generator g = loadGenerator(h, half);
  const double gen_error = maxRelativeDifference(*s.generator, *g);
  EXPECT_GT(gen_error, 0.0);  // rounded: really stored in float16
  EXPECT_LT(gen_error, 1e-3);
  const auto bufs = g->named_buffers();
  for (const auto& b : s.generator->named_buffers()) EXPECT_TRUE(torch::equal(b.value(), bufs[b.key()])) << b.key();
  torch::NoGradGuard ng;
  auto x = torch::randn({1, 60, 24, 15});
  const auto y = s.generator->forward(x, x), y16 = g->forward(x, x);
  EXPECT_LT((y - y16).abs().max().item<float>(), 0.02f * (1.f + y.abs().max().item<float>()));

  // The character: its matcher rounded, its statistics and database as they were.
  CharacterModel c = CharacterModel::fromBundle("tall", h.characters.at("tall"), h.sections.at("character/tall"), half);
  EXPECT_LT(maxRelativeDifference(*s.character.ncm, *c.ncm), 1e-3);
  EXPECT_TRUE(torch::equal(c.norm.z_std, s.character.norm.z_std));
  EXPECT_TRUE(torch::equal(c.database_z, s.character.database_z));
  const int64_t N = c.ncm_options.tokens, C = c.ncm_options.channels;
  auto cond = torch::randn({2, 2 * N, C});
  const auto z = s.character.ncm->sample(cond, true), z16 = c.ncm->sample(cond, true);
  EXPECT_LT((z - z16).abs().max().item<float>(), 0.05f * (1.f + z.abs().max().item<float>()));

  // Back to float32: the float16 values exactly (nothing further lost), the file as large as before.
  const ModelBundle back = withStoredPrecision(h, StoredPrecision::Float32, half);
  Generator g32 = loadGenerator(back, "back");
  EXPECT_EQ(maxRelativeDifference(*g, *g32), 0.0);
  EXPECT_NE(back.metadata_json.find("\"weights\":\"float32\""), std::string::npos);
}

// A generator with `s`'s weights and its decoder's moved (what a --freeze-encoder run yields),
// as a stage-1 bundle.
ModelBundle withNewDecoder(const SmallBundle& s, Generator& g) {
  g = loadGenerator(s.bundle, "small");
  torch::NoGradGuard ng;
  for (auto& p : g->decoder->parameters()) p.add_(0.1);
  ModelBundle b = s.bundle;
  b.characters.clear();
  b.sections = {{"generator", moduleToBytes(*g)}};
  b.metadata_json = R"({"stage1": {"steps": 3}})";
  return b;
}

TEST(BundleStorage, ABundleTakesAGeneratorThatSharesItsEncoder) {
  SmallBundle s = smallBundle();
  Generator g{nullptr};
  const ModelBundle stage1 = withNewDecoder(s, g);
  const ModelBundle out = withGenerator(s.bundle, "model.mocha", stage1, "fine.mocha");
  EXPECT_EQ(out.characters, s.bundle.characters);
  EXPECT_EQ(out.sections.at("character/tall"), s.bundle.sections.at("character/tall"));
  EXPECT_NE(out.metadata_json.find("\"generator_from\""), std::string::npos) << out.metadata_json;
  EXPECT_NE(out.metadata_json.find("fine.mocha"), std::string::npos);
  Generator got = loadGenerator(out, "out");
  EXPECT_EQ(maxRelativeDifference(*g, *got), 0.0);  // the new decoder, in float32 as the bundle was

  // A packed bundle: the encoder compared within float16 rounding, the new generator packed too.
  const ModelBundle packed = withStoredPrecision(s.bundle, StoredPrecision::Float16, "model.mocha");
  const ModelBundle out16 = withGenerator(packed, "packed.mocha", stage1, "fine.mocha");
  EXPECT_LT(out16.sections.at("generator").size(), 0.85 * out.sections.at("generator").size());
  EXPECT_LT(maxRelativeDifference(*g, *loadGenerator(out16, "out16")), 1e-3);

  auto expectRefused = [&](const ModelBundle& other, const std::string& needle) {
    try {
      withGenerator(s.bundle, "model.mocha", other, "other.mocha");
      ADD_FAILURE() << needle;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("other.mocha"), std::string::npos) << e.what();
    }
  };
  // An encoder trained on: the matchers would read features they never saw.
  Generator moved = loadGenerator(stage1, "stage1");
  {
    torch::NoGradGuard ng;
    moved->encoder->parameters()[0].add_(0.01);
  }
  ModelBundle other = stage1;
  other.sections["generator"] = moduleToBytes(*moved);
  expectRefused(other, "its encoder differs");
  other = stage1;
  other.stats.x_std[3] *= 2;
  expectRefused(other, "normalisation");
  other = stage1;
  GeneratorOptions wider = GeneratorOptions::fromJson(stage1.generator_json, "t");
  wider.depth = 2;
  other.generator_json = wider.toJson();
  expectRefused(other, "configuration differs");
}

TEST(BundleStorage, CheckedLoadingNamesAMissingOrMisshapenTensor) {
  torch::nn::Linear with_bias(torch::nn::LinearOptions(4, 3)), without(torch::nn::LinearOptions(4, 3).bias(false)),
      wider(torch::nn::LinearOptions(5, 3));
  auto expectError = [](torch::nn::Module& into, const std::string& bytes, const std::string& needle) {
    try {
      moduleFromBytes(into, bytes, "w.mocha");
      ADD_FAILURE() << needle;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("w.mocha"), std::string::npos) << e.what();
    }
  };
  expectError(*with_bias, moduleToBytes(*without), "tensor 'bias' is missing");
  expectError(*wider, moduleToBytes(*with_bias), "tensor 'weight' has another shape");
  expectError(*wider, moduleToBytes(*with_bias, StoredPrecision::Float16), "tensor 'weight' has another shape");
  // A float16 archive fills a float32 module; the module keeps its format.
  torch::nn::Linear into(torch::nn::LinearOptions(4, 3));
  moduleFromBytes(*into, moduleToBytes(*with_bias, StoredPrecision::Float16), "w.mocha");
  EXPECT_EQ(into->weight.scalar_type(), torch::kFloat32);
  EXPECT_TRUE(torch::allclose(into->weight, with_bias->weight, 1e-3, 1e-3));
  // A nested module that is not in the archive.
  torch::nn::Sequential one(torch::nn::Linear(4, 3)), two(torch::nn::Linear(4, 3), torch::nn::Linear(3, 3));
  expectError(*two, moduleToBytes(*one), "module '1' is missing");
}

}  // namespace
}  // namespace mocha::nn
