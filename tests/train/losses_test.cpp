#include "mocha/train/losses.h"

#include <gtest/gtest.h>

#include "mocha/core/error.h"
#include "mocha/nn/reference_names.h"
#include "parity_data.h"
#include "test_util.h"

namespace mocha::train {
namespace {

std::vector<int> parents25() {
  const std::vector<int> p24 = {-1, 0, 1, 2, 3, 0, 5, 6, 7, 8, 9, 10, 11, 8, 13, 14, 8, 16, 17, 18, 0, 20, 21, 22};
  std::vector<int> p = {-1};
  for (int x : p24) p.push_back(x + 1);
  return p;
}


TEST(Losses, RotationConversionsAgree) {
  auto q = torch::randn({50, 4});
  q = q / q.norm(2, -1, true);
  auto m = matrixFromQuat(q);
  auto back = quatFromMatrix(m);
  // Same rotation (up to sign).
  auto d = (back * q).sum(-1).abs();
  EXPECT_GT(d.min().item<float>(), 1 - 1e-5);
  test::expectTensorsClose(matrixFrom6D(sixDFromMatrix(m), true), m, "6D round trip", 1e-5);
  auto v = torch::randn({50, 3});
  test::expectTensorsClose(quatRotate(q, v), torch::matmul(m, v.unsqueeze(-1)).squeeze(-1), "rotate", 1e-5);
}

TEST(Losses, Normalize6dIgnoresTheFirstColumnsLength) {
  using torch::indexing::Slice;
  auto y = torch::randn({1, 4, 25, 15}) * 0.3;
  auto scaled = y.clone();
  for (int c : {3, 5, 7}) scaled.index_put_({"...", c}, y.index({"...", c}) * 2.5);
  auto a = xFromY(y, parents25(), true), b = xFromY(scaled, parents25(), true);
  test::expectTensorsClose(a, b, "normalised 6D", 1e-4);
  // The reference (not normalised) lets the length scale the skeleton.
  EXPECT_GT((xFromY(y, parents25()) - xFromY(scaled, parents25())).abs().max().item<float>(), 1e-2);
}

TEST(Losses, ReconstructionOfTheTruthIsZero) {
  auto y = torch::randn({2, 10, 25, 15});
  y.index_put_({torch::indexing::Slice(), torch::indexing::Slice(), 0}, 0);
  auto loss = reconstructionLoss(y.index({torch::indexing::Slice(), torch::indexing::Slice(), torch::indexing::Slice(1, 25)}), y,
                                 parents25(), 60);
  EXPECT_LT(loss.item<float>(), 1e-6);
}

TEST(Losses, MomentsLossComparesPostureAndLivelinessWhateverThePhase) {
  torch::manual_seed(2);
  auto y = torch::randn({3, 16, 24, 15});
  EXPECT_NEAR(momentsLoss(y, y).item<float>(), 0.f, 1e-5f);
  // The same frames in another order: the same moments.
  auto shuffled = y.index({torch::indexing::Slice(), torch::randperm(16)});
  EXPECT_NEAR(momentsLoss(shuffled, y).item<float>(), 0.f, 1e-5f);
  // Half as lively about the same posture: the deviations' gap, nothing from the means.
  auto mean = y.mean(1, true);
  auto calm = mean + 0.5 * (y - mean);
  const float sd = torch::sqrt(y.var(1, false) + 1e-6).mean().item<float>();
  EXPECT_NEAR(momentsLoss(calm, y).item<float>(), 0.5f * sd, 0.01f * sd);
  // Shifted posture: the shift.
  EXPECT_NEAR(momentsLoss(y + 0.25, y).item<float>(), 0.25f, 1e-4f);
  // A still prediction keeps a finite gradient.
  auto still = torch::zeros({1, 4, 2, 3}, torch::requires_grad());
  momentsLoss(still, torch::randn({1, 4, 2, 3})).backward();
  EXPECT_TRUE(torch::isfinite(still.grad()).all().item<bool>());
  EXPECT_THROW(momentsLoss(y, y.index({torch::indexing::Slice(), torch::indexing::Slice(0, 8)})), Error);
}

TEST(Losses, NceRanksThePositiveFirst) {
  auto q = torch::randn({40, 16});
  q = q / q.norm(2, 1, true);
  auto good = patchNceLoss(q, q, 0.07, NceNegatives::Minibatch, 10).item<float>();
  auto bad = patchNceLoss(q, q.roll(1, 0), 0.07, NceNegatives::Minibatch, 10).item<float>();
  EXPECT_LT(good, bad);
  // Keys are detached: the gradient reaches the query only.
  auto qq = q.clone().requires_grad_(true), kk = q.clone().requires_grad_(true);
  patchNceLoss(qq, kk, 0.07, NceNegatives::SameMotion, 10).backward();
  EXPECT_TRUE(qq.grad().defined());
  EXPECT_FALSE(kk.grad().defined());
}

TEST(Parity, LossesReproduceTheReference) {
  test::ParityData d;
  if (!test::loadParity(d)) GTEST_SKIP() << "../shared/reference/parity not found: parity test skipped";
  using torch::indexing::Slice;
  const auto& ygt = d.at("in.recon_Ygt");
  const auto& ytil = d.at("in.recon_Ytil");
  auto y25 = torch::cat({ygt.index({Slice(), Slice(), Slice(0, 1)}), ytil}, 2);
  test::expectTensorsClose(xFromY(y25, parents25()), d.at("out.convert_YtilToX"), "Y -> X conversion");
  auto loss = reconstructionLoss(ytil, ygt, parents25(), 60);
  const double ref = d.at("out.recon_loss").item<double>();
  EXPECT_NEAR(loss.item<double>(), ref, 1e-4 * std::max(1.0, std::abs(ref))) << "reconstruction loss";

  Projector prj(int(d.config.at("C")), int(d.config.at("projector_hidden")), int(d.config.at("prj_dim")));
  auto params = prj->named_parameters();
  torch::NoGradGuard ng;
  int loaded = 0;
  for (const auto& [name, t] : d.tensors) {
    if (name.rfind("projector.", 0) != 0) continue;
    auto* p = params.find(nn::referenceToMochaName(name));
    ASSERT_NE(p, nullptr) << name;
    p->copy_(t);
    ++loaded;
  }
  EXPECT_EQ(loaded, 4);
  const auto& ctx = d.at("out.context_src");
  const auto& ids = d.at("in.nce_patch_ids");
  auto fq = prj->forward(ctx, ids), fk = prj->forward(ctx.flip({0}), ids);
  test::expectTensorsClose(fq, d.at("out.nce_feat_q"), "projector (query)");
  test::expectTensorsClose(fk, d.at("out.nce_feat_k"), "projector (key)");
  auto nce = patchNceLoss(fq, fk, 0.07, NceNegatives::Minibatch, 90);
  EXPECT_NEAR(nce.item<double>(), d.at("out.nce_loss").item<double>(), 1e-4) << "patch NCE loss";
}

}  // namespace
}  // namespace mocha::train
