#include <torch/torch.h>

#include <array>
#include <cctype>
#include <cstdlib>
#include <cstring>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>
#include <sstream>
#include <thread>

#include <nlohmann/json.hpp>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/eval/classifier.h"
#include "mocha/nn/packed.h"
#include "mocha/train/distributed.h"
#include "mocha/train/launch.h"
#include "mocha/train/stage1.h"
#include "mocha/train/stage2.h"
#include "commands.h"
#include "options.h"

namespace mocha::cli {

namespace {

// What every training command shares: data, output, the trainer loop's settings (bound to the
// library's TrainerOptions, so their defaults are its own; a command changes one only where its
// task needs another, in its constructor below).
struct TrainArgs {
  std::string data;
  int batch = 16, threads = 0;
  bool quiet = false;
  train::TrainerOptions t;
  train::DistributedOptions dist;  // --world-size, --rank, --master (the library's defaults)
  int nproc = 0;
  TrainArgs() { t.steps = 0; }
};

void addTrainerOptions(CLI::App* s, TrainArgs& a) {
  s->add_option("-o,--out", a.t.out_dir, "Output folder (checkpoint, loss logs, plot)")->required();
  s->add_option("--steps", a.t.steps, "Optimisation steps")->capture_default_str()->check(WholeIn(1, 1000000000));
  s->add_option("--batch", a.batch, "Batch size")->capture_default_str()->check(WholeIn(1, 4096));
  s->add_option("--lr", a.t.lr, "AdamW learning rate")->capture_default_str()->check(PositiveReal(1));
  s->add_option("--lr-warmup", a.t.lr_warmup, "Steps of linear learning-rate warm-up (0 = none)")->capture_default_str()->check(WholeIn(0, 1000000000));
  s->add_option("--seed", a.t.seed, "Random seed (initial weights, batches, dropout)")->capture_default_str()->check(Seed());
  s->add_option("--device", a.t.device, "auto, cpu or cuda")->capture_default_str();
  s->add_option("--threads", a.threads, "CPU threads for libtorch (0 = all cores)")->capture_default_str()->check(WholeIn(0, 256));
  s->add_option("--checkpoint-every", a.t.checkpoint_every, "Steps between checkpoints")->capture_default_str()->check(WholeIn(1, 1000000000));
  s->add_option("--checkpoint-minutes", a.t.checkpoint_minutes,
                "Also a checkpoint whenever this many minutes have passed since the last one (0 = by steps only)")
      ->capture_default_str()->check(RealIn(0, 1e6));
  s->add_option("--validate-every", a.t.validate_every, "Steps between validations (0 = only at the end)")->capture_default_str()->check(WholeIn(0, 1000000000));
  s->add_option("--log-every", a.t.log_every, "Steps per loss-log row")->capture_default_str()->check(WholeIn(1, 1000000000));
  s->add_option("--stop-after", a.t.stop_after, "Stop (with a checkpoint) after this many steps of this run")->check(WholeIn(0, 1000000000));
  s->add_option("--stop-after-minutes", a.t.stop_after_minutes,
                "Stop (with a checkpoint, as on Ctrl-C) once this run has trained this many minutes (0 = no limit)")
      ->capture_default_str()->check(RealIn(0, 1e7));
  s->add_option("--detect-anomaly-from", a.t.detect_anomaly_from,
                "From this step on, autograd's anomaly detection names the operation whose backward makes a NaN (slow; 0 = off)")
      ->capture_default_str()
      ->check(WholeIn(0, 1000000000));
  s->add_flag("--ema-warmup", a.t.ema_warmup, "Warm the weights' moving average up: decay (1 + step) / (10 + step) until it reaches the average's own");
  s->add_flag("--resume", a.t.resume, "Continue from the checkpoint in the output folder");
  s->add_flag("-q,--quiet", a.quiet, "No progress bar");
}

void addDistributedOptions(CLI::App* s, TrainArgs& a) {
  const char* group = "Distributed (data-parallel over processes and machines; README 'Training on several processes and machines')";
  s->add_option("--world-size", a.dist.world_size, "Processes in all, on every machine; --batch is per process")
      ->capture_default_str()->check(WholeIn(1, 4096))->group(group);
  s->add_option("--rank", a.dist.rank, "This process's rank, 0 .. world size - 1 (rank 0 writes the files)")
      ->capture_default_str()->check(WholeIn(0, 4095))->group(group);
  s->add_option("--master", a.dist.master, "HOST:PORT of rank 0 (where its rendezvous listens)")->capture_default_str()->group(group);
  s->add_option("--address", a.dist.address, "This machine's address for the ranks' connections (default: the one that reaches --master)")
      ->group(group);
  s->add_option("--dist-timeout", a.dist.timeout_s, "Seconds a rank waits for the others (rendezvous, each collective) before failing")
      ->capture_default_str()->check(RealIn(1, 1e7))->group(group);
  s->add_option("--bucket-mb", a.dist.bucket_mb, "Megabytes of gradients per all-reduce, started while the backward pass goes on")
      ->capture_default_str()->check(RealIn(0.001, 4096))->group(group);
  s->add_option("--nproc", a.nproc, "Start this many local worker processes (ranks 0 .. N-1 on a loopback port) and wait for them")
      ->check(WholeIn(1, 256))->group(group);
}

void setThreads(const TrainArgs& a) {
  // libtorch's default can be a single thread; use every core unless told otherwise (a worker
  // of --nproc N: its share of them).
  int cores = int(std::max(1u, std::thread::hardware_concurrency()));
  if (const char* local = std::getenv(train::kLocalWorldEnv)) cores = std::max(1, cores / std::max(1, std::atoi(local)));
  torch::set_num_threads(a.threads > 0 ? a.threads : cores);
}

// `--nproc N`: this command again as N local workers (true: they ran, this process is done).
bool launchedWorkers(const TrainArgs& a) {
  if (a.nproc <= 0) return false;
  if (a.dist.world_size != 1) fail("--nproc starts the workers itself: give it without --world-size and --rank");
  train::launchLocalWorkers(train::commandLineWithout("--nproc"), a.nproc);
  return true;
}

// Joins the ranks (alone without --world-size); a rank other than 0 prints nothing on standard
// output from here on (its errors still go to standard error).
std::shared_ptr<train::ProcessGroup> joinGroup(const TrainArgs& a) {
  auto group = train::ProcessGroup::connect(a.dist);
  if (group->rank() > 0) {
    std::fflush(stdout);
    if (!std::freopen("/dev/null", "w", stdout)) fail("cannot silence rank " + std::to_string(group->rank()) + "'s output");
  }
  return group;
}

train::TrainerOptions trainerOptions(const TrainArgs& a, const std::string& dir) {
  train::TrainerOptions t = a.t;
  t.out_dir = dir;
  t.progress = !a.quiet && a.dist.rank == 0;
  return t;
}

// Prints the run's outcome; true when it ran to the last step.
bool report(const train::TrainResult& r, const TrainArgs& a, const std::string& dir) {
  std::printf("%s after %lld steps (%.0f s): ", r.out_of_time ? "out of time (--stop-after-minutes)" : r.interrupted ? "interrupted" : "done",
              (long long)r.steps_done, r.seconds);
  for (const auto& [k, v] : r.last_losses) std::printf("%s %.4g  ", k.c_str(), v);
  for (const auto& [k, v] : r.last_validation) std::printf("%s %.4g  ", k.c_str(), v);
  std::printf("\ncheckpoint, losses.csv, validation.csv and losses.svg in %s%s\n", dir.c_str(), r.interrupted ? " (continue with --resume)" : "");
  return !r.interrupted && r.steps_done == a.t.steps;
}

struct Stage1Args : TrainArgs {
  std::string config = "cpu", context = "code", negatives = "minibatch", pairs = "different", init, style_target = "content";
  double lambda_style = 0;
  bool freeze_encoder = false;
  bool normalize_6d = false, no_adain = false, no_contrastive = false, sum_pairs = false, snapshots = false, autocast = false;
  double dropout = -1;  // < 0: the configuration's
  Stage1Args() { t.steps = 6000; }
};

void stage1(const Stage1Args& a) {
  if (a.batch < 2) fail("--batch: stage 1 needs at least 2 windows per batch (contrastive negatives)");
  if (launchedWorkers(a)) return;
  const auto group = joinGroup(a);
  setThreads(a);
  train::Stage1Options o;
  std::unique_ptr<ModelBundle> init;
  if (!a.init.empty()) {
    // The configuration is the model's own (--config, --context and --no-adain are refused with --init).
    init = std::make_unique<ModelBundle>(readModelBundle(a.init));
    o.generator = nn::GeneratorOptions::fromJson(init->generator_json, a.init);
  } else {
    o.generator = nn::GeneratorOptions::preset(a.config);
    if (a.context == "paper") o.generator.context = nn::ContextMapping::MlpInstanceNorm;
    else if (a.context != "code") fail("--context must be 'code' or 'paper'");
    o.generator.adain = !a.no_adain;
  }
  if (a.dropout >= 0) o.generator.dropout = a.dropout;
  if (a.freeze_encoder && !init) fail("--freeze-encoder keeps the encoder of --init's model; give --init MODEL");
  o.freeze_encoder = a.freeze_encoder;
  o.lambda_style = a.lambda_style;
  o.normalize_6d = a.normalize_6d;
  if (a.no_contrastive) o.lambda_ctr = 0;
  if (a.negatives == "same-motion") o.negatives = train::NceNegatives::SameMotion;
  else if (a.negatives != "minibatch") fail("--negatives must be 'minibatch' (reference) or 'same-motion' (paper)");
  if (a.pairs == "independent") o.sampling = train::PairSampling::Independent;
  else if (a.pairs == "same-content") o.sampling = train::PairSampling::SameContent;
  else if (a.pairs != "different") fail("--pairs must be 'different' (paper), 'independent' (reference) or 'same-content'");
  if (a.style_target == "content") o.style_target = train::StyleTarget::SourceContent;
  else if (a.style_target == "window") o.style_target = train::StyleTarget::CharacterWindow;
  else fail("--style-target must be 'window' (the character input) or 'content' (another window of its character)");
  if (a.lambda_style > 0 && o.style_target == train::StyleTarget::CharacterWindow && o.sampling != train::PairSampling::SameContent)
    fail("--lambda-style with --style-target window compares the translation with the character window, which must show the source's "
         "content: add --pairs same-content (or --style-target content)");
  o.average_pairs = !a.sum_pairs;
  o.batch = a.batch;
  o.autocast = a.autocast;
  if (a.autocast && train::Trainer::pickDevice(a.t.device).is_cpu()) {
    const nn::BFloat16Capability& bf = nn::bfloat16Capability();
    if (bf.support == nn::BFloat16Support::None)
      fail("--autocast: this CPU cannot run bfloat16 matrix products (oneDNN's instruction set here: " + bf.isa + "); train in float32");
    if (bf.support == nn::BFloat16Support::Emulated)
      std::printf("note: --autocast on a CPU without bfloat16 units (%s): emulated, likely slower than float32\n", bf.isa.c_str());
  }
  o.projector_dim = o.projector_hidden = 1024;
  const DatasetCache cache = readDatasetCache(a.data);
  if (init && o.generator.window != cache.features.window)
    fail(a.init + ": its window is " + std::to_string(o.generator.window) + " frames, the dataset cache's " +
         std::to_string(cache.features.window) + " (" + a.data + ")");
  o.generator.window = cache.features.window;
  train::Stage1Data data(cache, o);
  torch::manual_seed(a.t.seed);  // the initial weights follow --seed
  train::Stage1Task task(data, o);
  if (init) task.initFrom(*init, a.init);
  init.reset();
  train::TrainerOptions t = trainerOptions(a, a.t.out_dir);
  t.group = group;
  auto metadata = [&](const std::map<std::string, double>& validation) {
    return nlohmann::json{{"stage1", {{"data", a.data}, {"config", a.config}, {"steps", a.t.steps}, {"batch", a.batch}, {"lr", a.t.lr},
                                      {"lr_warmup", a.t.lr_warmup}, {"ema_warmup", a.t.ema_warmup}, {"seed", a.t.seed}, {"context", a.context}, {"pairs", a.pairs},
                                      {"negatives", a.negatives}, {"adain", !a.no_adain}, {"normalize_6d", a.normalize_6d},
                                      {"contrastive", !a.no_contrastive}, {"autocast", a.autocast}, {"dropout", o.generator.dropout},
                                      {"init", a.init}, {"freeze_encoder", a.freeze_encoder}, {"lambda_style", a.lambda_style}, {"style_target", a.style_target},
                                      {"ranks", group->size()}, {"validation", validation}}}};
  };
  if (a.snapshots) {
    // The EMA generator at each validation, as a model bundle: `mocha eval --rungs` measures it
    // while the run goes on (the time-to-quality curves).
    t.on_validated = [&](int64_t step, double hours) {
      const std::string dir = a.t.out_dir + "/snapshots";
      std::filesystem::create_directories(dir);
      char name[64];
      std::snprintf(name, sizeof name, "/stage1-%08lld.mocha", (long long)step);
      nlohmann::json meta = metadata({});
      meta["stage1"]["snapshot"] = {{"step", step}, {"hours", hours}};
      train::exportStage1Bundle(dir + name, task, cache, o, meta.dump());
    };
  }
  std::printf("stage 1: %zu training windows, %zu validation windows, %lld generator parameters, config %s, batch %d, %lld steps\n",
              data.train().size(), data.validation().size(), nn::countParameters(*task.generator()).total(), a.config.c_str(),
              a.batch, (long long)a.t.steps);
  if (group->distributed()) std::printf("%d ranks at batch %d: a global batch of %d\n", group->size(), a.batch, group->size() * a.batch);
  train::TrainResult r = train::Trainer(t).run(task);
  if (report(r, a, a.t.out_dir) && group->rank() == 0) {
    const nlohmann::json meta = metadata(r.last_validation);
    const std::string model = a.t.out_dir + "/stage1.mocha";
    train::exportStage1Bundle(model, task, cache, o, meta.dump());
    std::printf("model: %s\n", model.c_str());
  }
}

struct Stage2Args : TrainArgs {
  std::string model, character, add_to, feature_cache, init;
  std::shared_ptr<const ModelBundle> init_bundle;  // --init, read once
  train::Stage2Options s2;  // the matcher's settings, bound to flags (the library's defaults)
  bool no_prior = false, no_autoregression = false, decode_prior = false, paper = false;
  Stage2Args() {
    t.steps = 9000, batch = 32, t.checkpoint_every = 450, t.validate_every = 900, t.log_every = 9;
    t.lr_decay_every = 1800;  // the reference: x0.99 every 200 iterations
    t.ema_decay = 0;          // the reference keeps no average of the matcher
  }
};

// One character's stage 2 in `dir`, data-parallel over `group` (null: this process alone);
// returns false when interrupted or stopped early. Rank 0 adds the character to `target`.
bool stage2One(const Stage2Args& a, const train::Stage2Options& o, const DatasetCache& cache, const ModelBundle& stage1,
               nn::Generator& generator, const std::string& dir, const std::string& target, const train::Stage2Data* shared,
               std::unique_ptr<train::Stage2Data>& data_out, const std::shared_ptr<train::ProcessGroup>& group) {
  data_out = std::make_unique<train::Stage2Data>(cache, stage1, generator, o, shared);
  const train::Stage2Data& data = *data_out;
  torch::manual_seed(a.t.seed);  // the initial weights follow --seed
  train::Stage2Task task(data, generator, o, a.t.steps);
  if (a.init_bundle) {
    const auto it = a.init_bundle->characters.find(o.character);
    if (it == a.init_bundle->characters.end()) fail(a.init + ": no character '" + o.character + "' to start from");
    task.initFrom(nn::CharacterModel::fromBundle(o.character, it->second, a.init_bundle->sections.at("character/" + o.character), a.init),
                  a.init + " (character '" + o.character + "')");
    std::printf("stage 2, character %s: starting from its matcher in %s\n", o.character.c_str(), a.init.c_str());
  }
  std::printf("stage 2, character %s: %zu source sequences (%s), %zu character sequences, %zu validation sequences, "
              "%zu actions; rollout %d, batch %d, %lld steps (%lld iterations)\n",
              o.character.c_str(), data.source.sequences(), o.source_style.c_str(), data.character.sequences(),
              data.validation.sequences(), data.actions.size(), o.rollout, a.batch, (long long)a.t.steps, (long long)task.iterations());
  train::TrainerOptions t = trainerOptions(a, dir);
  t.group = group;
  // Rank 0's folder decides whether there is a run to resume.
  bool resume = a.t.resume && std::filesystem::exists(dir + "/checkpoint.mck");
  if (group) resume = group->broadcastBytes(resume ? "1" : "0", "agreeing on the resume") == "1";
  t.resume = resume;
  train::TrainResult r = train::Trainer(t).run(task);
  if (!report(r, a, dir)) return false;
  if (group && group->rank() != 0) return true;
  nlohmann::json meta = {{"data", a.data},   {"steps", a.t.steps}, {"batch", a.batch}, {"lr", a.t.lr}, {"seed", a.t.seed},
                         {"rollout", o.rollout}, {"sequence_stride", o.sequence_stride}, {"paper", a.paper},
                         {"prior", o.prior}, {"autoregressive", o.autoregressive}, {"decode", o.decode_posterior ? "posterior" : "prior"},
                         {"noise", o.context_noise}, {"condition_dropout", o.condition_dropout}, {"lambda_kl", o.lambda_kl},
                         {"lambda_dist", o.lambda_dist}, {"teacher", o.teacher_fraction}, {"ramp", o.ramp_fraction},
                         {"temporal_weight", o.temporal_weight_max}, {"database_windows", o.database_windows},
                         {"ranks", group ? group->size() : 1}, {"seconds", r.seconds}, {"validation", r.last_validation}};
  if (!a.init.empty()) meta["init"] = a.init;  // continued from this bundle's matcher
  nn::CharacterModel character = train::makeCharacterModel(task, data, o, meta.dump());
  train::addCharacterToBundle(target, stage1, character);
  std::printf("character '%s' added to %s\n", o.character.c_str(), target.c_str());
  return true;
}

// A finished stage-2 run leaves DIR/stage2.done: "done NAME" (its character), or "done" alone
// from runs before markers named it. The character ("" for an unnamed marker), or none.
constexpr const char* kStage2Done = "stage2.done";
std::optional<std::string> finishedCharacter(const std::string& dir) {
  const std::string path = dir + "/" + kStage2Done;
  if (!std::filesystem::exists(path)) return std::nullopt;
  std::string m = readFile(path);
  while (!m.empty() && std::isspace(static_cast<unsigned char>(m.back()))) m.pop_back();
  return m.rfind("done ", 0) == 0 ? m.substr(5) : std::string();
}

// Characters as one rank sends them to rank 0: per character its name, header JSON and section,
// each as a u64 length and the bytes.
void appendField(std::string& out, const std::string& field) {
  const uint64_t n = field.size();
  out.append(reinterpret_cast<const char*>(&n), sizeof n);
  out += field;
}
std::vector<std::array<std::string, 3>> parseCharacters(const std::string& bytes, int rank) {
  std::vector<std::array<std::string, 3>> out;
  size_t at = 0;
  auto field = [&]() {
    uint64_t n = 0;
    if (bytes.size() - at < sizeof n) fail("stage 2: rank " + std::to_string(rank) + " sent a truncated character");
    std::memcpy(&n, bytes.data() + at, sizeof n);
    at += sizeof n;
    if (n > bytes.size() - at) fail("stage 2: rank " + std::to_string(rank) + " sent a truncated character");
    std::string f = bytes.substr(at, size_t(n));
    at += size_t(n);
    return f;
  };
  while (at < bytes.size()) {
    std::array<std::string, 3> c;
    for (auto& f : c) f = field();
    out.push_back(std::move(c));
  }
  return out;
}

// Several characters on several ranks, in rounds: in round k rank r trains character k x W + r
// alone into OUT/<name>/ (with a one-character bundle there); then every rank sends what it
// trained to rank 0, which adds it to the target bundle. A round waits for its slowest rank up to
// --dist-timeout, so a rank that dies or freezes stops the others at the end of the round at the
// latest; one that was interrupted stops every rank there.
void stage2Spread(const Stage2Args& a, train::Stage2Options o, const DatasetCache& cache, const ModelBundle& stage1,
                  nn::Generator& generator, const std::vector<std::string>& names, const std::string& target,
                  train::ProcessGroup& group) {
  std::unique_ptr<train::Stage2Data> shared, data;
  const size_t W = size_t(group.size()), rounds = (names.size() + W - 1) / W;
  std::printf("stage 2: %zu characters over %d ranks in %zu rounds, one character per rank at a time\n", names.size(), group.size(), rounds);
  for (size_t round = 0; round < rounds; ++round) {
    std::string mine = "1";  // then the character, if this rank has one in this round
    const size_t i = round * W + size_t(group.rank());
    if (i < names.size()) {
      const std::string& name = names[i];
      o.character = name;
      const std::string dir = a.t.out_dir + "/" + name, local = dir + "/model.mocha";
      const std::optional<std::string> own = finishedCharacter(dir);
      const bool finished = own && *own == name && std::filesystem::exists(local) && readModelBundle(local).characters.count(name);
      bool trained = a.t.resume && finished;
      if (!trained && stage2One(a, o, cache, stage1, generator, dir, local, shared.get(), data, nullptr)) {
        writeFileAtomic(dir + "/" + kStage2Done, "done " + name + "\n");
        if (!shared) shared = std::move(data);
        trained = true;
      }
      if (trained) {
        const ModelBundle b = readModelBundle(local);
        appendField(mine, name);
        appendField(mine, b.characters.at(name));
        appendField(mine, b.sections.at("character/" + name));
      } else {
        mine = "0";
      }
    }
    const auto all = group.allGatherBytes(mine, "collecting round " + std::to_string(round + 1) + "'s characters");
    std::vector<int> interrupted;
    for (int r = 0; r < group.size(); ++r) {
      const std::string& bytes = all[size_t(r)];
      if (bytes.empty() || bytes[0] != '1') interrupted.push_back(r);
      if (group.rank() != 0 || bytes.empty()) continue;
      for (const auto& [name, header, section] : parseCharacters(bytes.substr(1), r)) {
        train::addCharacterToBundle(target, stage1, name, header, section);
        std::printf("character '%s' (rank %d) added to %s\n", name.c_str(), r, target.c_str());
      }
    }
    if (!interrupted.empty()) {
      std::string list;
      for (int r : interrupted) list += (list.empty() ? "" : ", ") + std::to_string(r);
      std::printf("interrupted on rank(s) %s: the characters not yet in %s are not trained (continue with --resume)\n", list.c_str(),
                  target.c_str());
      return;
    }
  }
}

void stage2(Stage2Args a) {
  if (launchedWorkers(a)) return;
  const auto group = joinGroup(a);
  setThreads(a);
  train::Stage2Options o = a.s2;
  if (a.paper) {
    // Algorithm 1 as the paper states it: s = 8 predicted steps, the prior's sample decoded, no
    // noise, dropout, scheduled sampling or distance loss, lambda_kl = 1, unweighted distances.
    o.rollout = 9, a.decode_prior = true, o.context_noise = 0, o.condition_dropout = 0, o.teacher_fraction = 0, o.ramp_fraction = 0;
    o.lambda_kl = 1, o.kl_warmup = 0, o.lambda_dist = 0, o.temporal_weight_max = 1;
  }
  o.prior = !a.no_prior;
  o.autoregressive = !a.no_autoregression;
  o.batch = a.batch;
  o.decode_posterior = !a.decode_prior;
  o.feature_cache_dir = a.feature_cache.empty() ? a.t.out_dir + "/features" : a.feature_cache;
  o.progress = !a.quiet && group->rank() == 0;
  const ModelBundle stage1 = readModelBundle(a.model);
  if (!a.init.empty()) {
    auto init = std::make_shared<ModelBundle>(readModelBundle(a.init));
    if (!sameStage1Networks(*init, stage1))
      fail(a.init + ": its generator is not --model's (" + a.model + "); --init continues matchers trained on the same stage-1 networks");
    a.init_bundle = init;
  }
  const DatasetCache cache = readDatasetCache(a.data);
  // Characters: a name, a comma-separated list, or "all" (every character of the cache).
  std::vector<std::string> names;
  if (a.character == "all") {
    for (const Character& c : cache.characters) names.push_back(c.name);
  } else {
    std::stringstream ss(a.character);
    for (std::string n; std::getline(ss, n, ',');)
      if (!n.empty()) names.push_back(n);
  }
  if (names.empty()) fail("--character: no character named");
  nn::Generator generator = nn::loadGenerator(stage1, a.model);
  for (auto& p : generator->parameters()) p.set_requires_grad(false);
  generator->to(train::Trainer::pickDevice(a.t.device));
  const std::string target = a.add_to.empty() ? a.t.out_dir + "/model.mocha" : a.add_to;
  if (group->distributed() && names.size() > 1) {
    group->requireSame("characters", a.character + " from " + std::to_string(cache.entries.size()) + " cache entries");
    stage2Spread(a, o, cache, stage1, generator, names, target, *group);
    return;
  }
  std::shared_ptr<train::ProcessGroup> ranks = group->distributed() ? group : nullptr;
  std::unique_ptr<train::Stage2Data> shared, data;
  for (const std::string& name : names) {
    o.character = name;
    const std::string dir = names.size() == 1 ? a.t.out_dir : a.t.out_dir + "/" + name;
    // Finished before: a marker naming this character in its folder, or in OUT itself where a
    // one-character run with the same -o left it (so a recipe can grow from one character to
    // several without training the first again); an unnamed marker (older runs) only in its folder.
    // Rank 0's folder decides.
    std::string skip = "train";
    if (group->rank() == 0) {
      const std::optional<std::string> own = finishedCharacter(dir), top = finishedCharacter(a.t.out_dir);
      if (a.t.resume && own && !own->empty() && *own != name)
        skip = dir + ": holds the finished stage-2 run of character '" + *own + "', not '" + name +
               "'; resume it with that character or give another -o";
      const bool finished = own ? (own->empty() || *own == name) : (top && *top == name);
      if (a.t.resume && finished && std::filesystem::exists(target) && readModelBundle(target).characters.count(name)) skip = "done";
    }
    if (ranks) skip = ranks->broadcastBytes(skip, "agreeing on the characters to train");
    // Refused here, before minutes of encoding (the trainer would refuse its checkpoint too).
    if (skip != "train" && skip != "done") fail(group->rank() == 0 ? skip : "rank 0 refused the resume: " + skip);
    if (skip == "done") {
      std::printf("stage 2, character %s: already trained and in %s\n", name.c_str(), target.c_str());
      continue;
    }
    if (!stage2One(a, o, cache, stage1, generator, dir, target, shared.get(), data, ranks)) return;
    if (group->rank() == 0) writeFileAtomic(dir + "/" + kStage2Done, "done " + name + "\n");
    if (!shared) shared = std::move(data);  // later characters reuse its encoded source set
  }
}

struct ClassifierArgs : TrainArgs {
  std::string label = "style", output;
  int window_stride = 20;
  bool every_copy = false;
  ClassifierArgs() { t.steps = 3000, batch = 32, t.lr = 3e-4, t.checkpoint_every = 500, t.validate_every = 500, t.log_every = 20; }
};

void classifier(const ClassifierArgs& a) {
  const std::string path = a.output.empty() ? a.t.out_dir + "/" + a.label + ".mcl" : a.output;
  refuseOverwritingInput(path, "--save", a.data);
  if (!a.output.empty()) checkWritable(path);  // the default is made in OUT, created by the trainer
  setThreads(a);
  eval::ClassifierOptions o;
  if (a.label == "content") o.label = eval::LabelKind::Content;
  else if (a.label != "style") fail("--label must be 'style' or 'content', not '" + a.label + "'");
  const DatasetCache cache = readDatasetCache(a.data);
  o.net.window = cache.features.window;
  torch::manual_seed(a.t.seed);
  o.every_copy = a.every_copy;
  eval::ClassifierTask task(cache, o, a.batch, a.window_stride);
  std::printf("%s classifier: %zu classes, batch %d, %lld steps\n", a.label.c_str(), task.classes().size(), a.batch, (long long)a.t.steps);
  train::TrainResult r = train::Trainer(trainerOptions(a, a.t.out_dir)).run(task);
  if (!report(r, a, a.t.out_dir)) return;
  eval::Classifier c = task.result();
  eval::writeClassifier(path, c);
  std::printf("classifier: %s (test split top-1 %.3f, top-5 %.3f)\n", path.c_str(), r.last_validation["top1"], r.last_validation["top5"]);
}

}  // namespace

void addTrainCommands(CLI::App& app) {
  auto* tr = app.add_subcommand("train", "Train the networks");
  tr->require_subcommand(1);
  auto a = std::make_shared<Stage1Args>();
  auto* s = tr->add_subcommand("stage1", "Stage 1: encoder, context mapping and characterizer (identity, cycle, contrastive losses)");
  s->add_option("--data", a->data, "Dataset cache from 'mocha dataset build'")->required();
  addTrainerOptions(s, *a);
  auto* init = s->add_option("--init", a->init,
                              "Start from this model's generator (a stage-1 model or a bundle), with its configuration, instead of random weights");
  s->add_option("--config", a->config, "Network configuration: cpu or paper")->capture_default_str()->excludes(init);
  s->add_option("--context", a->context, "Context mapping: code (instance norm, reference) or paper (MLP + instance norm)")
      ->capture_default_str()->excludes(init);
  s->add_option("--negatives", a->negatives, "Contrastive negatives: minibatch (reference) or same-motion (paper)")->capture_default_str();
  s->add_option("--pairs", a->pairs,
                "Source/character windows: different (characters, paper), independent (reference) or same-content (a different "
                "character's window of the source's action, where there is one)")->capture_default_str();
  s->add_option("--lambda-style", a->lambda_style,
                "Weight of the translation's style loss: each channel's mean and deviation over the window against a window of "
                "the character (--style-target; 0 = off, as the paper)")->capture_default_str()->check(RealIn(0, 1000));
  s->add_option("--style-target", a->style_target,
                "What the style loss compares the translation with: content (another training window of the character, of the "
                "source's action) or window (the character input itself; with --pairs same-content)")->capture_default_str();
  s->add_flag("--freeze-encoder", a->freeze_encoder,
              "Train only the decoder and output head, keeping --init's encoder and context mapping: the matchers of its bundle "
              "stay valid (mocha model rebase)");
  s->add_flag("--normalize-6d", a->normalize_6d, "Normalise the predicted 6D's first column in the losses' FK (the reference does not)");
  s->add_flag("--no-adain", a->no_adain, "Ablation: without AdaIN")->excludes(init);
  s->add_flag("--no-contrastive", a->no_contrastive, "Ablation: without the contrastive loss");
  s->add_flag("--autocast", a->autocast,
              "bfloat16 autocast of the networks (float32 master weights and losses): 1.6x the steps per second on 2 cores "
              "with AVX512-BF16 (bench/stage1_train_bench --autocast), but a worse loss per step at lr 1e-3 (docs/training/)");
  s->add_option("--dropout", a->dropout, "Dropout in the generator's attention and feed-forward layers (default: the configuration's, 0.1)")
      ->check(RealIn(0, 0.9));
  addDistributedOptions(s, *a);
  s->add_flag("--snapshots", a->snapshots, "At each validation, write the EMA model to OUT/snapshots/stage1-<step>.mocha");
  s->add_flag("--sum-pairs", a->sum_pairs, "Sum the two identity (and cycle) terms as the paper, instead of averaging as the reference");
  s->callback([a] { stage1(*a); });

  auto b = std::make_shared<Stage2Args>();
  auto* s2 = tr->add_subcommand("stage2", "Stage 2: one character's Neural Context Matcher (on a trained stage-1 model)");
  s2->add_option("--data", b->data, "Dataset cache (the one stage 1 used, or any with the same profile and features)")->required();
  addTrainerOptions(s2, *b);
  s2->add_option("--model", b->model, "Stage-1 model (stage1.mocha)")->required();
  s2->add_option("--character", b->character, "Character(s) to train: a name, a comma-separated list or 'all' (see 'mocha dataset info'); several go to OUT/<name>/")->required();
  s2->add_option("--add-to", b->add_to, "Model bundle that receives the character (created from --model if absent; default OUT/model.mocha)");
  s2->add_option("--source-style", b->s2.source_style, "Style of the neutral source motions")->capture_default_str();
  s2->add_option("--rollout", b->s2.rollout, "Features per training sequence (reference 10, paper 9 = s + 1)")->capture_default_str()->check(WholeIn(2, 1000));
  s2->add_option("--sequence-stride", b->s2.sequence_stride, "Frames between training sequences")->capture_default_str()->check(WholeIn(1, 100000));
  s2->add_option("--lr-decay", b->t.lr_decay_gamma, "Learning-rate factor every --lr-decay-every steps")->capture_default_str()->check(RealIn(1e-6, 1));
  s2->add_option("--lr-decay-every", b->t.lr_decay_every, "Steps between learning-rate decays")->capture_default_str()->check(WholeIn(1, 1000000000));
  s2->add_option("--temporal-weight", b->s2.temporal_weight_max, "Weight of the newest tokens in distances (reference 3, paper 1)")->capture_default_str()->check(RealIn(0, 100));
  s2->add_option("--noise", b->s2.context_noise, "Context noise augmentation scale (reference 1, 0 = off)")->capture_default_str()->check(RealIn(0, 100));
  s2->add_option("--condition-dropout", b->s2.condition_dropout, "Dropout on the previous feature in the condition (reference 0.8)")->capture_default_str()->check(RealIn(0, 0.99));
  s2->add_option("--lambda-kl", b->s2.lambda_kl, "KL weight (reference 0.01, paper 1)")->capture_default_str()->check(RealIn(0, 1000));
  s2->add_option("--kl-warmup", b->s2.kl_warmup, "Fraction of iterations over which the KL weight ramps up")->capture_default_str()->check(RealIn(0, 1));
  s2->add_option("--lambda-dist", b->s2.lambda_dist, "Distance-preservation loss weight (reference 0.1, paper 0)")->capture_default_str()->check(RealIn(0, 1000));
  s2->add_option("--teacher", b->s2.teacher_fraction, "Fraction of iterations with teacher forcing")->capture_default_str()->check(RealIn(0, 1));
  s2->add_option("--ramp", b->s2.ramp_fraction, "Fraction of iterations ramping from teacher to student")->capture_default_str()->check(RealIn(0, 1));
  s2->add_flag("--decode-prior", b->decode_prior, "Decode the prior's sample in training (paper) instead of the posterior's (reference)");
  s2->add_flag("--paper", b->paper, "Algorithm 1 as the paper states it (overrides the reference's extras)");
  s2->add_flag("--no-prior", b->no_prior, "Ablation: without the prior net (s ~ N(0, I))");
  s2->add_flag("--no-autoregression", b->no_autoregression, "Ablation: without the previous character feature");
  s2->add_option("--init", b->init,
                 "Continue each character's matcher from this bundle's (on the same stage-1 networks as --model); unless given, "
                 "--teacher, --ramp and --kl-warmup are then 0 (the trained matcher is past them)");
  s2->add_option("--feature-cache", b->feature_cache, "Folder of the encoded feature sets (default OUT/features; share it between runs)");
  addDistributedOptions(s2, *b);
  s2->add_option("--database-windows", b->s2.database_windows, "Character features kept in the bundle (nearest-neighbour baseline)")->capture_default_str()->check(WholeIn(1, 1000000));
  s2->callback([b, s2] {
    if (!b->init.empty()) {
      if (!s2->count("--teacher")) b->s2.teacher_fraction = 0;
      if (!s2->count("--ramp")) b->s2.ramp_fraction = 0;
      if (!s2->count("--kl-warmup")) b->s2.kl_warmup = 0;
    }
    stage2(*b);
  });

  auto c = std::make_shared<ClassifierArgs>();
  auto* cl = tr->add_subcommand("classifier", "A style or content classifier for the evaluation (recognition accuracy, FMD features)");
  cl->add_option("--data", c->data, "Dataset cache")->required();
  addTrainerOptions(cl, *c);
  cl->add_option("--label", c->label, "style or content")->capture_default_str();
  cl->add_option("--save", c->output, "Classifier file (default OUT/<label>.mcl)");
  cl->add_option("--window-stride", c->window_stride, "Frames between training windows")->capture_default_str()->check(WholeIn(1, 1000000));
  cl->add_flag("--every-copy", c->every_copy, "Train on every character's copy of a clip (each with its proportions), not one copy per clip");
  cl->callback([c] { classifier(*c); });
}

}  // namespace mocha::cli
