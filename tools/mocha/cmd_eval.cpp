// mocha eval: the paper's Table 1 protocol on a dataset cache (see eval/evaluate.h).
#include <torch/torch.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <thread>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/eval/evaluate.h"
#include "characterizer_flags.h"
#include "commands.h"
#include "options.h"

namespace mocha::cli {

namespace {

struct EvalArgs {
  std::string model, data, out, style, content, source_style = "normal", curve;
  std::vector<std::string> ablations;  // NAME=BUNDLE
  std::vector<std::string> characters;
  std::vector<std::string> rungs = {"reconstruction", "oracle", "matching"};
  int max_clips = 12, stride = 30, threads = 0, context_points = 150;
  uint64_t seed = 1777;
  bool quiet = false, no_nn = false;
  std::vector<std::string> nn_databases;  // empty = the library's default
  std::string amplitude = "auto", stride_gain = "auto", style_strength = "auto", foot_contacts = footContactsName(FootIkOptions{}.contacts);
  std::string root = rootScalingName(CharacterizerOptions{}.root);
  eval::EvalOptions lib;    // options bound to flags directly (their defaults are the library's)
};

void runEval(const EvalArgs& a, const std::string& command) {
  torch::set_num_threads(a.threads > 0 ? a.threads : int(std::max(1u, std::thread::hardware_concurrency())));
  eval::EvalOptions o = a.lib;
  if (!a.nn_databases.empty()) {
    o.nn_databases.clear();
    for (const std::string& name : a.nn_databases) {
      eval::NnDatabase d;
      if (!eval::parseNnDatabase(name, d)) fail("--nn-database must be training, bundle or reference (comma-separated), not '" + name + "'");
      if (std::find(o.nn_databases.begin(), o.nn_databases.end(), d) == o.nn_databases.end()) o.nn_databases.push_back(d);
    }
  }
  o.amplitude_gain = parseAmplitudeGain(a.amplitude);
  o.stride_gain = parseStrideGain(a.stride_gain);
  o.style_strength = parseStyleStrength(a.style_strength);
  o.foot.contacts = parseFootContactsFlag(a.foot_contacts);
  o.root = parseRootFlag(a.root);
  o.models.push_back({"MOCHA", a.model, !a.no_nn});
  for (const std::string& s : a.ablations) {
    const size_t eq = s.find('=');
    if (eq == std::string::npos || eq == 0 || eq + 1 == s.size()) fail("--ablation must be NAME=BUNDLE, not '" + s + "'");
    o.models.push_back({s.substr(0, eq), s.substr(eq + 1), false});
  }
  o.characters = a.characters;
  o.reconstruction_rung = o.oracle_rung = o.matching_rungs = false;
  for (const std::string& r : a.rungs) {
    if (r == "reconstruction") o.reconstruction_rung = true;
    else if (r == "oracle") o.oracle_rung = true;
    else if (r == "matching") o.matching_rungs = true;
    else fail("--rungs: '" + r + "' is not a rung (reconstruction, oracle, matching)");
  }
  if (!o.matching_rungs && !a.ablations.empty()) fail("--ablation: ablation models are matching rungs; add 'matching' to --rungs");
  o.source_style = a.source_style;
  o.max_clips = a.max_clips;
  o.window_stride = a.stride;
  o.context_points = a.context_points;
  o.seed = a.seed;
  o.progress = !a.quiet;
  std::error_code ec;
  std::filesystem::create_directories(a.out, ec);
  if (ec) fail(a.out + ": cannot create the output folder (" + ec.message() + ")");
  for (const char* name : {"report.md", "report.json", "context.svg"})
    for (const std::string& input : {a.model, a.data, a.style, a.content}) refuseOverwritingInput(a.out + "/" + name, "-o", input);
  if (!a.curve.empty())
    for (const std::string& input : {a.model, a.data, a.style, a.content}) refuseOverwritingInput(a.curve, "--curve", input);
  const DatasetCache cache = readDatasetCache(a.data);
  eval::Classifier style = eval::readClassifier(a.style), content = eval::readClassifier(a.content);
  const eval::EvalReport r = eval::evaluate(cache, style, content, o);
  eval::writeReport(a.out, r, o, command);
  if (!a.curve.empty()) eval::appendQualityCurve(a.curve, r);
  std::printf("%-40s %8s %8s %8s %8s %8s\n", "method", "FMD", "SRA@1", "CRA@1", "skate", "jerk");
  for (const auto& row : r.rows)
    std::printf("%-40s %8.2f %8.3f %8.3f %8.3f %8.0f\n", row.method.c_str(), row.fmd, row.sra1, row.cra1, row.skate, row.jerk);
  std::printf("report: %s/report.md, %s/report.json%s (%.1f min)\n", a.out.c_str(), a.out.c_str(),
              r.context.xy.empty() ? "" : (", " + a.out + "/context.svg").c_str(), r.seconds / 60.0);
}

}  // namespace

void addEvalCommands(CLI::App& app) {
  auto a = std::make_shared<EvalArgs>();
  auto* e = app.add_subcommand("eval", "Evaluate a model: FMD, style and content recognition, plausibility (paper Table 1)");
  e->add_option("--model", a->model, "Model bundle (with characters, unless --rungs leaves out matching: then a stage-1 model will do)")->required();
  e->add_option("--data", a->data, "Dataset cache (its test split gives sources and real windows)")->required();
  e->add_option("--style-classifier", a->style, "Style classifier ('mocha train classifier --label style')")->required();
  e->add_option("--content-classifier", a->content, "Content classifier ('mocha train classifier --label content')")->required();
  e->add_option("-o,--out", a->out, "Output folder for report.md, report.json and context.svg")->required();
  e->add_option("--ablation", a->ablations, "NAME=BUNDLE: another model as its own row (repeatable)");
  e->add_option("--characters", a->characters, "Target characters, comma-separated (default: every character of --model); every model must hold them")
      ->delimiter(',');
  e->add_option("--source-style", a->source_style, "Style of the source clips")->capture_default_str();
  e->add_option("--max-clips", a->max_clips, "Source clips at most")->capture_default_str()->check(WholeIn(1, 1000000));
  e->add_option("--sources", a->lib.source_files,
                "Source BVH files instead of the cache's --source-style clips, as [CONTENT=]FILE (any humanoid skeleton, retargeted as characterize does; CONTENT labels the CRA)");
  e->add_option("--stride", a->stride, "Frames between evaluated windows")->capture_default_str()->check(WholeIn(1, 1000000));
  e->add_option("--context-points", a->context_points, "Real windows per character in the context plot (0 = no plot)")
      ->capture_default_str()
      ->check(WholeIn(0, 2000));
  e->add_option("--seed", a->seed, "Seed of the matcher's sampling")->capture_default_str()->check(Seed());
  e->add_option("--root", a->root, std::string(kRootFlagHelp) + ", for every characterized row as 'mocha characterize --root'")->capture_default_str();
  e->add_flag("--foot-ik,!--no-foot-ik", a->lib.foot_ik, "Every characterized row with foot IK, as 'mocha characterize' does by default (--no-foot-ik: without, as --no-foot-ik there)");
  e->add_option("--foot-contacts", a->foot_contacts, "Which feet foot IK locks, as 'mocha characterize --foot-contacts': output, source or either")
      ->capture_default_str();
  e->add_option("--amplitude", a->amplitude,
                "The matching rows' amplitude gain, as 'mocha characterize --amplitude': auto (each character's calibrated one), off, or a gain from 0.25 to 4")
      ->capture_default_str();
  e->add_option("--stride-gain", a->stride_gain, std::string("The matching rows' stride gain, as 'mocha characterize --stride-gain': ") + kStrideGainFlagHelp)
      ->capture_default_str();
  e->add_option("--style-strength", a->style_strength,
                "The matching rows' style strength, as 'mocha characterize --style-strength': auto (each method's own, "
                "defaultStyleStrength) or a factor from 0 to 3")
      ->capture_default_str();
  e->add_flag("--deterministic", a->lib.deterministic, "The matcher decodes its prior's mean instead of sampling it");
  e->add_option("--threads", a->threads, "CPU threads (0 = all cores)")->capture_default_str()->check(WholeIn(0, 256));
  e->add_option("--smooth", a->lib.smoothing.halflife, "The characterizer's output smoothing half-life in seconds (0 = off)")
      ->capture_default_str()
      ->check(RealIn(0, 2));
  e->add_option("--rungs", a->rungs,
                "The ladder's rungs besides the ground truth, comma-separated: reconstruction, oracle, matching (the nearest "
                "neighbour, the matcher, the ablations); without matching the model need hold no character (a stage-1 model)")
      ->delimiter(',')
      ->capture_default_str();
  e->add_option("--curve", a->curve,
                "Append this evaluation as a row (step, hours trained, each rung's figures) to a quality-curve CSV "
                "(for 'mocha plot'); step and hours come from a training snapshot ('mocha train stage1 --snapshots')");
  e->add_flag("--no-nn", a->no_nn, "Leave out the nearest-neighbour baseline row");
  e->add_option("--nn-database", a->nn_databases,
                std::string("What the nearest-neighbour baseline searches, one row each (comma-separated): 'training' (each target's "
                            "whole training split), 'bundle' (the model's small database, as 'mocha characterize --method nn'), "
                            "'reference' (per source, the target's training clips of the source's content: the paper's comparison "
                            "gives the baseline a reference of the most similar action); default: ") +
                    [&] {
                      std::string l;
                      for (eval::NnDatabase d : a->lib.nn_databases) l += (l.empty() ? "" : ",") + std::string(eval::nnDatabaseName(d));
                      return l;
                    }())
      ->delimiter(',');
  e->add_option("--nn-stride", a->lib.nn_database_stride, "Frames between the training-split windows the nearest-neighbour baseline searches")
      ->capture_default_str()
      ->check(WholeIn(1, 1000));
  e->add_flag("-q,--quiet", a->quiet, "No progress bar");
  e->callback([a, e] {
    std::string command = "mocha eval";
    for (const auto& opt : e->get_options())
      for (const auto& v : opt->results()) command += " " + opt->get_name() + " " + v;
    runEval(*a, command);
  });
}

}  // namespace mocha::cli
