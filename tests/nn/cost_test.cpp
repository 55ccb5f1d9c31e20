#include "mocha/nn/cost.h"

#include <gtest/gtest.h>

namespace mocha::nn {
namespace {

TEST(Cost, ScalesWithTheLayersItCounts) {
  const GeneratorOptions paper = GeneratorOptions::preset("paper"), cpu = GeneratorOptions::preset("cpu");
  const FrameCost p = runtimeFrameCost(paper, 24), c = runtimeFrameCost(cpu, 24);
  EXPECT_EQ(p.total(), p.embedding + p.encoder + p.context + p.decoder + p.head);
  // The reference's context mapping has no weights; the paper's MLP adds its products.
  EXPECT_EQ(p.context, 0);
  GeneratorOptions mlp = paper;
  mlp.context = ContextMapping::MlpInstanceNorm;
  EXPECT_GT(runtimeFrameCost(mlp, 24).context, 0);
  // Halving every width (the cpu preset) quarters the encoder's dense products and halves its
  // attention scores (linear in the width): between 2x and 4x less in all.
  EXPECT_GT(p.encoder, 2 * c.encoder);
  EXPECT_LT(p.encoder, 4 * c.encoder);
  // Twice the layers, twice the encoder; more joints cost more at both ends only.
  GeneratorOptions deep = paper;
  deep.depth = 4;
  EXPECT_EQ(runtimeFrameCost(deep, 24).encoder, 2 * p.encoder);
  const FrameCost more = runtimeFrameCost(paper, 30);
  EXPECT_GT(more.embedding, p.embedding);
  EXPECT_GT(more.head, p.head);
  EXPECT_EQ(more.encoder, p.encoder);
  EXPECT_EQ(more.decoder, p.decoder);
  // AdaIN off drops its MLP from the decoder.
  GeneratorOptions plain = paper;
  plain.adain = false;
  EXPECT_LT(runtimeFrameCost(plain, 24).decoder, p.decoder);
}

TEST(Cost, NewestFrameReadsOnlyTheLastTokenTimes) {
  // 60 frames in 4-frame tokens: a 5-tap joint conv (padding 2) reads frames 57-59 of token 14
  // and its reflection, one token time; a 9-tap conv (padding 4) reaches into token 13.
  EXPECT_EQ(jointTokenTimes(60, 4, 2), 1);
  EXPECT_EQ(jointTokenTimes(60, 4, 4), 2);
  EXPECT_EQ(jointTokenTimes(60, 2, 4), 3);
  const GeneratorOptions o = GeneratorOptions::preset("cpu");
  const FrameCost written = runtimeFrameCost(o, 24), tracked = computedFrameCost(o, 24), newest = computedFrameCost(o, 24, false);
  EXPECT_LT(newest.total(), tracked.total());
  EXPECT_LT(tracked.total(), written.total());
  EXPECT_EQ(newest.encoder, written.encoder);
}

}  // namespace
}  // namespace mocha::nn
