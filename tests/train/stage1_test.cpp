#include "mocha/train/stage1.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <functional>
#include <fstream>
#include <set>

#include "mocha/core/error.h"
#include "mocha/nn/generator.h"
#include "model_fixtures.h"
#include "test_util.h"

namespace mocha::train {
namespace {

struct Toy {
  DatasetCache cache;
  Stage1Options opt;
};

Toy makeToy() {
  test::ToySetup s = test::makeToySetup();
  return {std::move(s.cache), s.stage1};
}

TrainerOptions trainerOptions(const std::string& dir, int64_t steps) { return test::toyTrainerOptions(dir, steps); }


TEST(Stage1, SamplingPairsDifferentCharacters) {
  Toy t = makeToy();
  Stage1Data data(t.cache, t.opt);
  EXPECT_GT(data.train().size(), 20u);
  EXPECT_FALSE(data.validation().empty());
  std::mt19937_64 rng(3);
  std::vector<WindowRef> src, cha;
  for (int i = 0; i < 20; ++i) {
    data.samplePairs(rng, 4, src, cha);
    for (int b = 0; b < 4; ++b)
      EXPECT_NE(t.cache.entries[src[b].entry].character, t.cache.entries[cha[b].entry].character);
  }
  torch::Tensor x, y;
  data.batch(src, x, y);
  EXPECT_EQ(x.sizes(), (std::vector<int64_t>{4, 16, 24, 15}));
  EXPECT_EQ(y.sizes(), (std::vector<int64_t>{4, 16, 25, 15}));
  EXPECT_EQ(y[0][0][0][3].item<float>(), 1.f);  // root bone: identity rotation
}

TEST(Stage1, SameContentPairsShareTheSourcesAction) {
  Toy t = makeToy();
  t.opt.sampling = PairSampling::SameContent;
  Stage1Data data(t.cache, t.opt);
  std::mt19937_64 rng(4);
  std::vector<WindowRef> src, cha;
  std::set<std::string> characters;
  for (int i = 0; i < 20; ++i) {
    data.samplePairs(rng, 4, src, cha);
    for (int b = 0; b < 4; ++b) {
      const CacheEntry &s = t.cache.entries[src[b].entry], &c = t.cache.entries[cha[b].entry];
      EXPECT_NE(s.character, c.character);
      EXPECT_EQ(s.clip.content, c.clip.content);
      characters.insert(c.character);
    }
  }
  EXPECT_EQ(characters.size(), 3u);  // every character serves
}

TEST(Stage1, StyleTargetsAreTheCharactersWindowsOfTheSourcesContent) {
  Toy t = makeToy();
  Stage1Data data(t.cache, t.opt);  // pairs of different characters, any content
  std::mt19937_64 rng(6);
  std::vector<WindowRef> src, cha, style;
  int other_content = 0;
  for (int i = 0; i < 20; ++i) {
    data.samplePairs(rng, 4, src, cha);
    data.sampleStyleTargets(rng, src, cha, style);
    ASSERT_EQ(style.size(), src.size());
    for (int b = 0; b < 4; ++b) {
      ASSERT_GE(style[b].entry, 0);  // every toy character has both contents
      const CacheEntry &s = t.cache.entries[src[b].entry], &c = t.cache.entries[cha[b].entry], &r = t.cache.entries[style[b].entry];
      EXPECT_EQ(r.character, c.character);
      EXPECT_EQ(r.clip.content, s.clip.content);
      EXPECT_EQ(r.clip.split, Split::Train);
      other_content += c.clip.content != s.clip.content;
    }
  }
  EXPECT_GT(other_content, 0);  // the character input itself often shows another content
}

// A fine-tune of the decoder: from a stage-1 model, the encoder frozen, with the style loss.
TEST(Stage1, AFrozenEncoderStartsFromItsModelAndStaysThere) {
  torch::set_num_threads(1);
  Toy t = makeToy();
  const ModelBundle init = readModelBundle(test::toyStage1Bundle());
  t.opt.freeze_encoder = true;
  t.opt.lambda_style = 1.0;
  t.opt.style_target = StyleTarget::SourceContent;
  Stage1Data data(t.cache, t.opt);
  Stage1Task task(data, t.opt);
  task.initFrom(init, "toy.mocha");
  nn::Generator before = nn::loadGenerator(init, "toy");
  auto expectSame = [](torch::nn::Module& a, torch::nn::Module& b, bool same, const char* what) {
    const auto pb = b.named_parameters();
    bool all_equal = true;
    for (const auto& p : a.named_parameters()) all_equal = all_equal && torch::equal(p.value(), pb[p.key()]);
    EXPECT_EQ(all_equal, same) << what;
  };
  expectSame(*task.generator(), *before, true, "the initial weights are the model's");
  EXPECT_EQ(task.parameters().size(), task.generator()->decoder->parameters().size() +
                                          task.generator()->output_head->parameters().size() + 4 /* projector */);
  TrainerOptions o = trainerOptions(test::tempDir("s1-frozen"), 3);
  o.lr = 3e-3;
  TrainResult r = Trainer(o).run(task);
  EXPECT_EQ(r.steps_done, 3);
  const auto rows = test::csvRows(o.out_dir + "/losses.csv");
  ASSERT_FALSE(rows.empty());
  EXPECT_NE(rows[0].find("style"), std::string::npos) << rows[0];
  for (auto* g : {&task.generator(), &task.ema()}) {
    expectSame(*(*g)->embedding, *before->embedding, true, "embedding");
    expectSame(*(*g)->encoder, *before->encoder, true, "encoder");
    expectSame(*(*g)->context_map, *before->context_map, true, "context mapping");
    EXPECT_TRUE(torch::equal((*g)->pos_emb, before->pos_emb));
    expectSame(*(*g)->decoder, *before->decoder, false, "decoder");
  }
  // Another configuration's model is refused by name.
  Toy wide = makeToy();
  wide.opt.generator.channels = 32;
  Stage1Data wide_data(wide.cache, wide.opt);
  Stage1Task wide_task(wide_data, wide.opt);
  try {
    wide_task.initFrom(init, "toy.mocha");
    ADD_FAILURE() << "a model of another configuration was taken";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("toy.mocha: its generator's configuration differs"), std::string::npos) << e.what();
  }
}

TEST(Stage1, ResumeContinuesExactlyWhereItStopped) {
  torch::set_num_threads(1);
  Toy t = makeToy();
  Stage1Data data(t.cache, t.opt);
  const std::string a = test::tempDir("s1a"), b = test::tempDir("s1b");
  {
    torch::manual_seed(5);
    Stage1Task task(data, t.opt);
    TrainerOptions o = trainerOptions(a, 6);
    o.lr = 3e-3;
    std::vector<int64_t> validated;
    o.on_validated = [&](int64_t step, double hours) {
      validated.push_back(step);
      EXPECT_GT(hours, 0.0);
    };
    TrainResult r = Trainer(o).run(task);
    EXPECT_EQ(r.steps_done, 6);
    EXPECT_EQ(validated, std::vector<int64_t>{6});
    EXPECT_TRUE(r.last_validation.count("identity_mpjpe_cm"));
  }
  {
    torch::manual_seed(5);
    Stage1Task task(data, t.opt);
    TrainerOptions o = trainerOptions(b, 6);
    o.lr = 3e-3;
    o.stop_after = 3;
    EXPECT_EQ(Trainer(o).run(task).steps_done, 3);
  }
  {
    torch::manual_seed(99);  // the checkpoint must restore everything, whatever the fresh state
    Stage1Task task(data, t.opt);
    TrainerOptions o = trainerOptions(b, 6);
    o.lr = 3e-3;
    o.resume = true;
    EXPECT_EQ(Trainer(o).run(task).steps_done, 6);
  }
  const auto ra = test::csvRows(a + "/losses.csv"), rb = test::csvRows(b + "/losses.csv");
  ASSERT_EQ(ra.size(), 7u);
  ASSERT_EQ(rb.size(), 7u);
  test::expectCsvRowsNear(ra, rb);
  EXPECT_TRUE(std::filesystem::exists(a + "/losses.svg"));
  // validation.csv: the step, then the hours trained over both runs, then the figures.
  const auto va = test::csvRows(b + "/validation.csv");
  ASSERT_EQ(va.size(), 2u);
  EXPECT_EQ(va[0].rfind("step,hours,", 0), 0u) << va[0];
  EXPECT_EQ(va[1].rfind("6,", 0), 0u) << va[1];
  EXPECT_GT(std::atof(va[1].c_str() + 2), 0.0) << va[1];
}

TEST(Stage1, AResumedRunKeepsItsValidationColumns) {
  torch::set_num_threads(1);
  Toy t = makeToy();
  Stage1Data data(t.cache, t.opt);
  const std::string dir = test::tempDir("s1cols");
  {
    Stage1Task task(data, t.opt);
    TrainerOptions o = trainerOptions(dir, 4);
    o.validate_every = 2;
    o.stop_after = 2;
    Trainer(o).run(task);
  }
  // As a file written by a build that computed fewer figures: the first two columns only.
  std::ofstream(dir + "/validation.csv") << "step,hours,cycle_mpjpe_cm\n2,0.001,3.5\n";
  {
    Stage1Task task(data, t.opt);
    TrainerOptions o = trainerOptions(dir, 4);
    o.validate_every = 2;
    o.resume = true;
    Trainer(o).run(task);
  }
  const auto rows = test::csvRows(dir + "/validation.csv");
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(rows[0], "step,hours,cycle_mpjpe_cm");
  EXPECT_EQ(std::count(rows[2].begin(), rows[2].end(), ','), 2) << rows[2];
  EXPECT_EQ(rows[2].rfind("4,", 0), 0u) << rows[2];
}

TEST(Trainer, EmaWarmsUpToItsDecay) {
  TrainerOptions o;
  o.ema_decay = 0.999;
  EXPECT_DOUBLE_EQ(emaDecay(o, 0), 0.999);  // the reference: constant
  o.ema_warmup = true;
  EXPECT_DOUBLE_EQ(emaDecay(o, 0), 0.1);
  EXPECT_DOUBLE_EQ(emaDecay(o, 90), 0.91);
  EXPECT_DOUBLE_EQ(emaDecay(o, 100000), 0.999);
}

TEST(Trainer, LearningRateWarmsUpThenFollowsItsSchedule) {
  TrainerOptions o;
  o.lr = 1e-3;
  o.steps = 100;
  o.lr_drop_at = 0.8;
  o.lr_gamma = 0.1;
  EXPECT_DOUBLE_EQ(learningRate(o, 0), 1e-3);  // no warm-up: the reference
  EXPECT_DOUBLE_EQ(learningRate(o, 80), 1e-4);
  o.lr_warmup = 10;
  EXPECT_DOUBLE_EQ(learningRate(o, 0), 1e-4);
  EXPECT_DOUBLE_EQ(learningRate(o, 4), 5e-4);
  EXPECT_DOUBLE_EQ(learningRate(o, 9), 1e-3);
  EXPECT_DOUBLE_EQ(learningRate(o, 50), 1e-3);
  EXPECT_DOUBLE_EQ(learningRate(o, 99), 1e-4);
  o.lr_decay_every = 20;
  o.lr_decay_gamma = 0.5;
  EXPECT_DOUBLE_EQ(learningRate(o, 45), 2.5e-4);
}

// Resuming from `dir` with `options` must fail with a message containing `needle`.
void expectResumeFails(const Stage1Data& data, const Stage1Options& options, const std::string& dir, const std::string& needle) {
  Stage1Task task(data, options);
  TrainerOptions o = trainerOptions(dir, 2);
  o.resume = true;
  try {
    Trainer(o).run(task);
    ADD_FAILURE() << "resume accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
  }
}

TEST(Stage1, BadCheckpointsAreRejected) {
  Toy t = makeToy();
  Stage1Data data(t.cache, t.opt);
  const std::string dir = test::tempDir("s1c");
  {
    Stage1Task task(data, t.opt);
    Trainer(trainerOptions(dir, 1)).run(task);
  }
  // Another configuration: tensors of other shapes.
  Stage1Options wider = t.opt;
  wider.generator.channels = 32;
  expectResumeFails(data, wider, dir, "another shape");
  // A truncated file.
  std::string bytes;
  {
    std::ifstream in(dir + "/checkpoint.mck", std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  std::ofstream(dir + "/checkpoint.mck", std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  expectResumeFails(data, t.opt, dir, "checkpoint.mck: truncated");
}

// --checkpoint-minutes: a checkpoint as soon as the minutes have passed, whatever the step count
// (here a minute's billionth: after every step), and none before the steps call for it without.
TEST(Trainer, ACheckpointIsWrittenWhenItsMinutesHavePassed) {
  Toy t = makeToy();
  Stage1Data data(t.cache, t.opt);
  for (const double minutes : {0.0, 1e-9}) {
    const std::string dir = test::tempDir(minutes > 0 ? "s1m" : "s1n");
    Stage1Task task(data, t.opt);
    TrainerOptions o = trainerOptions(dir, 4);
    o.checkpoint_minutes = minutes;
    o.validate_every = 2;
    bool written_by_step_2 = false;
    o.on_validated = [&](int64_t step, double) {
      if (step == 2) written_by_step_2 = std::filesystem::exists(dir + "/checkpoint.mck");
    };
    Trainer(o).run(task);
    EXPECT_EQ(written_by_step_2, minutes > 0) << "checkpoint minutes " << minutes;
    EXPECT_TRUE(std::filesystem::exists(dir + "/checkpoint.mck"));  // the last step's, always
  }
}

// --stop-after-minutes: the run stops after the step in which its minutes ran out, with a
// checkpoint that --resume continues to the end.
TEST(Trainer, ARunOutOfMinutesStopsWithACheckpoint) {
  Toy t = makeToy();
  Stage1Data data(t.cache, t.opt);
  const std::string dir = test::tempDir("s1t");
  {
    Stage1Task task(data, t.opt);
    TrainerOptions o = trainerOptions(dir, 4);
    o.stop_after_minutes = 1e-9;
    const TrainResult r = Trainer(o).run(task);
    EXPECT_EQ(r.steps_done, 1);
    EXPECT_TRUE(r.interrupted);
    EXPECT_TRUE(r.out_of_time);
  }
  Stage1Task task(data, t.opt);
  TrainerOptions o = trainerOptions(dir, 4);
  o.resume = true;
  const TrainResult r = Trainer(o).run(task);
  EXPECT_EQ(r.steps_done, 4);
  EXPECT_FALSE(r.interrupted);
  EXPECT_EQ(test::csvRows(dir + "/losses.csv").size(), 5u);  // header and one row a step
}

// A diverging run (a learning rate far too high) stops at the first non-finite weights or loss with
// the step in the message, and no checkpoint holds them.
TEST(Stage1, ANonFiniteLossStopsTrainingBeforeTheCheckpoint) {
  Toy t = makeToy();
  Stage1Data data(t.cache, t.opt);
  const std::string dir = test::tempDir("s1nan");
  Stage1Task task(data, t.opt);
  TrainerOptions o = trainerOptions(dir, 20);
  o.lr = 1e30;
  o.checkpoint_every = 1;
  try {
    Trainer(o).run(task);
    ADD_FAILURE() << "a learning rate of 1e30 trained 20 steps without a non-finite loss";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_TRUE(m.find("weights not finite after step") != std::string::npos || m.find("the loss is not finite at step") != std::string::npos ||
                m.find("the gradient is not finite at 5 steps in a row") != std::string::npos)
        << m;
  }
  // The checkpoint left behind (after step 1 here) loads, and its weights are finite.
  ASSERT_TRUE(std::filesystem::exists(dir + "/checkpoint.mck"));
  Stage1Task again(data, t.opt);
  TrainerOptions r = trainerOptions(dir, 1);
  r.resume = true;
  EXPECT_EQ(Trainer(r).run(again).steps_done, 1);
  for (const auto& p : again.model().parameters()) EXPECT_TRUE(torch::isfinite(p).all().item<bool>());
}

// Stage 1 whose loss, at the chosen steps, gains a term that is 0 but whose gradient is NaN (a
// square root at zero): a finite loss with a gradient that is not.
class PoisonedTask : public TrainingTask {
 public:
  PoisonedTask(Stage1Task& inner, std::function<bool(int64_t)> poisoned) : inner_(inner), poisoned_(std::move(poisoned)) {}
  std::string name() const override { return inner_.name(); }
  std::vector<torch::Tensor> parameters() override { return inner_.parameters(); }
  std::vector<torch::Tensor> clippedParameters() override { return inner_.clippedParameters(); }
  torch::nn::Module& model() override { return inner_.model(); }
  torch::nn::Module& emaModel() override { return inner_.emaModel(); }
  std::vector<std::pair<std::string, torch::nn::Module*>> extraModules() override { return inner_.extraModules(); }
  void to(const torch::Device& d) override { inner_.to(d); }
  std::map<std::string, torch::Tensor> step(std::mt19937_64& rng, int64_t step) override {
    auto losses = inner_.step(rng, step);
    if (poisoned_(step)) {
      const torch::Tensor p = inner_.parameters()[0];
      losses["total"] = losses["total"] + torch::sqrt((p - p.detach()).pow(2).sum());
    }
    return losses;
  }
  std::map<std::string, double> validate() override { return inner_.validate(); }

 private:
  Stage1Task& inner_;
  std::function<bool(int64_t)> poisoned_;
};

TEST(Trainer, AStepWhoseGradientIsNotFiniteIsSkipped) {
  Toy t = makeToy();
  Stage1Data data(t.cache, t.opt);
  {
    Stage1Task inner(data, t.opt);
    PoisonedTask task(inner, [](int64_t s) { return s == 3; });
    const TrainResult r = Trainer(trainerOptions(test::tempDir("s1skip"), 8)).run(task);
    EXPECT_EQ(r.steps_done, 8);
    EXPECT_EQ(r.skipped_steps, 1);
    for (const auto& p : inner.model().parameters()) EXPECT_TRUE(torch::isfinite(p).all().item<bool>());
  }
  // Without the check, that step would have put NaN into the weights.
  {
    Stage1Task inner(data, t.opt);
    PoisonedTask task(inner, [](int64_t s) { return s == 0; });
    std::mt19937_64 rng(1);
    auto losses = task.step(rng, 0);
    EXPECT_TRUE(std::isfinite(losses.at("total").item<double>()));
    losses.at("total").backward();
    EXPECT_FALSE(gradientsFinite(inner.parameters()));
  }
  // Every step from the third on: the run stops after five in a row, naming them.
  Stage1Task inner(data, t.opt);
  PoisonedTask task(inner, [](int64_t s) { return s >= 2; });
  try {
    Trainer(trainerOptions(test::tempDir("s1skip5"), 20)).run(task);
    ADD_FAILURE() << "trained through 18 steps with a gradient that is not finite";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("the gradient is not finite at 5 steps in a row (up to step 7)"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace mocha::train
