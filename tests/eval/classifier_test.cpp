#include "mocha/eval/classifier.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <set>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "model_fixtures.h"
#include "test_util.h"

namespace mocha::eval {
namespace {

// The toy cache with a planted style: every `proud` clip holds its head tilted by 60 degrees.
test::ToySetup separableStyles() {
  test::ToySetup t = test::makeToySetup();
  const int head = t.cache.map.skeleton.find("Head") + 1;  // bone index (bone 0 is the root)
  EXPECT_GT(head, 0);
  const Quatf tilt = Quatf(quatFromAxisAngle(Vec3{1, 0, 0}, 1.05));
  for (CacheEntry& e : t.cache.entries)
    if (e.clip.style == "proud")
      for (int f = 0; f < e.frames.frames; ++f) e.frames.rot[e.frames.at(f, head)] = tilt * e.frames.rot[e.frames.at(f, head)];
  return t;
}

TEST(Classifier, LearnsSeparableStylesAndRoundTripsThroughItsFile) {
  torch::set_num_threads(1);
  torch::manual_seed(3);
  test::ToySetup t = separableStyles();
  ClassifierOptions o;
  o.net.window = 16;
  o.label = LabelKind::Style;
  ClassifierTask task(t.cache, o, 16, 4);
  EXPECT_EQ(task.classes(), (std::vector<std::string>{"normal", "proud"}));
  // 400 steps: at 120 the classifier passed only while it saw proud clips on giant's 1.3x body
  // (body size was the cue); on their own body it must learn the tilt itself.
  train::TrainerOptions to = test::toyTrainerOptions(test::tempDir("cls"), 400);
  to.lr = 1e-3;
  to.ema_decay = 0.9;
  train::TrainResult r = train::Trainer(to).run(task);
  ASSERT_TRUE(r.last_validation.count("top1"));
  EXPECT_GT(r.last_validation.at("top1"), 0.9);
  EXPECT_EQ(r.last_validation.at("top5"), 1.0);  // two classes
  Classifier c = task.result();
  const std::string path = test::tempDir("clsfile") + "/style.mcl";
  writeClassifier(path, c);
  Classifier back = readClassifier(path);
  EXPECT_EQ(back.classes, c.classes);
  torch::NoGradGuard ng;
  auto x = torch::randn({3, 16, t.cache.map.joints(), 15});
  EXPECT_TRUE(torch::allclose(back.logits(x), c.logits(x)));
  EXPECT_EQ(back.features(x).sizes(), (std::vector<int64_t>{3, 64}));
  const std::string bytes = readFile(path);
  writeFileAtomic(path + ".cut", bytes.substr(0, bytes.size() - 20));
  EXPECT_THROW(readClassifier(path + ".cut"), Error);
}

// every_copy: each character's copy of a clip is a training window of its own (the toy's `proud`
// clips are used by `proud` and by `giant`, 1.3x larger), so style is seen on both bodies.
TEST(Classifier, EveryCopyTrainsOnEachCharactersProportions) {
  test::ToySetup t = separableStyles();
  ClassifierOptions o;
  o.net.window = 16;
  const ClassifierTask one(t.cache, o, 16, 4);
  o.every_copy = true;
  const ClassifierTask every(t.cache, o, 16, 4);
  EXPECT_GT(every.trainingWindows(), one.trainingWindows());
  EXPECT_GT(every.testWindows(), one.testWindows());
  size_t shared = 0;  // windows of clips two characters use: counted once more with every copy
  std::map<std::pair<std::string, bool>, std::set<std::string>> users;
  for (const CacheEntry& e : t.cache.entries) users[{e.clip.path, e.mirrored}].insert(e.character);
  for (const auto& [clip, characters] : users) shared += characters.size() - 1;
  EXPECT_GT(shared, 0u);
  // One copy is the clip at its own proportions: `proud`'s, never `giant`'s (proud clips on a
  // 1.3x body), although `giant` comes first.
  ASSERT_FALSE(one.entries().empty());
  std::map<std::pair<std::string, bool>, std::string> first;  // the character of each clip's first copy in the cache
  for (const CacheEntry& e : t.cache.entries) first.emplace(std::make_pair(e.clip.path, e.mirrored), e.character);
  EXPECT_NE(std::count_if(first.begin(), first.end(), [](const auto& f) { return f.second == "giant"; }), 0);
  bool any_proud = false;
  for (int e : one.entries()) {
    EXPECT_NE(t.cache.entries[e].character, "giant") << t.cache.entries[e].clip.path;
    any_proud |= t.cache.entries[e].character == "proud";
  }
  EXPECT_TRUE(any_proud);
  bool any_giant = false;
  for (int e : every.entries()) any_giant |= t.cache.entries[e].character == "giant";
  EXPECT_TRUE(any_giant);
}

TEST(Classifier, TopKAccuracy) {
  auto logits = torch::tensor({{0.1f, 0.9f, 0.0f}, {0.8f, 0.1f, 0.3f}});
  auto labels = torch::tensor({int64_t(1), int64_t(2)});
  EXPECT_DOUBLE_EQ(topKAccuracy(logits, labels, 1), 0.5);
  EXPECT_DOUBLE_EQ(topKAccuracy(logits, labels, 2), 1.0);
}

}  // namespace
}  // namespace mocha::eval
