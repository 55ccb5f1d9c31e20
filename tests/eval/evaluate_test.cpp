#include "mocha/eval/evaluate.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/format/bvh.h"
#include "mocha/format/model_bundle.h"
#include "model_fixtures.h"
#include "test_util.h"

namespace mocha::eval {
namespace {

Classifier trainToy(const test::ToySetup& t, LabelKind label) {
  ClassifierOptions o;
  o.net.window = 16;
  o.label = label;
  ClassifierTask task(t.cache, o, 8, 8);
  train::Trainer(test::toyTrainerOptions(test::tempDir("eval-cls"), 4)).run(task);
  return task.result();
}

// The report's training line: a snapshot's own step, the global batch of several ranks.
TEST(Evaluate, TrainingSummaryGivesASnapshotsStepAndTheGlobalBatch) {
  ModelBundle b;
  b.metadata_json = R"({"stage1": {"config": "cpu", "steps": 16000, "batch": 8, "ranks": 2, "snapshot": {"step": 8000, "hours": 5.1}}})";
  b.characters["feminine"] = R"({"training": {"steps": 9000, "batch": 16, "ranks": 1}})";
  EXPECT_EQ(trainingSummary("MOCHA", "m.mocha", b),
            "MOCHA (`m.mocha`): stage 1 cpu, 8000 of 16000 steps at batch 16 (2 ranks of 8); stage 2 9000 steps at batch 16: feminine");
  // A calibrated style strength (what --style-strength auto takes) groups with the recipe.
  b.characters["elderly"] = R"({"training": {"steps": 9000, "batch": 16, "ranks": 1}, "style_strength": {"ncm": 1.3, "nn": 1}})";
  EXPECT_EQ(trainingSummary("MOCHA", "m.mocha", b),
            "MOCHA (`m.mocha`): stage 1 cpu, 8000 of 16000 steps at batch 16 (2 ranks of 8); stage 2 9000 steps at batch 16: feminine; "
            "stage 2 9000 steps at batch 16, style strength 1.30 (ncm) 1.00 (nn): elderly");
  b.metadata_json = R"({"stage1": {"config": "paper", "steps": 4000, "batch": 16}})";  // before ranks were recorded
  b.characters.clear();
  EXPECT_EQ(trainingSummary("M", "p", b), "M (`p`): stage 1 paper, 4000 steps at batch 16");
  b.metadata_json = "{";
  EXPECT_NE(trainingSummary("M", "p", b).find("metadata unreadable"), std::string::npos);
}

TEST(Evaluate, MotionFromClipFramesRebuildsTheClip) {
  test::ToySetup t = test::makeToySetup();
  const CacheEntry& e = t.cache.entries[0];
  const Motion m = motionFromClipFrames(e.frames, t.cache.map.skeleton);
  const ClipFrames back = buildClipFrames(m, t.cache.map, t.cache.features);
  for (int f = 0; f < e.frames.frames; f += 7)
    for (int b = 1; b < back.bones; ++b) EXPECT_LT(length(Vec3(back.pos[back.at(f, b)]) - Vec3(e.frames.pos[e.frames.at(f, b)])), 1e-4);
}

TEST(Evaluate, RunsTheProtocolAndWritesTheReport) {
  torch::set_num_threads(1);
  test::ToySetup t = test::makeToySetup();
  Classifier style = trainToy(t, LabelKind::Style), content = trainToy(t, LabelKind::Content);
  EvalOptions o;
  EXPECT_TRUE(o.foot_ik);  // as characterize's default; this test turns it on below
  o.foot_ik = false;
  o.models = {{"MOCHA", test::toyCharacterBundle(), true}};
  o.window_stride = 8;
  o.progress = false;
  const EvalReport r = evaluate(t.cache, style, content, o);
  // The ladder: real windows, reconstruction, oracle, nearest neighbour, matcher.
  ASSERT_EQ(r.rows.size(), 5u);
  EXPECT_EQ(r.rows[0].method.rfind("Ground truth", 0), 0u);
  EXPECT_EQ(r.rows[1].method.rfind("Reconstruction", 0), 0u);
  EXPECT_EQ(r.rows[2].method.rfind("Oracle", 0), 0u);
  EXPECT_EQ(r.rows[3].method, "Nearest neighbour");
  EXPECT_EQ(r.rows[4].method, "MOCHA");
  const EvalRow& mocha = r.rows[4];
  EXPECT_EQ(r.characters, (std::vector<std::string>{"giant", "proud"}));
  EXPECT_EQ(r.source_clips.size(), 2u);  // one test take per (content, normal) group
  for (const EvalRow& row : r.rows) {
    EXPECT_GT(row.windows, 0) << row.method;
    EXPECT_GE(row.sra1, 0.0);
    EXPECT_LE(row.sra1, row.sra5);
    EXPECT_LE(row.cra1, row.cra5);
    EXPECT_TRUE(std::isfinite(row.amplitude)) << row.method;
    EXPECT_GT(row.amplitude, 0.0) << row.method;
    // Per target: the evaluated targets only (the ground truth too: no other character of the cache).
    for (const TargetScore& t : row.per_target)
      EXPECT_NE(std::find(r.characters.begin(), r.characters.end(), t.target), r.characters.end()) << row.method << " " << t.target;
  }
  // The real clips' amplitude is 1 by definition: each clip's spread over the mean spread.
  EXPECT_NEAR(r.rows[0].amplitude, 1.0, 1e-9);
  // Reconstruction: each target's own test clips, each once.
  EXPECT_EQ(r.rows[1].outputs, r.rows[0].outputs);
  EXPECT_TRUE(std::isfinite(mocha.fmd));
  // Per target: one score per target character, shares and accuracies in [0, 1].
  ASSERT_EQ(mocha.per_target.size(), 2u);
  long long per_target_windows = 0;
  for (const TargetScore& t : mocha.per_target) {
    EXPECT_NE(std::find(r.characters.begin(), r.characters.end(), t.target), r.characters.end()) << t.target;
    EXPECT_GE(t.read_as_share, t.sra1);  // one style per target here: the most-read style holds at least the correct one's share
    EXPECT_LE(t.read_as_share, 1.0);
    EXPECT_NE(std::find(style.classes.begin(), style.classes.end(), t.read_as), style.classes.end());
    per_target_windows += t.windows;
  }
  EXPECT_EQ(per_target_windows, mocha.windows);
  ASSERT_EQ(r.model_training.size(), 1u);  // how the model was trained, from its metadata
  EXPECT_NE(r.model_training[0].find("steps at batch"), std::string::npos) << r.model_training[0];
  EXPECT_NE(r.model_training[0].find("giant"), std::string::npos) << r.model_training[0];
  EXPECT_EQ(mocha.outputs, 4);  // 2 sources x 2 targets
  EXPECT_LT(mocha.bone_cm, 0.5);  // outputs keep the character's bone lengths
  const std::string dir = test::tempDir("eval-report");
  writeReport(dir, r, o, "mocha eval ...");
  EXPECT_TRUE(std::filesystem::exists(dir + "/report.md"));
  EXPECT_TRUE(std::filesystem::exists(dir + "/report.json"));
  // The context plot: real windows of every character with windows, plus the source and output.
  const ContextPlot& c = r.context;
  ASSERT_FALSE(c.xy.empty());
  EXPECT_EQ(c.xy.size(), 2 * c.group.size());
  EXPECT_NE(std::find(c.groups.begin(), c.groups.end(), "normal"), c.groups.end());
  ASSERT_EQ(c.highlights.size(), 3u);
  EXPECT_EQ(c.highlights[0].label, "source (normal)");
  EXPECT_EQ(c.highlights[1].label, "matched (giant)");
  EXPECT_EQ(c.highlights[2].index, int(c.group.size()) - 1);
  EXPECT_TRUE(std::filesystem::exists(dir + "/context.svg"));
  EXPECT_NE(readFile(dir + "/report.md").find("context.svg"), std::string::npos);

  // Named targets: every row on those only; a model without one of them is refused by name.
  o.context_points = 0;
  o.characters = {"proud"};
  const EvalReport one = evaluate(t.cache, style, content, o);
  EXPECT_EQ(one.characters, (std::vector<std::string>{"proud"}));
  EXPECT_EQ(one.rows.back().outputs, 2);
  // Foot IK, as `characterize` by default: the same rows, the protocol says so.
  EXPECT_EQ(readFile(dir + "/report.md").find("foot IK"), std::string::npos);
  o.foot_ik = true;
  const EvalReport ik = evaluate(t.cache, style, content, o);
  ASSERT_EQ(ik.rows.size(), one.rows.size());
  EXPECT_EQ(ik.rows.back().outputs, 2);
  writeReport(dir, ik, o, "mocha eval --foot-ik ...");
  EXPECT_NE(readFile(dir + "/report.md").find("foot IK on"), std::string::npos);
  o.foot_ik = false;
  ModelBundle partial = readModelBundle(test::toyCharacterBundle());
  partial.characters.erase("proud");
  partial.sections.erase("character/proud");
  const std::string partial_path = test::tempDir("eval-partial") + "/giant-only.mocha";
  writeModelBundle(partial_path, partial);
  o.models.push_back({"without proud", partial_path, false});
  try {
    evaluate(t.cache, style, content, o);
    ADD_FAILURE() << "a model without a target character was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("has no character 'proud'"), std::string::npos) << e.what();
  }
  o.characters = {"giant"};
  EXPECT_EQ(evaluate(t.cache, style, content, o).rows.size(), 6u);  // the ladder's five, the other model
  o.characters = {"nobody"};
  EXPECT_THROW(evaluate(t.cache, style, content, o), Error);
  o.characters.clear();
  o.source_style = "sleepy";
  EXPECT_THROW(evaluate(t.cache, style, content, o), Error);
}

TEST(Evaluate, TheNearestNeighbourGetsOneRowPerDatabase) {
  torch::set_num_threads(1);
  test::ToySetup t = test::makeToySetup();
  Classifier style = trainToy(t, LabelKind::Style), content = trainToy(t, LabelKind::Content);
  EvalOptions o;
  o.models = {{"MOCHA", test::toyCharacterBundle(), true}};
  o.window_stride = 8;
  o.progress = false;
  o.context_points = 0;
  o.reconstruction_rung = o.oracle_rung = false;
  o.nn_databases = {NnDatabase::Training, NnDatabase::Reference, NnDatabase::Bundle};
  const EvalReport r = evaluate(t.cache, style, content, o);
  ASSERT_EQ(r.rows.size(), 5u);  // the ground truth, three baselines, the matcher
  EXPECT_EQ(r.rows[1].method, "Nearest neighbour (training split)");
  EXPECT_EQ(r.rows[2].method, "Nearest neighbour (same-content reference)");
  EXPECT_EQ(r.rows[3].method, "Nearest neighbour (bundle database)");
  for (int i = 1; i <= 4; ++i) EXPECT_EQ(r.rows[i].outputs, 4) << r.rows[i].method;  // 2 sources x 2 targets each
  const std::string dir = test::tempDir("eval-nn-rows");
  writeReport(dir, r, o, "mocha eval --nn-database training,reference,bundle");
  const std::string md = readFile(dir + "/report.md");
  EXPECT_NE(md.find("same-content reference: for each source only the target's training clips of the source's content"), std::string::npos) << md;
  // The reference holds the source's content only: without a target's training clips of one
  // source's content it is refused by name, while the whole training split still serves.
  DatasetCache few = t.cache;
  for (CacheEntry& e : few.entries)
    if (e.character == "proud" && e.clip.split == Split::Train && e.clip.content == "run") e.clip.content = "walk";
  o.nn_databases = {NnDatabase::Training};
  EXPECT_EQ(evaluate(few, style, content, o).rows.size(), 3u);
  o.nn_databases = {NnDatabase::Reference};
  try {
    evaluate(few, style, content, o);
    ADD_FAILURE() << "a reference without clips of the source's content was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("no training clips of 'proud' of content 'run'"), std::string::npos) << e.what();
  }
  // One database: the row keeps its plain name.
  o.nn_databases = {NnDatabase::Reference};
  EXPECT_EQ(evaluate(t.cache, style, content, o).rows[1].method, "Nearest neighbour");
  NnDatabase d;
  EXPECT_TRUE(parseNnDatabase("reference", d));
  EXPECT_EQ(d, NnDatabase::Reference);
  EXPECT_FALSE(parseNnDatabase("everything", d));
}

TEST(Evaluate, SourceFilesTakeThePlaceOfTheCachesSources) {
  // BVH files as sources (as `mocha characterize` reads them), a content for the CRA or none.
  torch::set_num_threads(1);
  test::ToySetup t = test::makeToySetup();
  Classifier style = trainToy(t, LabelKind::Style), content = trainToy(t, LabelKind::Content);
  const std::string dir = test::tempDir("eval-files"), a = dir + "/a.bvh", b = dir + "/b.bvh";
  writeBvh(a, test::syntheticMotion(test::mochaSkeleton(), 40, 30, 3), nullptr);
  writeBvh(b, test::syntheticMotion(test::mochaSkeleton(), 50, 60, 4), nullptr);  // resampled to the cache's 30 fps
  EvalOptions o;
  o.models = {{"MOCHA", test::toyCharacterBundle(), true}};
  o.window_stride = 8;
  o.progress = false;
  o.context_points = 0;
  o.source_files = {content.classes.at(0) + "=" + a, b};
  const EvalReport r = evaluate(t.cache, style, content, o);
  EXPECT_EQ(r.source_clips, (std::vector<std::string>{a, b}));
  ASSERT_EQ(r.rows.size(), 4u);  // no oracle rung: it needs a same-content clip of the cache
  EXPECT_EQ(r.rows[1].method.rfind("Reconstruction", 0), 0u);
  const EvalRow& mocha = r.rows.back();
  EXPECT_EQ(mocha.outputs, 4);  // 2 files x 2 targets
  EXPECT_GT(mocha.windows, 0);
  writeReport(dir, r, o, "mocha eval --sources ...");
  EXPECT_NE(readFile(dir + "/report.md").find("2 BVH files"), std::string::npos);
  // A content the classifier does not know, a file too short for a window, are refused by name.
  o.source_files = {"dancing=" + a};
  try {
    evaluate(t.cache, style, content, o);
    ADD_FAILURE() << "an unknown content was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("'dancing'"), std::string::npos) << e.what();
  }
  // The same-content reference needs each file's content.
  o.source_files = {content.classes.at(0) + "=" + a, b};
  o.nn_databases = {NnDatabase::Reference};
  try {
    evaluate(t.cache, style, content, o);
    ADD_FAILURE() << "a source without a content was accepted for a same-content reference";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("source '" + b + "' has none"), std::string::npos) << e.what();
  }
  o.nn_databases = {NnDatabase::Training};
  writeBvh(dir + "/short.bvh", test::syntheticMotion(test::mochaSkeleton(), 8, 30, 5), nullptr);
  o.source_files = {dir + "/short.bvh"};
  EXPECT_THROW(evaluate(t.cache, style, content, o), Error);
}

TEST(Evaluate, AStage1ModelGetsTheReconstructionAndOracleRungsAtItsOwnRate) {
  torch::set_num_threads(1);
  test::ToySetup t = test::makeToySetup();
  Classifier style = trainToy(t, LabelKind::Style), content = trainToy(t, LabelKind::Content);
  EvalOptions o;
  o.models = {{"stage 1", test::toyStage1Bundle(), true}};
  o.window_stride = 8;
  o.context_points = 0;
  o.progress = false;
  o.matching_rungs = false;  // a stage-1 model: no characters, no matcher
  EvalReport r = evaluate(t.cache, style, content, o);
  ASSERT_EQ(r.rows.size(), 3u);
  EXPECT_EQ(r.rows[1].method.rfind("Reconstruction", 0), 0u);
  EXPECT_EQ(r.rows[2].method.rfind("Oracle", 0), 0u);
  EXPECT_EQ(r.characters, (std::vector<std::string>{"giant", "normal", "proud"}));  // every character of the cache
  EXPECT_EQ(r.rows[1].outputs, r.rows[0].outputs);
  EXPECT_LT(r.rows[1].bone_cm, 0.5);  // the output takes the oracle clip's skeleton (giant's too)
  EXPECT_TRUE(std::isnan(r.model_step));  // not a snapshot
  o.oracle_rung = false;
  EXPECT_EQ(evaluate(t.cache, style, content, o).rows.size(), 2u);

  // A model of another frame rate than the cache's: its input is resampled to its rate and its
  // output back, so the figures stay comparable (the same windows and frames are scored).
  ModelBundle half = readModelBundle(test::toyStage1Bundle());
  half.features.fps = 15;
  half.metadata_json = R"({"stage1": {"snapshot": {"step": 1000, "hours": 0.5}}})";
  const std::string dir = test::tempDir("eval-rate"), half_path = dir + "/half.mocha";
  writeModelBundle(half_path, half);
  o.models = {{"stage 1 at 15 fps", half_path, false}};
  const EvalReport h = evaluate(t.cache, style, content, o);
  ASSERT_EQ(h.rows.size(), 2u);
  EXPECT_EQ(h.rows[1].windows, r.rows[1].windows);
  EXPECT_TRUE(std::isfinite(h.rows[1].amplitude));
  EXPECT_LT(h.rows[1].bone_cm, 0.5);
  EXPECT_DOUBLE_EQ(h.model_step, 1000);
  EXPECT_DOUBLE_EQ(h.model_hours, 0.5);

  // The quality curve: a header, one row per evaluation; other rungs go to another file.
  const std::string curve = dir + "/quality.csv";
  appendQualityCurve(curve, h);
  appendQualityCurve(curve, h);
  const std::string text = readFile(curve);
  EXPECT_EQ(text.rfind("step,hours,truth_sra1,", 0), 0u) << text;
  EXPECT_NE(text.find(",reconstruction_sra1,"), std::string::npos) << text;
  EXPECT_EQ(std::count(text.begin(), text.end(), '\n'), 3) << text;
  EXPECT_EQ(text.substr(text.find('\n') + 1, 9), "1000,0.5,");
  try {  // r has the oracle rung too: other columns
    appendQualityCurve(curve, r);
    ADD_FAILURE() << "a row with other columns was appended";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("other columns"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace mocha::eval
