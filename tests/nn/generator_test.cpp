#include "mocha/nn/generator.h"

#include <gtest/gtest.h>

#include <cstdio>

#include "mocha/core/error.h"
#include "mocha/nn/cost.h"
#include "mocha/nn/packed.h"
#include "mocha/nn/reference_names.h"
#include "parity_data.h"
#include "test_util.h"

namespace mocha::nn {
namespace {

SkeletonMap mocha24() { return mapSkeleton(findProfile("mocha24"), test::mochaSkeleton(), "test"); }

TEST(Generator, PaperConfigurationHasTheReferenceParameterCount) {
  Generator g(GeneratorOptions::preset("paper"), mocha24());
  ParameterCounts c = countParameters(*g);
  // Reference spec 5.6.
  EXPECT_EQ(c.embedding, 707328);
  EXPECT_EQ(c.pos_emb, 23040);
  EXPECT_EQ(c.encoder, 1574912);
  EXPECT_EQ(c.decoder, 3411968);
  EXPECT_EQ(c.head, 399311);
  EXPECT_EQ(c.context, 0);
  EXPECT_EQ(c.total(), 6116559);
  // The paper's context mapping adds two C x C layers; the ablation drops AdaIN.
  GeneratorOptions o = GeneratorOptions::preset("paper");
  o.context = ContextMapping::MlpInstanceNorm;
  EXPECT_EQ(countParameters(*Generator(o, mocha24())).context, 2 * (256 * 256 + 256));
  o = GeneratorOptions::preset("paper");
  o.adain = false;
  EXPECT_EQ(countParameters(*Generator(o, mocha24())).decoder, 3411968 - 2 * (256 * 512 + 512 + 512 * 512 + 512));
}

TEST(Generator, ShapesThroughTheNetwork) {
  GeneratorOptions o = GeneratorOptions::preset("cpu");
  Generator g(o, mocha24());
  g->eval();
  torch::NoGradGuard ng;
  auto x = torch::randn({2, 60, 24, 15});
  auto z = g->encode(x);
  EXPECT_EQ(z.sizes(), (std::vector<int64_t>{2, 90, o.channels}));
  auto y = g->head(g->decode(z, z));
  EXPECT_EQ(y.sizes(), (std::vector<int64_t>{2, 60, 24, 15}));
  EXPECT_TRUE(torch::isfinite(y).all().item<bool>());
}

// Loads the reference weights into a generator built at the parity width.
Generator parityGenerator(const test::ParityData& d) {
  GeneratorOptions o;
  o.channels = d.config.at("C");
  o.encoder_dim_head = d.config.at("encoder_dim_head");
  o.decoder_dim_head = d.config.at("decoder_dim_head");
  o.mlp_dim = d.config.at("mlp_dim");
  o.heads = d.config.at("heads");
  o.depth = d.config.at("depth");
  Generator g(o, mocha24());
  auto params = g->named_parameters(true);
  auto buffers = g->named_buffers(true);
  torch::NoGradGuard ng;
  int loaded = 0;
  for (const auto& [name, t] : d.tensors) {
    if (name.rfind("generator.", 0) != 0) continue;
    const std::string ours = referenceToMochaName(name);
    EXPECT_FALSE(ours.empty()) << "no counterpart for " << name;
    if (auto* p = params.find(ours)) {
      EXPECT_EQ(p->sizes(), t.sizes()) << name;
      p->copy_(t);
      ++loaded;
    } else if (auto* b = buffers.find(ours)) {
      // Graph and pooling buffers are built from the profile: they must equal the reference's.
      EXPECT_TRUE(torch::allclose(*b, t, 1e-6, 1e-7)) << name;
    } else {
      ADD_FAILURE() << name << " -> " << ours << " not in our generator";
    }
  }
  EXPECT_EQ(loaded, int(params.size()));
  g->eval();
  return g;
}

// The embedding's and the head's equivalent orders (pool before the temporal conv, fused with the
// patch average, in eval mode; the head's graph conv per token) against the layers in their
// written order, in value and in the weights' gradients, and frozen for inference.
TEST(Generator, EmbeddingAndHeadEqualTheirDirectFormulation) {
  for (const char* preset : {"cpu", "paper"}) {
    GeneratorOptions o = GeneratorOptions::preset(preset);
    Generator g(o, mocha24());
    g->eval();  // no dropout in these parts; eval mode takes the embedding's fused path
    auto x = torch::randn({2, 60, 24, 15});
    auto z = torch::randn({2, o.tokens(), o.channels});
    auto grads = [&](const torch::Tensor& loss) {
      g->zero_grad();
      loss.backward();
      return std::vector<torch::Tensor>{g->embedding->joint_block->tcn->weight.grad().clone(),
                                        g->embedding->joint_block->tcn->bias.grad().clone(),
                                        g->output_head->joint_block->gcn->conv->weight.grad().clone()};
    };
    auto w = torch::randn({2, 90, o.channels}), v = torch::randn({2, 60, 24, 15});
    auto fast = g->embedding->forward(x), direct = g->embedding->forwardDirect(x);
    EXPECT_LT((fast - direct).abs().max().item<float>(), 1e-4f) << preset << " embedding";
    auto head_fast = g->output_head->forward(z), head_direct = g->output_head->forwardDirect(z);
    EXPECT_LT((head_fast - head_direct).abs().max().item<float>(), 1e-4f) << preset << " head";
    auto ga = grads((fast * w).sum() + (head_fast * v).sum());
    auto gb = grads((g->embedding->forwardDirect(x) * w).sum() + (g->output_head->forwardDirect(z) * v).sum());
    for (size_t i = 0; i < ga.size(); ++i)
      EXPECT_LT((ga[i] - gb[i]).abs().max().item<float>(), 1e-3f * (1 + gb[i].abs().max().item<float>())) << preset << " gradient " << i;
    g->freeze();
    torch::NoGradGuard ng;
    EXPECT_LT((g->embedding->forward(x) - direct).abs().max().item<float>(), 1e-4f) << preset << " frozen embedding";
    g->train();  // drops the frozen kernel: a weight change is seen again
    g->embedding->joint_block->tcn->weight.mul_(2);
    g->eval();
    EXPECT_LT((g->embedding->forward(x) - g->embedding->forwardDirect(x)).abs().max().item<float>(), 1e-4f) << preset;
  }
}

// The runtime's output: the newest frame (from the last tokens of the last decoder layer when no
// joint is tracked) and a tracked joint over the window equal the full head's, for the shipped
// kernels and for ones whose receptive field spans several token times.
TEST(Generator, NewestFrameEqualsTheFullHead) {
  struct Case { int patch, joint_kernel, body_kernel; bool adain; ContextMapping context; };
  for (Case c : {Case{4, 5, 3, true, ContextMapping::InstanceNorm}, Case{2, 9, 5, false, ContextMapping::MlpInstanceNorm},
                 Case{4, 11, 7, true, ContextMapping::InstanceNorm}}) {
    GeneratorOptions o = GeneratorOptions::preset("cpu");
    o.temporal_patch = c.patch;
    o.joint_kernel = c.joint_kernel;
    o.body_kernel = c.body_kernel;
    o.adain = c.adain;
    o.context = c.context;
    Generator g(o, mocha24());
    g->freeze();
    torch::NoGradGuard ng;
    auto zs = torch::randn({2, o.tokens(), o.channels}), zc = torch::randn({2, o.tokens(), o.channels});
    auto full = g->head(g->decode(zs, zc));
    const std::string what = "patch " + std::to_string(c.patch) + " kernels " + std::to_string(c.joint_kernel) + ", " + std::to_string(c.body_kernel);
    EXPECT_EQ(g->output_head->packedUsable(zs), packedProductsAvailable());
    for (int track : {-1, 0, 5}) {
      HeadOutput got = g->newestFrame(zs, zc, track);
      ASSERT_EQ(got.newest.sizes(), full.select(1, o.window - 1).sizes());
      EXPECT_LT((got.newest - full.select(1, o.window - 1)).abs().max().item<float>(), 1e-4f) << what << " track " << track;
      EXPECT_EQ(got.track.defined(), track >= 0);
      if (track >= 0) {
        EXPECT_LT((got.track - full.select(2, track)).abs().max().item<float>(), 1e-4f) << what << " track " << track;
      }
    }
    EXPECT_LT(g->output_head->newestFrameTokenTimes(), o.window / o.temporal_patch);
    // The cost model counts less than the full window, least without a track, but not nothing.
    const FrameCost written = runtimeFrameCost(o, 24), tracked = computedFrameCost(o, 24), newest = computedFrameCost(o, 24, false);
    EXPECT_LT(tracked.total(), written.total());
    EXPECT_LT(newest.decoder, tracked.decoder);
    EXPECT_LT(newest.head, tracked.head);
    EXPECT_GT(newest.head, 0);
    EXPECT_EQ(tracked.encoder, written.encoder);
  }
}

// freeze()'s packed dense products (oneDNN where built) give libtorch's values: encoder,
// decoder (both context mappings) and the newest frame, float32 exact up to summation order;
// bfloat16 products within their rounding.
TEST(Generator, PackedProductsEqualLibtorchs) {
  for (ContextMapping context : {ContextMapping::InstanceNorm, ContextMapping::MlpInstanceNorm}) {
    GeneratorOptions o = GeneratorOptions::preset("cpu");
    o.context = context;
    Generator g(o, mocha24());
    torch::NoGradGuard ng;
    auto x = torch::randn({1, o.window, 24, 15}), zc = torch::randn({1, o.tokens(), o.channels});
    g->freeze(Products::Libtorch);
    const auto z = g->encode(x), d = g->decode(z, zc);
    const auto newest = g->newestFrame(z, zc).newest;
    EXPECT_FALSE(g->embedding->packedUsable(x));
    g->freeze(Products::Packed);
    EXPECT_EQ(g->embedding->packedUsable(x), packedProductsAvailable());
    const std::string what = contextMappingName(context);
    EXPECT_LT((g->encode(x) - z).abs().max().item<float>(), 1e-4f) << what;
    EXPECT_LT((g->decode(z, zc) - d).abs().max().item<float>(), 1e-4f) << what;
    EXPECT_LT((g->newestFrame(z, zc).newest - newest).abs().max().item<float>(), 1e-4f) << what;
    if (bfloat16Capability().support == BFloat16Support::None) {
      std::printf("note: no bfloat16 products on this CPU (oneDNN: %s): their check was skipped\n", bfloat16Capability().isa.c_str());
      continue;
    }
    g->freeze(Products::PackedBFloat16);
    const float err = (g->decode(z, zc) - d).abs().max().item<float>() / d.abs().max().item<float>();
    EXPECT_LT(err, 5e-2f) << what;
    const float err_enc = (g->encode(x) - z).abs().max().item<float>() / z.abs().max().item<float>();
    EXPECT_LT(err_enc, 5e-2f) << what;
  }
}

TEST(Parity, GeneratorReproducesTheReference) {
  test::ParityData d;
  if (!test::loadParity(d)) GTEST_SKIP() << "../shared/reference/parity not found: parity test skipped";
  Generator g = parityGenerator(d);
  torch::NoGradGuard ng;
  const auto& xs = d.at("in.X_src");
  const auto& xc = d.at("in.X_cha");
  test::expectTensorsClose(g->embedding->forward(xs), d.at("out.embed_src"), "body-patch embedding");
  auto z_src = g->encode(xs), z_cha = g->encode(xc);
  test::expectTensorsClose(z_src, d.at("out.z_src"), "encoder (source)");
  test::expectTensorsClose(z_cha, d.at("out.z_cha"), "encoder (character)");
  test::expectTensorsClose(g->context(z_src), d.at("out.context_src"), "context mapping (code variant)");
  // Decoder and head from the reference's own encodings, so each stage is checked on its own.
  auto z_tra = g->decode(d.at("out.z_src"), d.at("out.z_cha"));
  test::expectTensorsClose(z_tra, d.at("out.z_translated"), "characterizer decoder");
  test::expectTensorsClose(g->head(d.at("out.z_translated")), d.at("out.Ytil"), "output head");
  test::expectTensorsClose(g->forward(xs, xc), d.at("out.G_src_cha"), "whole generator");
  // The inference path: frozen constants, the newest frame only.
  g->freeze();
  test::expectTensorsClose(g->embedding->forward(xs), d.at("out.embed_src"), "body-patch embedding (frozen)");
  test::expectTensorsClose(g->encode(xs), d.at("out.z_src"), "encoder (frozen)");
  test::expectTensorsClose(g->decode(d.at("out.z_src"), d.at("out.z_cha")), d.at("out.z_translated"), "characterizer decoder (frozen)");
  const int64_t T = d.at("out.Ytil").size(1);
  const HeadOutput newest = g->newestFrame(d.at("out.z_src"), d.at("out.z_cha"), 0);
  test::expectTensorsClose(newest.newest, d.at("out.Ytil").select(1, T - 1), "newest output frame");
  test::expectTensorsClose(newest.track, d.at("out.Ytil").select(2, 0), "hips over the window");
}

TEST(ReferenceNames, MapEveryGeneratorAndProjectorKey) {
  EXPECT_EQ(referenceToMochaName("generator.mot_embedding.2.blk.tcn.weight"), "embedding.joint_block.tcn.weight");
  EXPECT_EQ(referenceToMochaName("generator.decoder.layers.1.0.style.4.bias"), "decoder.1.adain.fc2.bias");
  EXPECT_EQ(referenceToMochaName("generator.encoder.layers.0.1.to_q.1.weight"), "encoder.0.attn.to_q.weight");
  EXPECT_EQ(referenceToMochaName("generator.to_mot.6.weight"), "output_head.output.weight");
  EXPECT_EQ(referenceToMochaName("projector.mlp.2.bias"), "fc2.bias");
  EXPECT_EQ(referenceToMochaName("generator.nonsense"), "");
}

}  // namespace
}  // namespace mocha::nn
