#include "offline_fixtures.h"

#include <filesystem>
#include <fstream>

#include "mocha/runtime/bvh.h"
#include "test_util.h"

namespace mocha::test {

std::string makeBandaiLikeDataset(const std::string& name, const std::vector<std::string>& contents,
                                  const std::vector<std::string>& styles, int takes, int frames) {
  const std::string root = tempDir("ds") + "/" + name;
  std::filesystem::create_directories(root + "/cfg");
  std::filesystem::create_directories(root + "/data");
  {
    std::ofstream c(root + "/cfg/content_label.txt"), s(root + "/cfg/style_label.txt");
    for (const auto& x : contents) c << "dataset-9_" << x << "\n";
    for (const auto& x : styles) s << "dataset-9_" << x << "\n";
  }
  unsigned seed = 1;
  for (size_t ci = 0; ci < contents.size(); ++ci)
    for (size_t si = 0; si < styles.size(); ++si)
      for (int t = 1; t <= takes; ++t) {
        char take[16];
        std::snprintf(take, sizeof take, "%03d", t % 1000);
        const std::string stem = root + "/data/" + name + "_" + contents[ci] + "_" + styles[si] + "_" + take;
        Motion m = syntheticMotion(mochaSkeleton(), frames, 30, seed++);
        writeBvh(stem + ".bvh", m, nullptr, {});
        std::ofstream(stem + ".json") << "{\"content\": " << ci << ", \"style\": " << si << "}";
      }
  return root;
}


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
