// mocha characterize / characters / demo as a user runs them.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "mocha/core/file.h"
#include "mocha/core/motion_ops.h"
#include "mocha/format/bvh.h"
#include "mocha/format/model_bundle.h"
#include "mocha/nn/packed.h"
#include "model_fixtures.h"
#include "test_util.h"

namespace mocha {
namespace {

test::CommandResult run(const std::string& args) { return test::runCommand(std::string(MOCHA_TOOL_PATH) + " " + args); }
bool contains(const std::string& s, const std::string& needle) { return s.find(needle) != std::string::npos; }

std::string toyInput(const std::string& dir, double fps, int frames) {
  const std::string path = dir + "/in_" + std::to_string(int(fps)) + ".bvh";
  writeBvh(path, test::syntheticMotion(test::mochaSkeleton(), frames, fps, 11), nullptr);
  return path;
}

TEST(CliCharacterize, WritesAsManyFramesAsTheInputAtAnyFrameRate) {
  const std::string dir = test::tempDir("chz");
  const std::string& model = test::toyCharacterBundle();
  for (double fps : {30.0, 24.0, 60.0}) {
    const std::string in = toyInput(dir, fps, 50);
    test::CommandResult r = run("characterize " + in + " --model " + model + " --character giant -q -o " + dir + "/out.bvh");
    ASSERT_EQ(r.code, 0) << r.output;
    BvhClip out = readBvh(dir + "/out.bvh");
    EXPECT_EQ(out.motion.frames, 50) << fps;
    EXPECT_NEAR(out.motion.fps(), fps, 1e-3);
    EXPECT_EQ(out.motion.joints(), 24);
  }
  test::CommandResult r = run("characterize " + toyInput(dir, 30, 40) + " --model " + model + " --character proud --method nn -q -o " + dir + "/nn.bvh");
  EXPECT_EQ(r.code, 0) << r.output;
}

// The page holds the files' own text as JSON strings: their MOTION lines with "\n" escapes.
int motionsInPage(const std::string& page) {
  int n = 0;
  for (size_t p = 0; (p = page.find("MOTION\\nFrames:", p)) != std::string::npos; ++p) ++n;
  return n;
}

// `mocha model pack`: a float16 copy of a bundle that characterizes as the original does, to
// float16's rounding; bad flags and files are refused without output.
TEST(CliCharacterize, ModelPackWritesAFloat16BundleThatCharacterizesTheSame) {
  const std::string dir = test::tempDir("pack");
  const std::string& model = test::toyCharacterBundle();
  test::CommandResult r = run("model pack " + model + " -o " + dir + "/half.mocha");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, "parameters in float16")) << r.output;
  EXPECT_LT(std::filesystem::file_size(dir + "/half.mocha"), std::filesystem::file_size(model));
  const std::string in = toyInput(dir, 30, 40);
  for (const char* m : {"full", "half"}) {
    r = run("characterize " + in + " --model " + (std::string(m) == "full" ? model : dir + "/half.mocha") +
            " --character giant --deterministic -q -o " + dir + "/" + m + ".bvh");
    ASSERT_EQ(r.code, 0) << r.output;
  }
  const Motion full = readBvh(dir + "/full.bvh").motion, half = readBvh(dir + "/half.bvh").motion;
  ASSERT_EQ(full.frames, half.frames);
  double worst = 0;
  for (int f = 0; f < full.frames; ++f)
    for (int j = 0; j < full.joints(); ++j) worst = std::max(worst, 1.0 - std::abs(dot(full.rotation(f, j), half.rotation(f, j))));
  EXPECT_LT(worst, 1e-3);  // 1 - |q.q'| < 1e-3: within about 5 degrees at the worst joint and frame
  r = run("model pack " + model + " -o " + dir + "/x.mocha --precision int4");
  EXPECT_EQ(r.code, 1);
  EXPECT_TRUE(contains(r.output, "--precision must be float16 or float32")) << r.output;
  r = run("model pack " + dir + "/missing.mocha -o " + dir + "/x.mocha");
  EXPECT_EQ(r.code, 1);
  EXPECT_TRUE(contains(r.output, "missing.mocha")) << r.output;
  EXPECT_FALSE(std::filesystem::exists(dir + "/x.mocha"));
}

TEST(CliCharacterize, ViewWritesAPageOfTheSourceAndTheOutput) {
  const std::string dir = test::tempDir("chz-view");
  const std::string in = toyInput(dir, 30, 40);
  test::CommandResult r = run("characterize " + in + " --model " + test::toyCharacterBundle() + " --character giant -q --view -o " + dir + "/out.bvh");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, dir + "/out.html")) << r.output;
  const std::string page = readFile(dir + "/out.html");
  EXPECT_EQ(motionsInPage(page), 2);
  EXPECT_TRUE(contains(page, "\"name\":\"source\"")) << "no source in the page";
  EXPECT_TRUE(contains(page, "\"name\":\"giant\""));
  // The page may not be the output itself.
  r = run("characterize " + in + " --model " + test::toyCharacterBundle() + " --character giant -q --view -o " + dir + "/same.html");
  EXPECT_EQ(r.code, 1);
  EXPECT_TRUE(contains(r.output, "--view")) << r.output;
  EXPECT_FALSE(std::filesystem::exists(dir + "/same.html"));
}

TEST(CliCharacterize, CharactersListsNamesClipsAndProportions) {
  test::CommandResult r = run("characters --model " + test::toyCharacterBundle());
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, "2 character(s)")) << r.output;
  EXPECT_TRUE(contains(r.output, "giant")) << r.output;
  EXPECT_TRUE(contains(r.output, "toy / proud")) << r.output;
  EXPECT_TRUE(contains(r.output, "global x1.30")) << r.output;
  // The shipped model: its calibration (gains, style strengths) and its data's floor.
  r = run("characters");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, "its data's floor 0.043 m")) << r.output;
  EXPECT_TRUE(contains(r.output, "style strength 1.30 (ncm), 1.00 (nn)")) << r.output;
}

TEST(CliCharacterize, BadInputFailsCleanlyWithoutOutput) {
  const std::string dir = test::tempDir("chzbad");
  const std::string& model = test::toyCharacterBundle();
  const std::string in = toyInput(dir, 30, 30), out = dir + "/out.bvh";
  auto expectFailure = [&](const std::string& args, const std::string& needle) {
    test::CommandResult r = run(args);
    EXPECT_EQ(r.code, 1) << args << "\n" << r.output;
    EXPECT_TRUE(contains(r.output, needle)) << args << "\n" << r.output;
    EXPECT_FALSE(std::filesystem::exists(out)) << args;
  };
  expectFailure("characterize " + in + " --model " + model + " --character zombie -o " + out, "unknown character 'zombie'; this model has giant, proud");
  // A skeleton that maps to no profile: the message lists the missing joints.
  std::ofstream(dir + "/tiny.bvh") << "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
                                      " JOINT Spine\n {\n  OFFSET 0 10 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 0 10 0\n  }\n }\n}\n"
                                      "MOTION\nFrames: 2\nFrame Time: 0.033333\n0 90 0 0 0 0 0 0 0\n0 90 0 0 0 0 0 0 0\n";
  expectFailure("characterize " + dir + "/tiny.bvh --model " + model + " --character proud -o " + out, "missing");
  // ... nor a humanoid: the roles it lacks are named.
  expectFailure("characterize " + dir + "/tiny.bvh --model " + model + " --character proud -o " + out, "not a humanoid skeleton");
  expectFailure("characterize " + in + " --model " + model + " --character proud --rig sideways -o " + out, "--rig must be");
  std::ofstream(dir + "/bad-map.json") << "{\"roles\": {\"tail\": \"Spine\"}}";
  expectFailure("characterize " + dir + "/tiny.bvh --model " + model + " --character proud --map " + dir + "/bad-map.json -o " + out,
                "'tail' is not a humanoid role");
  // A corrupt bundle.
  const std::string bytes = readFile(model);
  writeFileAtomic(dir + "/cut.mocha", bytes.substr(0, bytes.size() / 2));
  expectFailure("characterize " + in + " --model " + dir + "/cut.mocha --character proud -o " + out, dir + "/cut.mocha: ");
  // An output folder that does not exist; a bad flag value.
  test::CommandResult r = run("characterize " + in + " --model " + model + " --character proud -o " + dir + "/nowhere/out.bvh");
  EXPECT_EQ(r.code, 1);
  EXPECT_TRUE(contains(r.output, "output folder does not exist")) << r.output;
  expectFailure("characterize " + in + " --model " + model + " --character proud --method magic -o " + out, "--method");
  // A one-frame clip cannot be characterized (no velocities).
  std::string one = readFile(in);
  one = one.substr(0, one.find("Frames:")) + "Frames: 1\nFrame Time: 0.033333\n" +
        one.substr(one.find('\n', one.find("Frame Time:")) + 1).substr(0, one.substr(one.find('\n', one.find("Frame Time:")) + 1).find('\n') + 1);
  writeFileAtomic(dir + "/one.bvh", one);
  expectFailure("characterize " + dir + "/one.bvh --model " + model + " --character proud -o " + out, "at least 2");
}

// The bfloat16 precisions on CPUs without bfloat16 units, as oneDNN sees them when told to use
// less of this CPU (ONEDNN_MAX_CPU_ISA): without AVX-512 a clear refusal naming the instruction
// set; with AVX-512 but no AVX512-BF16 or AMX, they run (emulated) and say they are slower.
TEST(CliCharacterize, BFloat16PrecisionsOnCpusWithoutBFloat16Units) {
  const std::string dir = test::tempDir("chzbf16");
  const std::string& model = test::toyCharacterBundle();
  const std::string in = toyInput(dir, 30, 30), out = dir + "/out.bvh";
  const std::string tool = std::string(MOCHA_TOOL_PATH);
  for (const char* precision : {"bf16-products", "bf16"}) {
    const test::CommandResult r = test::runCommand("ONEDNN_MAX_CPU_ISA=AVX2 " + tool + " characterize " + in + " --model " + model +
                                                   " --character proud -q --precision " + precision + " -o " + out);
    EXPECT_EQ(r.code, 1) << r.output;
    EXPECT_TRUE(contains(r.output, std::string("precision ") + precision + ": this CPU cannot run bfloat16 matrix products (oneDNN's instruction set here: AVX2"))
        << r.output;
    EXPECT_TRUE(contains(r.output, "use fp32")) << r.output;
    EXPECT_FALSE(std::filesystem::exists(out));
  }
  const test::CommandResult fp32 = test::runCommand("ONEDNN_MAX_CPU_ISA=AVX2 " + tool + " characterize " + in + " --model " + model +
                                                    " --character proud -q -o " + out);
  EXPECT_EQ(fp32.code, 0) << fp32.output;
  const std::string isa = nn::bfloat16Capability().isa;
  if (isa.rfind("AVX512_CORE", 0) != 0) {
    GTEST_SKIP() << "this CPU has no AVX-512 (oneDNN: " << isa << "): the emulated bfloat16 case was not run";
  }
  const test::CommandResult r = test::runCommand("ONEDNN_MAX_CPU_ISA=AVX512_CORE " + tool + " characterize " + in + " --model " + model +
                                                 " --character proud --precision bf16-products -o " + dir + "/emulated.bvh");
  EXPECT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, "no bfloat16 units (oneDNN's instruction set here: AVX512_CORE)")) << r.output;
  EXPECT_TRUE(contains(r.output, "slower than fp32")) << r.output;
}

TEST(CliCharacterize, DemoWritesEveryCharacterOrSaysWhereToGetAClip) {
  const std::string dir = test::tempDir("demo");
  const std::string& model = test::toyCharacterBundle();
  test::CommandResult r = run("demo -q --model " + model + " --clip " + toyInput(dir, 30, 30) + " -o " + dir + "/out");
  ASSERT_EQ(r.code, 0) << r.output;
  for (const char* f : {"source.bvh", "giant.bvh", "proud.bvh", "index.html"}) EXPECT_TRUE(std::filesystem::exists(dir + "/out/" + f)) << f;
  EXPECT_EQ(motionsInPage(readFile(dir + "/out/index.html")), 3);  // the source and both characters
  r = run("demo --model " + model + " --clip " + dir + "/missing.bvh -o " + dir + "/o2");
  EXPECT_EQ(r.code, 1);
  EXPECT_TRUE(contains(r.output, "Bandai-Namco-Research-Motiondataset")) << r.output;
  EXPECT_TRUE(contains(r.output, "--clip")) << r.output;
}

TEST(CliCharacterize, TrainStage2ForSeveralCharactersThenCharacterizeAndEvaluate) {
  const std::string data = test::makeBandaiLikeDataset("toy", {"walk", "run"}, {"normal", "proud"}, 10, 60);
  const std::string dir = test::tempDir("cli-s2");
  std::filesystem::create_directories(dir + "/chars");
  for (const char* s : {"normal", "proud"})
    std::ofstream(dir + "/chars/" + std::string(s) + ".json") << R"({"format": "mocha-character", "version": 1, "name": ")" << s
                                                              << R"(", "clips": {"dataset": "toy", "style": ")" << s << R"("}})";
  test::CommandResult r = run("dataset build -q --data " + data + " --characters " + dir + "/chars -o " + dir + "/toy.mdc --fps 30 --window 16");
  ASSERT_EQ(r.code, 0) << r.output;
  r = run("train stage1 -q --data " + dir + "/toy.mdc -o " + dir + "/s1 --steps 2 --batch 2 --threads 1 --validate-every 0");
  ASSERT_EQ(r.code, 0) << r.output;
  const std::string s2 = "train stage2 -q --data " + dir + "/toy.mdc --model " + dir + "/s1/stage1.mocha --character all -o " + dir +
                         "/s2 --steps 3 --rollout 4 --batch 2 --sequence-stride 10 --threads 1 --validate-every 0 --database-windows 8";
  r = run(s2);
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, "character 'proud' added to " + dir + "/s2/model.mocha")) << r.output;
  r = run(s2 + " --resume");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, "character normal: already trained")) << r.output;
  // A one-character run's -o, resumed with more characters: the first is not trained again.
  const std::string one = "train stage2 -q --data " + dir + "/toy.mdc --model " + dir + "/s1/stage1.mocha -o " + dir +
                          "/s3 --steps 3 --rollout 4 --batch 2 --sequence-stride 10 --threads 1 --validate-every 0 --database-windows 8 --character ";
  r = run(one + "normal");
  ASSERT_EQ(r.code, 0) << r.output;
  r = run(one + "normal,proud --resume");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, "character normal: already trained")) << r.output;
  EXPECT_TRUE(contains(r.output, "character 'proud' added to " + dir + "/s3/model.mocha")) << r.output;
  // Its folder resumed for another character alone: refused (it would continue the first's checkpoint).
  r = run(one + "proud --resume");
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_TRUE(contains(r.output, "holds the finished stage-2 run of character 'normal', not 'proud'")) << r.output;
  r = run("characters --model " + dir + "/s2/model.mocha");
  EXPECT_TRUE(contains(r.output, "2 character(s)")) << r.output;
  r = run("characterize " + toyInput(dir, 30, 20) + " -q --model " + dir + "/s2/model.mocha --character proud -o " + dir + "/o.bvh");
  EXPECT_EQ(r.code, 0) << r.output;
  // The evaluation protocol on the same cache.
  for (const char* label : {"style", "content"}) {
    r = run(std::string("train classifier -q --data ") + dir + "/toy.mdc --label " + label + " -o " + dir + "/cls --steps 3 --batch 4 --threads 1");
    ASSERT_EQ(r.code, 0) << r.output;
  }
  r = run("eval -q --model " + dir + "/s2/model.mocha --data " + dir + "/toy.mdc --style-classifier " + dir + "/cls/style.mcl --content-classifier " +
          dir + "/cls/content.mcl -o " + dir + "/eval --stride 8 --threads 1");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, "Nearest neighbour")) << r.output;
  EXPECT_TRUE(contains(readFile(dir + "/eval/report.md"), "| MOCHA |"));
  // Each character's amplitude gain fitted on the training split, then applied by default.
  // `model calibrate` of the stage-2 bundle on the toy cache into OUT (under dir), with FLAGS.
  auto calibrate = [&](const std::string& out, const std::string& flags) {
    return run("model calibrate -q " + dir + "/s2/model.mocha --data " + dir + "/toy.mdc -o " + dir + out + flags);
  };
  r = calibrate("/cal.mocha", " --max-clips 2 --iterations 2 --tolerance 0.001");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, "amplitude and stride gains for 2 characters")) << r.output;
  EXPECT_TRUE(contains(r.output, "proud        nn")) << r.output;
  r = run("characters --model " + dir + "/cal.mocha");
  EXPECT_TRUE(contains(r.output, "amplitude gain x")) << r.output;
  EXPECT_TRUE(contains(r.output, "stride gain x")) << r.output;
  r = run("characterize " + toyInput(dir, 30, 20) + " -q --model " + dir + "/cal.mocha --character proud -o " + dir + "/o-cal.bvh");
  EXPECT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, ", amplitude x")) << r.output;
  EXPECT_TRUE(contains(r.output, ", stride x")) << r.output;
  r = run("characterize " + toyInput(dir, 30, 20) + " -q --model " + dir + "/cal.mocha --character proud -o " + dir + "/o-off.bvh --amplitude off --stride-gain off");
  EXPECT_EQ(r.code, 0) << r.output;
  EXPECT_FALSE(contains(r.output, ", amplitude x")) << r.output;
  EXPECT_FALSE(contains(r.output, ", stride x")) << r.output;
  // --no-strides fits the upper body's gains alone.
  r = calibrate("/cal-upper.mocha", " --max-clips 2 --iterations 1 --no-strides");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, "amplitude gains for 2 characters")) << r.output;
  r = run("characterize " + toyInput(dir, 30, 20) + " -q --model " + dir + "/cal-upper.mocha --character proud -o " + dir + "/o-upper.bvh");
  EXPECT_EQ(r.code, 0) << r.output;
  EXPECT_FALSE(contains(r.output, ", stride x")) << r.output;
  r = run("characterize " + toyInput(dir, 30, 20) + " -q --model " + dir + "/cal.mocha --character proud -o " + dir + "/o-bad.bvh --amplitude 9");
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_TRUE(contains(r.output, "--amplitude must be 'auto', 'off' or a gain from 0.25 to 4, not '9'")) << r.output;
  EXPECT_FALSE(std::filesystem::exists(dir + "/o-bad.bvh"));
  for (const std::string bad : {"nan", "9", "0.1", "1x"}) {
    r = run("characterize " + toyInput(dir, 30, 20) + " -q --model " + dir + "/cal.mocha --character proud -o " + dir + "/o-bad.bvh --stride-gain " + bad);
    EXPECT_NE(r.code, 0) << bad << ": " << r.output;
    EXPECT_TRUE(contains(r.output, "--stride-gain must be 'auto', 'off' or a gain from 0.25 to 4, not '" + bad + "'")) << r.output;
    EXPECT_FALSE(std::filesystem::exists(dir + "/o-bad.bvh"));
  }
  for (const std::string bad : {"nan", "inf", "1e999", "3.5", "-1", "1x"}) {
    r = run("characterize " + toyInput(dir, 30, 20) + " -q --model " + dir + "/cal.mocha --character proud -o " + dir + "/o-bad.bvh --style-strength " + bad);
    EXPECT_EQ(r.code, 1) << bad << ": " << r.output;
    EXPECT_TRUE(contains(r.output, "--style-strength must be 'auto' or a factor from 0 to 3, not '" + bad + "'")) << r.output;
    EXPECT_FALSE(std::filesystem::exists(dir + "/o-bad.bvh"));
  }
  r = run("characterize " + toyInput(dir, 30, 20) + " -q --model " + dir + "/cal.mocha --character proud -o " + dir + "/o-s.bvh --style-strength 1.3");
  EXPECT_EQ(r.code, 0) << r.output;
  // The strength a gain is fitted at becomes the character's own: auto takes it.
  r = calibrate("/cal13.mocha", " --max-clips 2 --iterations 1 --style-strength ncm=1.3");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, "proud        ncm         1.30")) << r.output;
  EXPECT_TRUE(contains(r.output, "proud        nn          1.00")) << r.output;
  r = run("characters --model " + dir + "/cal13.mocha");
  EXPECT_TRUE(contains(r.output, "style strength 1.30 (ncm), 1.00 (nn)")) << r.output;
  for (const auto& [out, flags] : {std::pair{"/o-auto.bvh", ""}, std::pair{"/o-13.bvh", " --style-strength 1.3"}, std::pair{"/o-1.bvh", " --style-strength 1"}}) {
    r = run("characterize " + toyInput(dir, 30, 20) + " -q --model " + dir + "/cal13.mocha --character proud -o " + dir + out + flags);
    ASSERT_EQ(r.code, 0) << r.output;
  }
  EXPECT_EQ(readFile(dir + "/o-auto.bvh"), readFile(dir + "/o-13.bvh"));
  EXPECT_NE(readFile(dir + "/o-auto.bvh"), readFile(dir + "/o-1.bvh"));
  for (const std::string bad : {"1.3", "ncm=9", "oracle=1", "ncm=auto"}) {
    r = calibrate("/cal-bad.mocha", " --style-strength " + bad);
    EXPECT_EQ(r.code, 1) << bad << ": " << r.output;
    EXPECT_TRUE(contains(r.output, "--style-strength")) << r.output;
    EXPECT_FALSE(std::filesystem::exists(dir + "/cal-bad.mocha"));
  }
  r = calibrate("/toy.mdc", "");
  EXPECT_EQ(r.code, 1) << r.output;  // would overwrite its input
  r = calibrate("/cal2.mocha", " --methods oracle");
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_TRUE(contains(r.output, "--methods must be ncm and/or nn")) << r.output;
  // A stage-1 run with snapshots, measured while it trains: the reconstruction rung into a
  // quality curve, plotted against the hours trained.
  r = run("train stage1 -q --data " + dir + "/toy.mdc -o " + dir + "/s1snap --steps 2 --batch 2 --threads 1 --validate-every 1 --snapshots --lr-warmup 1");
  ASSERT_EQ(r.code, 0) << r.output;
  for (const char* snap : {"/s1snap/snapshots/stage1-00000001.mocha", "/s1snap/snapshots/stage1-00000002.mocha"}) {
    ASSERT_TRUE(std::filesystem::exists(dir + snap)) << snap;
    r = run("eval -q --model " + dir + snap + " --data " + dir + "/toy.mdc --rungs reconstruction --style-classifier " + dir +
            "/cls/style.mcl --content-classifier " + dir + "/cls/content.mcl -o " + dir + "/eval-snap --stride 8 --threads 1 --curve " + dir +
            "/quality.csv");
    ASSERT_EQ(r.code, 0) << r.output;
  }
  const std::string curve = readFile(dir + "/quality.csv");
  EXPECT_EQ(curve.rfind("step,hours,truth_sra1,", 0), 0u) << curve;
  EXPECT_TRUE(contains(curve, "\n1,")) << curve;
  EXPECT_TRUE(contains(curve, "\n2,")) << curve;
  r = run("plot -o " + dir + "/q.svg --y reconstruction_sra1 run=" + dir + "/quality.csv val=" + dir + "/s1snap/validation.csv");
  EXPECT_EQ(r.code, 1) << r.output;  // validation.csv has no such column: named
  EXPECT_TRUE(contains(r.output, "validation.csv: no column 'reconstruction_sra1'")) << r.output;
  EXPECT_FALSE(std::filesystem::exists(dir + "/q.svg"));
  r = run("plot -o " + dir + "/q.svg --y reconstruction_sra1 --y-scale 100 run=" + dir + "/quality.csv");
  EXPECT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(readFile(dir + "/q.svg"), ">run<"));
  r = run("eval -q --model " + dir + "/s1snap/stage1.mocha --data " + dir + "/toy.mdc --rungs reconstruction,matching --style-classifier " + dir +
          "/cls/style.mcl --content-classifier " + dir + "/cls/content.mcl -o " + dir + "/eval-s1");
  EXPECT_EQ(r.code, 1) << r.output;  // the matching rungs need characters
  EXPECT_TRUE(contains(r.output, "has no character")) << r.output;
  r = run("eval -q --model " + dir + "/s1snap/stage1.mocha --data " + dir + "/toy.mdc --rungs recon --style-classifier " + dir +
          "/cls/style.mcl --content-classifier " + dir + "/cls/content.mcl -o " + dir + "/eval-s1");
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_TRUE(contains(r.output, "--rungs: 'recon' is not a rung")) << r.output;
  r = run("eval -q --model " + dir + "/s2/model.mocha --data " + dir + "/toy.mdc --style-classifier " + dir + "/cls/content.mcl --content-classifier " +
          dir + "/cls/content.mcl -o " + dir + "/eval2");
  EXPECT_EQ(r.code, 1);
  EXPECT_TRUE(contains(r.output, "give a style and a content classifier")) << r.output;
  // Stage 2 on a model whose profile the cache does not use is refused.
  r = run("train stage2 -q --data " + dir + "/toy.mdc --model " + dir + "/missing.mocha --character proud -o " + dir + "/s3");
  EXPECT_EQ(r.code, 1);
  EXPECT_TRUE(contains(r.output, "missing.mocha")) << r.output;

  // The decoder fine-tuned with the style loss on the bundle's frozen encoder, then the bundle's
  // characters put on it: no stage 2 again.
  const std::string ft = "train stage1 -q --data " + dir + "/toy.mdc --steps 2 --batch 2 --threads 1 --validate-every 0 --init " + dir +
                         "/s2/model.mocha ";
  r = run(ft + "-o " + dir + "/ft --freeze-encoder --pairs same-content --style-target window --lambda-style 2");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(readFile(dir + "/ft/losses.csv"), "style")) << readFile(dir + "/ft/losses.csv");
  r = run("model rebase " + dir + "/s2/model.mocha --generator " + dir + "/ft/stage1.mocha -o " + dir + "/rebased.mocha");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, "2 characters on the generator of")) << r.output;
  r = run("characterize " + toyInput(dir, 30, 20) + " -q --model " + dir + "/rebased.mocha --character proud -o " + dir + "/o2.bvh");
  EXPECT_EQ(r.code, 0) << r.output;
  // Another stage 1 (other initial weights): the bundle's matchers would read features they never saw.
  r = run("train stage1 -q --data " + dir + "/toy.mdc -o " + dir + "/other --steps 1 --batch 2 --threads 1 --validate-every 0 --seed 9");
  ASSERT_EQ(r.code, 0) << r.output;
  r = run("model rebase " + dir + "/s2/model.mocha --generator " + dir + "/other/stage1.mocha -o " + dir + "/bad.mocha");
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_TRUE(contains(r.output, "its encoder differs")) << r.output;
  EXPECT_FALSE(std::filesystem::exists(dir + "/bad.mocha"));
  // A matcher trained on from its own weights (--init), then put back into the bundle in place of
  // its first run's; a bundle of other stage-1 weights is refused by both.
  r = run("train stage2 -q --data " + dir + "/toy.mdc --model " + dir + "/s2/model.mocha --init " + dir +
          "/s2/model.mocha --character proud -o " + dir + "/more --steps 9 --batch 2 --threads 1 --validate-every 0");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, "starting from its matcher in")) << r.output;
  r = run("model merge " + dir + "/s2/model.mocha --from " + dir + "/more/model.mocha --characters proud -o " + dir + "/merged.mocha");
  ASSERT_EQ(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, "merged.mocha: 2 characters")) << r.output;
  {
    const ModelBundle merged = readModelBundle(dir + "/merged.mocha"), more = readModelBundle(dir + "/more/model.mocha"),
                      first = readModelBundle(dir + "/s2/model.mocha");
    EXPECT_EQ(merged.sections.at("character/proud"), more.sections.at("character/proud"));
    EXPECT_NE(merged.sections.at("character/proud"), first.sections.at("character/proud"));
    EXPECT_EQ(merged.sections.at("character/normal"), first.sections.at("character/normal"));
    EXPECT_TRUE(contains(merged.characters.at("proud"), "\"init\"")) << merged.characters.at("proud");
  }
  r = run("model merge " + dir + "/s2/model.mocha --from " + dir + "/rebased.mocha -o " + dir + "/bad.mocha");
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_TRUE(contains(r.output, "rebased.mocha: its generator is not the base bundle's")) << r.output;
  EXPECT_FALSE(std::filesystem::exists(dir + "/bad.mocha"));
  r = run("train stage2 -q --data " + dir + "/toy.mdc --model " + dir + "/other/stage1.mocha --init " + dir +
          "/s2/model.mocha --character proud -o " + dir + "/more2 --steps 9 --batch 2 --threads 1");
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_TRUE(contains(r.output, "its generator is not --model's")) << r.output;
  r = run(ft + "-o " + dir + "/ft2 --lambda-style 2 --style-target window");
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_TRUE(contains(r.output, "add --pairs same-content")) << r.output;
  r = run(ft + "-o " + dir + "/ft3 --config paper");
  EXPECT_NE(r.code, 0) << r.output;
  EXPECT_TRUE(contains(r.output, "excludes")) << r.output;
  r = run("train stage1 -q --data " + dir + "/toy.mdc -o " + dir + "/ft4 --steps 2 --freeze-encoder");
  EXPECT_EQ(r.code, 1) << r.output;
  EXPECT_TRUE(contains(r.output, "give --init MODEL")) << r.output;
}

}  // namespace
}  // namespace mocha
