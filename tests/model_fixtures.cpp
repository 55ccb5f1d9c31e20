#include "model_fixtures.h"

#include <fstream>

#include "data_fixtures.h"
#include "test_util.h"

namespace mocha::test {

ToySetup makeToySetup() {
  ToySetup t;
  DatasetBuildOptions b;
  b.sources = {makeBandaiLikeDataset("toy", {"walk", "run"}, {"normal", "proud"}, 10, 60)};
  const std::string chars = tempDir("chars");
  for (const char* s : {"normal", "proud"})
    std::ofstream(chars + "/" + s + ".json") << R"({"format": "mocha-character", "version": 1, "name": ")" << s
                                             << R"(", "clips": {"dataset": "toy", "style": ")" << s << R"("}})";
  std::ofstream(chars + "/giant.json") << R"({"format": "mocha-character", "version": 1, "name": "giant", "description": "big",
      "clips": {"dataset": "toy", "style": "proud"}, "bone_scale": {"global": 1.3}})";
  b.characters = chars;
  b.features.fps = 30;
  b.features.window = 16;
  b.stats_stride = 8;
  b.progress = false;
  t.cache = buildDatasetCache(b);
  auto& g = t.stage1.generator;
  g.channels = 16;
  g.window = 16;
  g.encoder_dim_head = 8;
  g.decoder_dim_head = 16;
  g.mlp_dim = 32;
  g.heads = 2;
  g.depth = 1;
  t.stage1.batch = 4;
  t.stage1.projector_hidden = 32;
  t.stage1.projector_dim = 16;
  t.stage1.window_stride = 8;
  t.stage1.validation_windows = 8;
  return t;
}

train::TrainerOptions toyTrainerOptions(const std::string& dir, int64_t steps) {
  train::TrainerOptions o;
  o.out_dir = dir;
  o.steps = steps;
  o.log_every = 1;
  o.checkpoint_every = 1000;
  o.validate_every = 0;
  o.progress = false;
  o.device = "cpu";
  return o;
}

train::Stage2Options toyStage2Options(const std::string& character) {
  train::Stage2Options o;
  o.character = character;
  o.batch = 4;
  o.rollout = 4;
  o.sequence_stride = 6;
  o.database_windows = 16;
  o.validation_sequences = 8;
  o.progress = false;
  return o;
}

const std::string& toyStage1Bundle() {
  static const std::string path = [] {
    ToySetup t = makeToySetup();
    train::Stage1Data data(t.cache, t.stage1);
    train::Stage1Task task(data, t.stage1);
    const std::string dir = tempDir("toy-stage1");
    train::Trainer(toyTrainerOptions(dir, 3)).run(task);
    train::exportStage1Bundle(dir + "/stage1.mocha", task, t.cache, t.stage1, "{}");
    return dir + "/stage1.mocha";
  }();
  return path;
}

const std::string& toyCharacterBundle() {
  static const std::string path = [] {
    ToySetup t = makeToySetup();
    const ModelBundle s1 = readModelBundle(toyStage1Bundle());
    const std::string out = tempDir("toy-characters") + "/model.mocha";
    for (const char* name : {"proud", "giant"}) {
      nn::Generator g = nn::loadGenerator(s1, "toy");
      const train::Stage2Options o = toyStage2Options(name);
      train::Stage2Data data(t.cache, s1, g, o);
      train::Stage2Task task(data, g, o, 6);
      train::Trainer(toyTrainerOptions(tempDir(std::string("toy-s2-") + name), 6)).run(task);
      nn::CharacterModel c = train::makeCharacterModel(task, data, o, "{}");
      train::addCharacterToBundle(out, s1, c);
    }
    return out;
  }();
  return path;
}

}  // namespace mocha::test
