#include <torch/torch.h>

#include <cstdio>
#include <memory>
#include <thread>

#include <nlohmann/json.hpp>

#include "commands.h"
#include "mocha/offline/train/stage1.h"
#include "mocha/runtime/error.h"

namespace mocha::cli {

namespace {

struct Stage1Args {
  std::string data, out, config = "cpu", context = "code", negatives = "minibatch", pairs = "different", device = "auto";
  int64_t steps = 6000, stop_after = 0;
  int batch = 16, threads = 0, checkpoint_every = 250, validate_every = 1000, log_every = 10;
  double lr = 1e-4;
  uint64_t seed = 1777;
  bool normalize_6d = false;
  bool resume = false, no_adain = false, no_contrastive = false, sum_pairs = false, quiet = false;
};

void stage1(const Stage1Args& a) {
  // libtorch's default can be a single thread; use every core unless told otherwise.
  torch::set_num_threads(a.threads > 0 ? a.threads : int(std::max(1u, std::thread::hardware_concurrency())));
  train::Stage1Options o;
  o.generator = nn::GeneratorOptions::preset(a.config);
  if (a.context == "paper") o.generator.context = nn::ContextMapping::MlpInstanceNorm;
  else if (a.context != "code") fail("--context must be 'code' or 'paper'");
  o.generator.adain = !a.no_adain;
  o.normalize_6d = a.normalize_6d;
  if (a.no_contrastive) o.lambda_ctr = 0;
  if (a.negatives == "same-motion") o.negatives = train::NceNegatives::SameMotion;
  else if (a.negatives != "minibatch") fail("--negatives must be 'minibatch' (reference) or 'same-motion' (paper)");
  if (a.pairs == "independent") o.sampling = train::PairSampling::Independent;
  else if (a.pairs != "different") fail("--pairs must be 'different' (paper) or 'independent' (reference)");
  o.average_pairs = !a.sum_pairs;
  o.batch = a.batch;
  o.projector_dim = o.projector_hidden = 1024;
  const DatasetCache cache = readDatasetCache(a.data);
  o.generator.window = cache.features.window;
  train::Stage1Data data(cache, o);
  train::Stage1Task task(data, o);
  train::TrainerOptions t;
  t.out_dir = a.out;
  t.steps = a.steps;
  t.lr = a.lr;
  t.seed = a.seed;
  t.device = a.device;
  t.resume = a.resume;
  t.checkpoint_every = a.checkpoint_every;
  t.validate_every = a.validate_every;
  t.log_every = a.log_every;
  t.progress = !a.quiet;
  t.stop_after = a.stop_after;
  std::printf("stage 1: %zu training windows, %zu validation windows, %lld generator parameters, config %s, batch %d, %lld steps\n",
              data.train().size(), data.validation().size(), nn::countParameters(*task.generator()).total(), a.config.c_str(),
              a.batch, (long long)a.steps);
  train::TrainResult r = train::Trainer(t).run(task);
  std::printf("%s after %lld steps (%.0f s): ", r.interrupted ? "interrupted" : "done", (long long)r.steps_done, r.seconds);
  for (const auto& [k, v] : r.last_losses) std::printf("%s %.4g  ", k.c_str(), v);
  for (const auto& [k, v] : r.last_validation) std::printf("%s %.3f  ", k.c_str(), v);
  std::printf("\ncheckpoint, losses.csv, validation.csv and losses.svg in %s%s\n", a.out.c_str(),
              r.interrupted ? " (continue with --resume)" : "");
  if (!r.interrupted && r.steps_done == a.steps) {
    nlohmann::json meta = {{"stage1", {{"data", a.data}, {"config", a.config}, {"steps", a.steps}, {"batch", a.batch}, {"lr", a.lr},
                                       {"seed", a.seed}, {"context", a.context}, {"pairs", a.pairs}, {"negatives", a.negatives},
                                       {"adain", !a.no_adain}, {"normalize_6d", a.normalize_6d}, {"contrastive", !a.no_contrastive}, {"validation", r.last_validation}}}};
    const std::string model = a.out + "/stage1.mocha";
    train::exportStage1Bundle(model, task, cache, o, meta.dump());
    std::printf("model: %s\n", model.c_str());
  }
}

}  // namespace

void addTrainCommands(CLI::App& app) {
  auto* tr = app.add_subcommand("train", "Train the networks");
  tr->require_subcommand(1);
  auto a = std::make_shared<Stage1Args>();
  auto* s = tr->add_subcommand("stage1", "Stage 1: encoder, context mapping and characterizer (identity, cycle, contrastive losses)");
  s->add_option("--data", a->data, "Dataset cache from 'mocha dataset build'")->required();
  s->add_option("-o,--out", a->out, "Output folder (checkpoint, loss logs, plot)")->required();
  s->add_option("--config", a->config, "Network configuration: cpu or paper")->capture_default_str();
  s->add_option("--steps", a->steps, "Optimisation steps")->capture_default_str()->check(CLI::PositiveNumber);
  s->add_option("--batch", a->batch, "Windows per batch")->capture_default_str()->check(CLI::Range(2, 4096));
  s->add_option("--lr", a->lr, "AdamW learning rate (x0.1 after 80% of the steps)")->capture_default_str()->check(CLI::PositiveNumber);
  s->add_option("--seed", a->seed, "Random seed")->capture_default_str();
  s->add_option("--device", a->device, "auto, cpu or cuda")->capture_default_str();
  s->add_option("--threads", a->threads, "CPU threads for libtorch (0 = all cores)")->capture_default_str()->check(CLI::Range(0, 256));
  s->add_option("--context", a->context, "Context mapping: code (instance norm, reference) or paper (MLP + instance norm)")->capture_default_str();
  s->add_option("--negatives", a->negatives, "Contrastive negatives: minibatch (reference) or same-motion (paper)")->capture_default_str();
  s->add_option("--pairs", a->pairs, "Source/character windows: different (characters, paper) or independent (reference)")->capture_default_str();
  s->add_flag("--normalize-6d", a->normalize_6d, "Normalise the predicted 6D's first column in the losses' FK (the reference does not)");
  s->add_flag("--no-adain", a->no_adain, "Ablation: without AdaIN");
  s->add_flag("--no-contrastive", a->no_contrastive, "Ablation: without the contrastive loss");
  s->add_flag("--sum-pairs", a->sum_pairs, "Sum the two identity (and cycle) terms as the paper, instead of averaging as the reference");
  s->add_option("--checkpoint-every", a->checkpoint_every, "Steps between checkpoints")->capture_default_str()->check(CLI::PositiveNumber);
  s->add_option("--validate-every", a->validate_every, "Steps between validations")->capture_default_str()->check(CLI::NonNegativeNumber);
  s->add_option("--log-every", a->log_every, "Steps per loss-log row")->capture_default_str()->check(CLI::PositiveNumber);
  s->add_option("--stop-after", a->stop_after, "Stop (with a checkpoint) after this many steps of this run")->check(CLI::NonNegativeNumber);
  s->add_flag("--resume", a->resume, "Continue from the checkpoint in the output folder");
  s->add_flag("-q,--quiet", a->quiet, "No progress bar");
  s->callback([a] { stage1(*a); });
}

}  // namespace mocha::cli
