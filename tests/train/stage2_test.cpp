#include "mocha/train/stage2.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "mocha/core/error.h"
#include "model_fixtures.h"
#include "test_util.h"

namespace mocha::train {
namespace {

struct Fixture {
  test::ToySetup toy = test::makeToySetup();
  ModelBundle stage1 = readModelBundle(test::toyStage1Bundle());
  nn::Generator generator{nullptr};
  Fixture() { generator = nn::loadGenerator(stage1, "toy"); }
};

TEST(Stage2, FeatureSetsHoldSequencesOfConsecutiveWindows) {
  Fixture f;
  Stage2Options o = test::toyStage2Options("giant");
  Stage2Data d(f.toy.cache, f.stage1, f.generator, o);
  EXPECT_EQ(d.actions, (std::vector<std::string>{"run", "walk"}));
  ASSERT_GT(d.source.sequences(), 4u);
  ASSERT_GT(d.character.sequences(), 4u);
  EXPECT_GT(d.validation.sequences(), 0u);
  EXPECT_EQ(d.source.z.size(0), int64_t(d.source.sequences()) * o.rollout);
  EXPECT_EQ(d.source.z.sizes().slice(1).vec(), (std::vector<int64_t>{f.generator->options.tokens(), 16}));
  EXPECT_TRUE(torch::isfinite(d.norm.z_std).all().item<bool>());
  EXPECT_GT(d.norm.search_std.min().item<float>(), 0.f);
  // The giant's bones are 1.3 times the training skeleton's.
  const Skeleton& base = f.stage1.skeleton;
  for (int j = 1; j < base.size(); ++j)
    EXPECT_NEAR(length(d.character_skeleton.offsets[j]), 1.3 * length(base.offsets[j]), 1e-4) << base.names[j];
  // Temporal weight: 1 for the oldest tokens, 3 for the newest.
  EXPECT_FLOAT_EQ(d.norm.weight[0][0].item<float>(), 1.f);
  EXPECT_FLOAT_EQ(d.norm.weight[-1][0].item<float>(), 3.f);
}

TEST(Stage2, EncodedFeatureSetsAreReadBackFromTheFeatureCache) {
  Fixture f;
  Stage2Options o = test::toyStage2Options("giant");
  o.feature_cache_dir = test::tempDir("stage2-features");
  Stage2Data first(f.toy.cache, f.stage1, f.generator, o);
  std::vector<std::string> files;
  for (const auto& e : std::filesystem::directory_iterator(o.feature_cache_dir)) files.push_back(e.path().string());
  ASSERT_EQ(files.size(), 3u);  // source, character, validation
  // Read back, not encoded again: the same values even with the generator's weights zeroed.
  {
    torch::NoGradGuard ng;
    for (auto& p : f.generator->parameters()) p.zero_();
  }
  Stage2Data again(f.toy.cache, f.stage1, f.generator, o);
  EXPECT_TRUE(torch::equal(first.source.z, again.source.z));
  EXPECT_TRUE(torch::equal(first.character.z, again.character.z));
  EXPECT_TRUE(torch::equal(first.validation.z, again.validation.z));
  // Another character: its own file, the source sets reused.
  o.character = "proud";
  f.generator = nn::loadGenerator(f.stage1, "toy");
  Stage2Data proud(f.toy.cache, f.stage1, f.generator, o);
  EXPECT_TRUE(torch::equal(first.source.z, proud.source.z));
  EXPECT_EQ(std::distance(std::filesystem::directory_iterator(o.feature_cache_dir), std::filesystem::directory_iterator{}), 4);
  // A damaged file is refused with its name.
  for (const std::string& path : files) {
    std::fstream io(path, std::ios::in | std::ios::out | std::ios::binary);
    io.seekp(60);
    io.put('\x7f');
  }
  o.character = "giant";
  try {
    Stage2Data broken(f.toy.cache, f.stage1, f.generator, o);
    ADD_FAILURE() << "a damaged feature set was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("encoded-"), std::string::npos) << e.what();
  }
}

TEST(Stage2, UnknownCharacterAndMissingSourceStyleAreReported) {
  Fixture f;
  try {
    Stage2Data d(f.toy.cache, f.stage1, f.generator, test::toyStage2Options("zombie"));
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("no character 'zombie' (it has: giant, normal, proud)"), std::string::npos) << e.what();
  }
  Stage2Options o = test::toyStage2Options("proud");
  o.source_style = "neutral";
  EXPECT_THROW(Stage2Data(f.toy.cache, f.stage1, f.generator, o), Error);
}

TEST(Stage2, SchedulesFollowTheReference) {
  Fixture f;
  Stage2Options o = test::toyStage2Options("proud");
  Stage2Data d(f.toy.cache, f.stage1, f.generator, o);
  Stage2Task task(d, f.generator, o, 3 * 400);  // 400 iterations
  EXPECT_EQ(task.iterations(), 400);
  EXPECT_EQ(task.studentProbability(0), 0.0);     // teacher forcing for the first quarter
  EXPECT_EQ(task.studentProbability(99), 0.0);
  EXPECT_NEAR(task.studentProbability(150), 0.5, 1e-12);  // then a ramp over the next quarter
  EXPECT_EQ(task.studentProbability(200), 1.0);
  EXPECT_NEAR(task.klWeight(25), 0.5, 1e-12);     // KL warm-up over the first eighth
  EXPECT_EQ(task.klWeight(300), 1.0);
}

TEST(Stage2, ResumeInTheMiddleOfARolloutContinuesExactly) {
  torch::set_num_threads(1);
  Fixture f;
  Stage2Options o = test::toyStage2Options("proud");
  Stage2Data d(f.toy.cache, f.stage1, f.generator, o);
  const std::string a = test::tempDir("s2a"), b = test::tempDir("s2b");
  {
    torch::manual_seed(5);
    Stage2Task task(d, f.generator, o, 8);
    TrainerOptions t = test::toyTrainerOptions(a, 8);
    t.ema_decay = 0;
    TrainResult r = Trainer(t).run(task);
    EXPECT_TRUE(r.last_validation.count("rollout_l1"));
    EXPECT_TRUE(r.last_validation.count("nn_context_distance"));
  }
  {
    torch::manual_seed(5);
    Stage2Task task(d, f.generator, o, 8);
    TrainerOptions t = test::toyTrainerOptions(b, 8);
    t.ema_decay = 0;
    t.stop_after = 4;  // rollout 4 = 3 steps per iteration: stops inside the second iteration
    EXPECT_EQ(Trainer(t).run(task).steps_done, 4);
  }
  {
    torch::manual_seed(123);
    Stage2Task task(d, f.generator, o, 8);
    TrainerOptions t = test::toyTrainerOptions(b, 8);
    t.ema_decay = 0;
    t.resume = true;
    EXPECT_EQ(Trainer(t).run(task).steps_done, 8);
  }
  const auto ra = test::csvRows(a + "/losses.csv"), rb = test::csvRows(b + "/losses.csv");
  ASSERT_EQ(ra.size(), 9u);
  ASSERT_EQ(rb.size(), 9u);
  test::expectCsvRowsNear(ra, rb);
}

TEST(Stage2, ACheckpointResumesOnlyForItsOwnCharacter) {
  torch::set_num_threads(1);
  Fixture f;
  const std::string dir = test::tempDir("s2-other");
  {
    const Stage2Options o = test::toyStage2Options("proud");
    Stage2Data d(f.toy.cache, f.stage1, f.generator, o);
    Stage2Task task(d, f.generator, o, 8);
    TrainerOptions t = test::toyTrainerOptions(dir, 8);
    t.stop_after = 2;  // interrupted: a checkpoint, no finished marker
    ASSERT_EQ(Trainer(t).run(task).steps_done, 2);
  }
  const Stage2Options o = test::toyStage2Options("giant");  // the same matcher shapes
  Stage2Data d(f.toy.cache, f.stage1, f.generator, o);
  Stage2Task task(d, f.generator, o, 8);
  TrainerOptions t = test::toyTrainerOptions(dir, 8);
  t.resume = true;
  try {
    Trainer(t).run(task);
    FAIL() << "resumed another character's checkpoint";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("checkpoint of stage2, character 'proud', not of stage2, character 'giant'"), std::string::npos)
        << e.what();
  }
}

TEST(Stage2, CharactersAreAddedToABundleWithoutRetrainingStage1) {
  const ModelBundle b = readModelBundle(test::toyCharacterBundle());
  ASSERT_EQ(b.characters.size(), 2u);
  EXPECT_TRUE(b.characters.count("proud"));
  EXPECT_TRUE(b.characters.count("giant"));
  const ModelBundle s1 = readModelBundle(test::toyStage1Bundle());
  EXPECT_EQ(b.sections.at("generator"), s1.sections.at("generator"));
  auto c = nn::CharacterModel::fromBundle("giant", b.characters.at("giant"), b.sections.at("character/giant"), "toy");
  EXPECT_EQ(c.database_z.size(0), 16);
  EXPECT_EQ(c.database_action.size(0), 16);
  EXPECT_EQ(c.temporal_weight_max, 3.0);
  // A bundle of another stage-1 model refuses the character.
  ModelBundle other = s1;
  other.sections["generator"] += "x";
  const std::string path = test::tempDir("other") + "/other.mocha";
  writeModelBundle(path, other);
  EXPECT_THROW(addCharacterToBundle(path, s1, c), Error);
}

TEST(Stage2, AMatcherContinuesFromATrainedCharacter) {
  Fixture f;
  const ModelBundle b = readModelBundle(test::toyCharacterBundle());
  auto trained = nn::CharacterModel::fromBundle("giant", b.characters.at("giant"), b.sections.at("character/giant"), "toy");
  Stage2Options o = test::toyStage2Options("giant");
  Stage2Data d(f.toy.cache, f.stage1, f.generator, o);
  Stage2Task task(d, f.generator, o, 90);
  const std::string fresh = task.fingerprint();
  auto mine = task.model().named_parameters(), theirs = trained.ncm->named_parameters();
  bool differed = false;
  for (auto& kv : mine) differed = differed || !torch::equal(kv.value(), *theirs.find(kv.key()));
  ASSERT_TRUE(differed) << "a fresh matcher already has the trained weights";
  task.initFrom(trained, "toy (giant)");
  for (auto& kv : mine) EXPECT_TRUE(torch::equal(kv.value(), *theirs.find(kv.key()))) << kv.key();
  // A checkpoint of a fresh run does not resume one that started from a trained matcher.
  EXPECT_NE(task.fingerprint(), fresh);
  // A matcher of another configuration is refused, naming it.
  Stage2Options other = o;
  other.autoregressive = false;
  Stage2Task task2(d, f.generator, other, 90);
  try {
    task2.initFrom(trained, "toy (giant)");
    FAIL() << "took a matcher of another configuration";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("toy (giant): its matcher's configuration differs"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace mocha::train
