#include "mocha/nn/ncm.h"

#include <gtest/gtest.h>

#include "mocha/core/error.h"
#include "mocha/nn/generator.h"
#include "mocha/nn/serialize.h"
#include "mocha/nn/reference_names.h"
#include "parity_data.h"

namespace mocha::nn {
namespace {

TEST(Ncm, PaperSizeHasTheReferenceParameterCount) {
  NeuralContextMatcher m(NcmOptions::forGenerator(GeneratorOptions::preset("paper")));
  // ../shared/reference/parity/README: the reference CVAE at C = 256 has 3,691,008 parameters.
  EXPECT_EQ(countParameters(*m), 3691008);
}

TEST(Ncm, AblationsChangeTheConditionAndDropThePrior) {
  NcmOptions o = NcmOptions::forGenerator(GeneratorOptions::preset("cpu"));
  o.tokens = 12;
  o.autoregressive = false;
  o.prior = false;
  NeuralContextMatcher m(o);
  m->eval();
  torch::NoGradGuard ng;
  auto c = torch::randn({3, 12, o.channels});
  auto [mu, logvar] = m->prior(c);
  EXPECT_EQ(mu.abs().max().item<float>(), 0.f);  // N(0, I)
  EXPECT_EQ(logvar.abs().max().item<float>(), 0.f);
  auto z = m->sample(c, false);
  EXPECT_EQ(z.sizes(), (std::vector<int64_t>{3, 12, o.channels}));
  auto [pm, pl] = m->posterior(c, torch::randn({3, 12, o.channels}));
  EXPECT_EQ(pm.sizes(), (std::vector<int64_t>{3, o.channels}));
}

TEST(Ncm, SeededSamplingIsReproducible) {
  NcmOptions o = NcmOptions::forGenerator(GeneratorOptions::preset("cpu"));
  o.tokens = 6;
  NeuralContextMatcher m(o);
  m->eval();
  torch::NoGradGuard ng;
  auto c = torch::randn({1, 12, o.channels});
  auto g1 = torch::make_generator<torch::CPUGeneratorImpl>(5), g2 = torch::make_generator<torch::CPUGeneratorImpl>(5);
  // The same noise gives the same sample, up to the rounding of run-time-chosen kernels; other
  // noise gives a clearly different one.
  auto near = [](const torch::Tensor& x, const torch::Tensor& y) { return (x - y).abs().max().item<float>() < 1e-5f; };
  auto a = m->sample(c, false, &g1), b = m->sample(c, false, &g2);
  EXPECT_TRUE(near(a, b));
  auto d = m->sample(c, false, &g1);  // the generator moved on
  EXPECT_GT((a - d).abs().max().item<float>(), 1e-2f);
  EXPECT_TRUE(near(m->sample(c, true), m->sample(c, true)));
}

TEST(Ncm, FrozenDecoderAndReadOutOnlyLayerGiveTheSameValues) {
  NcmOptions o = NcmOptions::forGenerator(GeneratorOptions::preset("cpu"));
  o.tokens = 6;
  NeuralContextMatcher m(o);
  m->eval();
  torch::NoGradGuard ng;
  auto c = torch::randn({2, 12, o.channels});
  auto s = torch::randn({2, o.channels});
  auto plain = m->decode(s, c);
  m->freeze();
  EXPECT_LT((m->decode(s, c) - plain).abs().max().item<float>(), 1e-5f);
  m->train();  // drops the frozen block: training sees the whole first layer again
  m->eval();
  EXPECT_LT((m->decode(s, c) - plain).abs().max().item<float>(), 1e-5f);
  // The first layer's self-attention is computed again: a change to it shows (a kept frozen
  // block would hide it and give the old values).
  m->decoder[0]->as<PostNormDecoderLayer>()->self_attn->out_proj->weight.mul_(3.0);
  EXPECT_GT((m->decode(s, c) - plain).abs().max().item<float>(), 1e-3f);
  // The prior's last layer computes only the two read-out tokens: the same as all of them.
  auto layer = m->prior_net->layers[0]->as<PostNormEncoderLayer>();
  auto x = torch::randn({2, 14, o.channels});
  auto all = layer->forward(x);
  auto two = layer->forward(x, 2);
  ASSERT_EQ(two.size(1), 2);
  EXPECT_LT((two - all.narrow(1, 0, 2)).abs().max().item<float>(), 1e-5f);
}

TEST(Ncm, KlOfIdenticalGaussiansIsZeroAndMatchesTheClosedForm) {
  auto mu = torch::tensor({{0.5f, -1.f}}), lv = torch::tensor({{0.2f, -0.3f}});
  EXPECT_NEAR(gaussianKl(mu, lv, mu, lv).item<float>(), 0.f, 1e-7);
  // KL(N(1, 1) || N(0, 4)) = log 2 + (1 + 1) / 8 - 1/2.
  auto kl = gaussianKl(torch::tensor({{1.f}}), torch::tensor({{0.f}}), torch::tensor({{0.f}}), torch::tensor({{float(std::log(4.0))}}));
  EXPECT_NEAR(kl.item<float>(), std::log(2.0) + 0.25 - 0.5, 1e-6);
}

TEST(Ncm, OptionsRoundTripThroughJsonAndBadJsonNamesTheSource) {
  NcmOptions o;
  o.channels = 64;
  o.prior = false;
  NcmOptions b = NcmOptions::fromJson(o.toJson(), "x");
  EXPECT_EQ(b.channels, 64);
  EXPECT_FALSE(b.prior);
  try {
    NcmOptions::fromJson("{\"channels\": 64}", "model.mocha");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("model.mocha"), std::string::npos);
  }
  // A value out of range names the file too, not only the setting.
  std::string odd = o.toJson();
  odd.replace(odd.find("\"channels\":64"), 13, "\"channels\":63");
  try {
    NcmOptions::fromJson(odd, "model.mocha");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("model.mocha: context matcher configuration: channels"), std::string::npos) << e.what();
  }
}

TEST(Parity, NcmReproducesTheReferencePriorPosteriorAndDecoder) {
  test::ParityData d;
  if (!test::loadParity(d)) GTEST_SKIP() << "../shared/reference/parity not found: parity test skipped";
  NcmOptions o;
  o.channels = d.config.at("cvae_latent");
  o.feedforward = d.config.at("cvae_ff");
  o.heads = d.config.at("cvae_heads");
  o.depth = d.config.at("cvae_depth");
  o.tokens = 90;
  NeuralContextMatcher m(o);
  EXPECT_EQ(countParameters(*m), 234624);
  auto params = m->named_parameters(true);
  torch::NoGradGuard ng;
  int loaded = 0;
  for (const auto& [name, t] : d.tensors) {
    if (name.rfind("cvae.", 0) != 0) continue;
    const std::string ours = referenceToMochaName(name);
    ASSERT_FALSE(ours.empty()) << "no counterpart for " << name;
    auto* p = params.find(ours);
    ASSERT_NE(p, nullptr) << name << " -> " << ours;
    ASSERT_EQ(p->sizes(), t.sizes()) << name;
    p->copy_(t);
    ++loaded;
  }
  EXPECT_EQ(loaded, int(params.size()));
  m->eval();
  const auto& c = d.at("in.ncm_condition");
  auto [mu, logvar] = m->prior(c);
  test::expectTensorsClose(mu, d.at("out.prior_mu"), "prior mu");
  test::expectTensorsClose(logvar, d.at("out.prior_logvar"), "prior log-variance");
  auto [pmu, plogvar] = m->posterior(c, d.at("out.z_cha"));
  test::expectTensorsClose(pmu, d.at("out.posterior_mu"), "posterior mu");
  test::expectTensorsClose(plogvar, d.at("out.posterior_logvar"), "posterior log-variance");
  test::expectTensorsClose(m->decode(d.at("out.prior_mu"), c), d.at("out.ncm_decoded_from_prior_mu"), "decoder");
  test::expectTensorsClose(m->sample(c, true), d.at("out.ncm_decoded_from_prior_mu"), "deterministic sample");
  m->freeze();  // the runtime's path: the constant first block, packed products
  test::expectTensorsClose(m->decode(d.at("out.prior_mu"), c), d.at("out.ncm_decoded_from_prior_mu"), "decoder (frozen)");
  auto [fmu, flogvar] = m->prior(c);
  test::expectTensorsClose(fmu, d.at("out.prior_mu"), "prior mu (frozen)");
  test::expectTensorsClose(flogvar, d.at("out.prior_logvar"), "prior log-variance (frozen)");
}

TEST(ReferenceNames, MapEveryContextMatcherKey) {
  EXPECT_EQ(referenceToMochaName("cvae.prior_net.mu_token"), "prior_net.mu_token");
  EXPECT_EQ(referenceToMochaName("cvae.encoder.encoder.layers.1.norm2.bias"), "posterior_net.layers.1.norm2.bias");
  EXPECT_EQ(referenceToMochaName("cvae.decoder.decoder.layers.0.multihead_attn.in_proj_weight"), "decoder.0.multihead_attn.in_proj_weight");
  EXPECT_EQ(referenceToMochaName("cvae.bogus"), "");
}

}  // namespace
}  // namespace mocha::nn
