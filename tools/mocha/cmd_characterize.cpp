// mocha characterize / characters / demo: the runtime's main job from the command line.
#include <torch/torch.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/core/motion_ops.h"
#include "mocha/data/dataset.h"
#include "mocha/data/progress.h"
#include "mocha/format/bvh.h"
#include "mocha/format/network_motion.h"
#include "mocha/runtime/characterizer.h"
#include "mocha/view/page.h"
#include "characterizer_flags.h"
#include "commands.h"
#include "options.h"

namespace mocha::cli {

namespace fs = std::filesystem;

namespace {

struct CharacterizeArgs {
  std::string input, model, character, output, units = "auto", rig = outputRigName(OutputRig::Character), map_file;
  CharacterizerFlags flags;
  bool quiet = false, view = false, keep_proportions = InputRigOptions{}.keep_proportions;
  int threads = 1;
};

// The viewer page written beside an output BVH: OUT.html for OUT.bvh.
std::string pageBeside(const std::string& bvh_path) { return fs::path(bvh_path).replace_extension(".html").string(); }

// Reads the input on the model's network joints at its own rate (the characterizer adapts to
// it, as to a live stream's): by the model's profile where it fits, else by humanoid roles.
ModelInput loadInput(const std::string& path, const ModelBundle& model, const std::string& units, const std::string& map_file = "") {
  BvhUnits u;
  if (!parseUnits(units, u)) fail("--units: '" + units + "' is not one of auto, m, cm, mm, inch, cmu or a number of metres per unit");
  ModelInputOptions o;
  o.metres_per_unit = u.metres_per_unit;
  if (!map_file.empty()) o.humanoid = HumanoidMapOptions::load(map_file);
  return loadModelInput(path, model, o);
}

// What characterizeFile did: frames characterized (one push() each, at the input's rate) and
// the time they took.
struct CharacterizeRun {
  int frames = 0;
  double seconds = 0, fps = 0, model_fps = 0, amplitude_gain = 1, stride_gain = 1;
  std::string input_how;  // how the input reached the model's joints
  std::string timing() const {
    char buf[200];
    std::snprintf(buf, sizeof buf, "%.3g Hz into the model's %.3g fps, %.1f ms a frame", fps, model_fps, 1000.0 * seconds / std::max(1, frames));
    return buf;
  }
};

// Characterizes `input` into `out_path`.
CharacterizeRun characterizeFile(const std::string& input, const ModelBundle& model, const CharacterizeArgs& a, const std::string& out_path) {
  OutputRig rig;
  if (!parseOutputRig(a.rig, rig)) fail("--rig must be 'character' (the character's skeleton) or 'input' (the input's own), not '" + a.rig + "'");
  const ModelInput in = loadInput(input, model, a.units, a.map_file);
  const Motion& src = in.net;
  CharacterizerOptions o = characterizerOptions(a.flags, a.character);
  o.stream_fps = src.fps();
  Characterizer ch(model, o);
  const auto t0 = std::chrono::steady_clock::now();
  ProgressBar bar(a.character, src.frames, !a.quiet);
  Motion out = ch.run(src, [&bar] { bar.add(); });  // the streaming push(), one frame at a time
  bar.finish();
  CharacterizeRun run;
  run.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  run.frames = out.frames;
  run.fps = ch.streamFps();
  run.model_fps = ch.fps();
  run.input_how = in.how();
  run.amplitude_gain = ch.amplitudeGain();
  run.stride_gain = ch.strideGain();
  if (rig == OutputRig::Input) {
    InputRigOptions ro;
    ro.keep_proportions = a.keep_proportions;
    ro.foot_ik = o.foot_ik;  // the feet locked again on the input's own legs, as the characterizer did
    ro.foot = o.foot;
    ro.planted_root = o.root == RootScaling::Feet;  // the legs carry the body on the input's rig too
    ro.planted = o.planted;
    BvhWriteOptions wo;
    wo.metres_per_unit = in.clip.units.metres_per_unit;  // the input's units and channels
    writeBvh(out_path, onInputRig(out, model, in, ro), &in.clip.channels, wo);
  } else {
    writeBvh(out_path, out, nullptr);
  }
  return run;
}

void characterize(const CharacterizeArgs& a) {
  torch::set_num_threads(std::max(1, a.threads));
  const std::string model_path = a.model.empty() ? defaultModel() : a.model;
  refuseOverwritingInput(a.output, "-o", a.input);
  refuseOverwritingInput(a.output, "-o", model_path);
  const ModelBundle model = readModelBundle(model_path);
  const std::string page = a.view ? pageBeside(a.output) : "";
  if (a.view) {
    if (page == a.output) fail("--view: the output '" + a.output + "' would be the page itself; give the output a .bvh name");
    for (const std::string& input : {a.input, model_path}) refuseOverwritingInput(page, "--view", input);
    checkWritable(page);
  }
  checkWritable(a.output);  // a bad output path fails before the work, leaving nothing behind
  const CharacterizeRun run = characterizeFile(a.input, model, a, a.output);
  char gain[96] = "";
  if (run.amplitude_gain != 1) std::snprintf(gain, sizeof gain, ", amplitude x%.2f", run.amplitude_gain);
  if (run.stride_gain != 1) std::snprintf(gain + std::strlen(gain), sizeof gain - std::strlen(gain), ", stride x%.2f", run.stride_gain);
  std::printf("%s -> %s: %d frames as '%s' (%s%s%s; input by %s; on the %s's rig); %s\n", a.input.c_str(), a.output.c_str(), run.frames,
              a.character.c_str(), a.flags.method.c_str(), a.flags.foot_ik ? ", foot IK" : "", gain, run.input_how.c_str(), a.rig.c_str(),
              run.timing().c_str());
  if (a.view) {
    ViewerOptions vo;
    vo.title = "mocha: " + fs::path(a.input).filename().string() + " as " + a.character;
    BvhUnits u;
    parseUnits(a.units, u);  // checked when the input was read
    writeViewerPage(page, {loadViewerMotion(a.input, "source", u.metres_per_unit), loadViewerMotion(a.output, a.character)}, vo);
    std::printf("viewer page: %s (open it in a browser)\n", page.c_str());
  }
}

void characters(const std::string& model_arg) {
  const std::string path = model_arg.empty() ? defaultModel() : model_arg;
  const ModelBundle model = readModelBundle(path);
  const auto list = listCharacters(model);
  const double floor = modelFloor(model);
  char floor_text[64] = "";
  if (std::isfinite(floor)) std::snprintf(floor_text, sizeof floor_text, ", its data's floor %.3f m", floor);
  std::printf("%s: %zu character(s), profile %s, %g fps, window %d%s\n", path.c_str(), list.size(), model.profile.name.c_str(),
              model.features.fps, model.features.window, floor_text);
  if (list.empty()) std::printf("  (none: add one with 'mocha train stage2 --add-to %s')\n", path.c_str());
  for (const auto& c : list) {
    // Size: total bone length against the model's training skeleton.
    auto bones = [](const Skeleton& sk) {
      double sum = 0;
      for (int k = 1; k < sk.size(); ++k) sum += length(sk.offsets[k]);
      return sum;
    };
    const double size = bones(c.skeleton) / std::max(1e-9, bones(model.skeleton));
    std::printf("  %-12s %-34s %s%s  (bones %.2fx the training skeleton's)\n", c.name.c_str(), c.source_clips.c_str(),
                c.proportions.empty() ? "original proportions" : "proportions: ", c.proportions.c_str(), size);
    if (!c.description.empty()) std::printf("  %-12s %s\n", "", c.description.c_str());
    const std::string& meta = model.characters.at(c.name);
    const double ncm = calibratedAmplitudeGain(meta, MatchMethod::Ncm), nn = calibratedAmplitudeGain(meta, MatchMethod::NearestNeighbour);
    const double s_ncm = calibratedStyleStrength(meta, MatchMethod::Ncm), s_nn = calibratedStyleStrength(meta, MatchMethod::NearestNeighbour);
    const double l_ncm = calibratedStrideGain(meta, MatchMethod::Ncm), l_nn = calibratedStrideGain(meta, MatchMethod::NearestNeighbour);
    if (ncm != 1 || nn != 1 || s_ncm != 1 || s_nn != 1 || l_ncm != 1 || l_nn != 1)
      std::printf("  %-12s amplitude gain x%.2f (ncm), x%.2f (nn); stride gain x%.2f (ncm), x%.2f (nn); style strength %.2f (ncm), %.2f (nn): "
                  "'mocha model calibrate'\n",
                  "", ncm, nn, l_ncm, l_nn, s_ncm, s_nn);
  }
}

struct DemoArgs {
  std::string model, clip, out = "mocha-demo", method = matchMethodName(CharacterizerOptions{}.method);
  bool quiet = false;
};

// The user's clip, else a neutral walk of ../shared/datasets/bandai-namco-1; when neither exists,
// says how to get the public dataset.
std::string findDemoClip(const std::string& given) {
  const std::string p = given.empty() ? resolveDatasetPath("bandai-namco-1") + "/data/dataset-1_walk_normal_001.bvh" : given;
  if (fs::exists(p)) return p;
  fail("no demo clip: " + p + " does not exist.\n"
       "  Give one with --clip FILE (any BVH whose skeleton fits the model's profile), or get the public\n"
       "  Bandai-Namco Research Motion dataset (CC BY-NC 4.0) from\n"
       "  https://github.com/BandaiNamcoResearchInc/Bandai-Namco-Research-Motiondataset and put its\n"
       "  'dataset/Bandai-Namco-Research-Motiondataset-1' folder at ../shared/datasets/bandai-namco-1\n"
       "  (or set MOCHA_DATASETS to the folder that holds it).");
}

void demo(const DemoArgs& a) {
  torch::set_num_threads(1);
  const std::string model_path = a.model.empty() ? defaultModel() : a.model;
  const ModelBundle model = readModelBundle(model_path);
  const std::string clip = findDemoClip(a.clip);
  const auto list = listCharacters(model);
  if (list.empty()) fail(model_path + ": the model has no characters");
  std::error_code ec;
  fs::create_directories(a.out, ec);
  if (ec) fail(a.out + ": cannot create the output folder (" + ec.message() + ")");
  std::printf("demo: %s into %zu character(s) of %s, BVH files in %s/\n", clip.c_str(), list.size(), model_path.c_str(), a.out.c_str());
  std::vector<ViewerMotion> shown;
  {
    // The source itself on the model's skeleton, for side-by-side viewing.
    const Motion src = loadInput(clip, model, "auto").net;
    refuseOverwritingInput(a.out + "/source.bvh", "-o", clip);
    writeBvh(a.out + "/source.bvh", src, nullptr);
    shown.push_back(loadViewerMotion(a.out + "/source.bvh", "source"));
  }
  if (list.size() + 1 > size_t(kMaxViewerMotions))
    std::printf("  (the viewer page shows the source and the first %d characters)\n", kMaxViewerMotions - 1);
  for (const auto& c : list) {
    CharacterizeArgs ca;
    ca.character = c.name;
    ca.flags.method = a.method;
    ca.quiet = a.quiet;
    const std::string out = a.out + "/" + c.name + ".bvh";
    refuseOverwritingInput(out, "-o", clip);
    const CharacterizeRun run = characterizeFile(clip, model, ca, out);
    std::printf("  %-12s %s (%d frames; %s)\n", c.name.c_str(), out.c_str(), run.frames, run.timing().c_str());
    if (shown.size() < size_t(kMaxViewerMotions)) shown.push_back(loadViewerMotion(out, c.name));
  }
  ViewerOptions vo;
  vo.title = "mocha demo: " + fs::path(clip).filename().string();
  const std::string page = a.out + "/index.html";
  writeViewerPage(page, shown, vo);
  std::printf("open %s in a browser to see them side by side (or the BVH files in Blender: File > Import > Motion Capture (.bvh))\n",
              page.c_str());
}

}  // namespace

void addCharacterizeCommands(CLI::App& app) {
  auto a = std::make_shared<CharacterizeArgs>();
  auto* c = app.add_subcommand("characterize", "Turn a neutral BVH motion into a character's style and proportions");
  c->add_option("input", a->input, "Input BVH: any humanoid skeleton (CMU, Mixamo, Unreal, Unity, Rokoko, Xsens, Rigify, Bandai, ...), any frame rate")->required();
  c->add_option("--model", a->model, "Model bundle (default: the shipped models/mocha-cpu.mocha)");
  c->add_option("--character", a->character, "Target character (see 'mocha characters')")->required();
  c->add_option("-o,--out", a->output, "Output BVH")->required();
  addCharacterizerFlags(c, a->flags);
  c->add_option("--rig", a->rig, "Output skeleton: character (the character's joints and proportions) or input (the input's own joints and channels)")->capture_default_str();
  c->add_flag("--keep-proportions", a->keep_proportions, "With --rig input: keep the input's bone lengths instead of the character's proportions");
  c->add_option("--map", a->map_file, "Humanoid roles for an input skeleton whose names are not found: JSON {\"roles\": {\"left_hand\": \"JointName\", ...}} (see 'mocha bvh info --map')");
  c->add_option("--units", a->units, "Input units: auto, m, cm, mm, inch, cmu or metres per unit")->capture_default_str();
  c->add_option("--threads", a->threads, "CPU threads")->capture_default_str()->check(WholeIn(1, 256));
  c->add_flag("--view", a->view, "Also write a viewer page beside the output (OUT.html: the source and the output side by side)");
  c->add_flag("-q,--quiet", a->quiet, "No progress bar");
  c->callback([a] { characterize(*a); });

  auto model = std::make_shared<std::string>();
  auto* l = app.add_subcommand("characters", "List a model's characters with their source clips and proportions");
  l->add_option("--model", *model, "Model bundle (default: the shipped model)");
  l->callback([model] { characters(*model); });

  auto d = std::make_shared<DemoArgs>();
  auto* dm = app.add_subcommand("demo", "Characterize a neutral clip into every character of the shipped model");
  dm->add_option("--model", d->model, "Model bundle (default: the shipped model)");
  dm->add_option("--clip", d->clip, "Input BVH (default: a neutral walk of ../shared/datasets/bandai-namco-1)");
  dm->add_option("-o,--out", d->out, "Output folder")->capture_default_str();
  dm->add_option("--method", d->method, "ncm or nn")->capture_default_str();
  dm->add_flag("-q,--quiet", d->quiet, "No progress bars");
  dm->callback([d] { demo(*d); });
}

}  // namespace mocha::cli
