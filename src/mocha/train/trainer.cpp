#include "mocha/train/trainer.h"

#include <ATen/CPUGeneratorImpl.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/data/plot.h"
#include "mocha/data/progress.h"
#include "mocha/format/container.h"
#include "mocha/nn/serialize.h"

namespace mocha::train {

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

volatile std::sig_atomic_t g_interrupted = 0;
void onSigint(int) { g_interrupted = 1; }

struct SigintScope {
  struct sigaction old {};
  SigintScope() {
    g_interrupted = 0;
    struct sigaction sa {};
    sa.sa_handler = onSigint;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, &old);
  }
  ~SigintScope() { sigaction(SIGINT, &old, nullptr); }
};

// Every rank calls it (the task's state and the random states are gathered); rank 0 writes.
void saveCheckpoint(const std::string& path, TrainingTask& task, torch::optim::Optimizer& optim, int64_t step,
                    const std::mt19937_64& rng, const TrainerOptions& opt, double seconds, ProcessGroup& group) {
  // Never a checkpoint with NaN or infinite weights: the previous one stays.
  for (torch::nn::Module* m : {&task.model(), &task.emaModel()})
    for (const auto& p : m->named_parameters())
      if (!torch::isfinite(p.value()).all().item<bool>())
        fail(path + ": weights not finite after step " + std::to_string(step) + " ('" + p.key() +
             "'); training stopped, the last checkpoint is unchanged (try a lower --lr)");
  torch::serialize::OutputArchive ar;
  {
    torch::serialize::OutputArchive state;
    task.saveState(state);
    ar.write("task_state", state);
  }
  {
    torch::Tensor state;
    {
      auto gen = at::detail::getDefaultCPUGenerator();
      std::lock_guard<std::mutex> lock(gen.mutex());
      state = gen.get_state();
    }
    ar.write("torch_rng", state);  // rank 0's
    if (group.distributed()) ar.write("torch_rng_ranks", group.allGather(state.unsqueeze(0), "saving the ranks' random states"));
  }
  if (group.rank() != 0) return;
  torch::serialize::OutputArchive model_ar, ema_ar, optim_ar;
  task.model().save(model_ar);
  task.emaModel().save(ema_ar);
  optim.save(optim_ar);
  ar.write("model", model_ar);
  ar.write("ema", ema_ar);
  ar.write("optimizer", optim_ar);
  for (auto& [name, m] : task.extraModules()) {
    torch::serialize::OutputArchive extra;
    m->save(extra);
    ar.write("extra." + name, extra);
  }
  std::ostringstream blob;
  ar.save_to(blob);
  CheckpointHeader h;
  h.task = task.name();
  h.identity = task.identity();
  h.step = step;
  h.rng = rng;
  h.steps = opt.steps;
  h.seed = opt.seed;
  h.seconds = seconds;
  writeContainer(path, kCheckpointMagic, kCheckpointVersion, h.toJson(), blob.str());
}

// Returns the step stored; restores everything else in place (`seconds`: the time trained).
// `bytes`: the file's (read by rank 0 and sent to every rank).
int64_t loadCheckpoint(const std::string& path, const std::string& bytes, TrainingTask& task, torch::optim::Optimizer& optim,
                       std::mt19937_64& rng, const torch::Device& device, double& seconds, const ProcessGroup& group, uint64_t seed) {
  const Container c = parseContainer(bytes, path, kCheckpointMagic, kCheckpointVersion, "checkpoint");
  // The header is validated whole before the body touches the task.
  const CheckpointHeader h = CheckpointHeader::fromJson(c.header, path);
  if (h.task != task.name()) fail(path + ": checkpoint of task '" + h.task + "', not '" + task.name() + "'");
  if (!h.identity.empty() && h.identity != task.identity()) fail(path + ": checkpoint of " + h.identity + ", not of " + task.identity());
  try {
    std::istringstream blob(c.body);
    torch::serialize::InputArchive ar;
    ar.load_from(blob, device);
    torch::serialize::InputArchive model_ar, ema_ar, optim_ar;
    ar.read("model", model_ar);
    ar.read("ema", ema_ar);
    ar.read("optimizer", optim_ar);
    nn::loadModuleChecked(task.model(), model_ar, path + " (model)");
    nn::loadModuleChecked(task.emaModel(), ema_ar, path + " (EMA model)");
    optim.load(optim_ar);
    for (auto& [name, m] : task.extraModules()) {
      torch::serialize::InputArchive extra;
      ar.read("extra." + name, extra);
      nn::loadModuleChecked(*m, extra, path + " (" + name + ")");
    }
    {
      torch::serialize::InputArchive state;  // absent in checkpoints of tasks without state
      if (ar.try_read("task_state", state)) task.loadState(state);
    }
    // Each rank's own random state when the checkpoint has it (written by as many ranks);
    // otherwise rank 0 takes the stored one and the others a seed of their own.
    torch::Tensor state, ranks;
    ar.read("torch_rng", state);
    if (group.rank() > 0) state = ar.try_read("torch_rng_ranks", ranks) && ranks.size(0) == group.size() ? ranks[group.rank()] : torch::Tensor();
    if (state.defined()) {
      auto gen = at::detail::getDefaultCPUGenerator();
      std::lock_guard<std::mutex> lock(gen.mutex());
      gen.set_state(state.to(torch::kCPU));
    } else {
      torch::manual_seed(seed + uint64_t(group.rank()) * 1000003u + uint64_t(h.step));
    }
  } catch (const c10::Error& e) {
    fail(path + ": checkpoint does not fit this model (" + std::string(e.what_without_backtrace()).substr(0, 300) + ")");
  }
  rng = h.rng;
  seconds = h.seconds;
  return h.step;
}

// Keeps the header and the rows with step <= `step` (after a resume).
void truncateCsv(const std::string& path, int64_t step) {
  std::ifstream in(path);
  if (!in) return;
  std::string line, out;
  bool first = true;
  while (std::getline(in, line)) {
    if (first || std::atoll(line.c_str()) <= step) out += line + "\n";
    first = false;
  }
  writeFileAtomic(path, out);
}

}  // namespace

torch::Device Trainer::pickDevice(const std::string& name) {
  if (name == "cpu") return torch::kCPU;
  if (name == "cuda") {
    if (!torch::cuda::is_available()) fail("--device cuda: no CUDA device (or this libtorch was built without CUDA)");
    return torch::kCUDA;
  }
  if (name == "auto") return torch::cuda::is_available() ? torch::Device(torch::kCUDA) : torch::Device(torch::kCPU);
  fail("--device must be auto, cpu or cuda, not '" + name + "'");
}

double learningRate(const TrainerOptions& o, int64_t step) {
  const int64_t drop_step = int64_t(std::llround(o.lr_drop_at * o.steps));
  double lr = o.lr_decay_every > 0 ? o.lr * std::pow(o.lr_decay_gamma, double(step / o.lr_decay_every))
                                   : o.lr * (step >= drop_step ? o.lr_gamma : 1.0);
  if (o.lr_warmup > 0 && step < o.lr_warmup) lr *= double(step + 1) / double(o.lr_warmup);
  return lr;
}

double emaDecay(const TrainerOptions& o, int64_t step) {
  return o.ema_warmup ? std::min(o.ema_decay, (1.0 + double(step)) / (10.0 + double(step))) : o.ema_decay;
}

Trainer::Trainer(TrainerOptions options) : opt_(std::move(options)) {}

namespace {

// The settings every rank must share (each is a collective's schedule or the update's maths).
std::string settingsText(const TrainerOptions& o, TrainingTask& task, int world) {
  std::ostringstream t;
  t << "ranks " << world << " task " << task.identity() << " steps " << o.steps << " lr " << o.lr << " weight_decay " << o.weight_decay
    << " grad_clip " << o.grad_clip << " ema " << o.ema_decay << (o.ema_warmup ? " ema_warmup" : "") << " lr_drop " << o.lr_drop_at << ' '
    << o.lr_gamma << " warmup " << o.lr_warmup << " decay " << o.lr_decay_every << ' ' << o.lr_decay_gamma << " log " << o.log_every
    << " checkpoint " << o.checkpoint_every << " validate " << o.validate_every << " seed " << o.seed << " device " << o.device
    << (o.resume ? " resume" : "") << " stop_after " << o.stop_after << ' ' << o.stop_after_minutes << " | " << task.fingerprint();
  return t.str();
}

// Every tensor of the modules (parameters and buffers), for broadcasting.
std::vector<torch::Tensor> moduleTensors(const std::vector<torch::nn::Module*>& modules) {
  std::vector<torch::Tensor> out;
  for (torch::nn::Module* m : modules) {
    for (auto& p : m->parameters()) out.push_back(p);
    for (auto& b : m->buffers()) out.push_back(b);
  }
  return out;
}

// One call of Trainer::run: the output folder, the optimiser and the EMA, a resume, then the
// steps, each optimised, logged, checkpointed and validated as the options say.
class TrainingRun {
 public:
  TrainingRun(const TrainerOptions& opt, TrainingTask& task)
      : opt_(opt), task_(task), ckpt_(opt.out_dir + "/checkpoint.mck"), csv_(opt.out_dir + "/losses.csv"),
        vcsv_(opt.out_dir + "/validation.csv"), rng_(opt.seed) {
    group_ = opt_.group ? opt_.group : ProcessGroup::connect(DistributedOptions{});
    rank0_ = group_->rank() == 0;
    if (opt_.out_dir.empty()) fail("training: no output folder given");
    std::error_code ec;
    if (rank0_) fs::create_directories(opt_.out_dir, ec);
    if (ec) fail(opt_.out_dir + ": cannot create output folder (" + ec.message() + ")");
    const torch::Device device = Trainer::pickDevice(opt_.device);
    task_.to(device);
    torch::manual_seed(opt_.seed);
    if (group_->distributed()) {
      if (!task_.shard(*group_)) fail(task_.name() + ": this task cannot be trained on several ranks (--world-size 1)");
      group_->requireSame("training settings", settingsText(opt_, task_, group_->size()));
    }
    params_ = task_.parameters();
    optim_ = std::make_unique<torch::optim::AdamW>(
        params_, torch::optim::AdamWOptions(opt_.lr).betas({0.9, 0.999}).weight_decay(opt_.weight_decay));
    if (!opt_.resume) {
      // The same initial weights on every rank: rank 0's.
      std::vector<torch::nn::Module*> modules = {&task_.model()};
      for (auto& [name, m] : task_.extraModules()) modules.push_back(m);
      group_->broadcast(moduleTensors(modules), "sending rank 0's initial weights");
    }
    {
      // The EMA starts as a copy of the model.
      torch::NoGradGuard ng;
      auto src = task_.model().named_parameters(), dst = task_.emaModel().named_parameters();
      for (auto& kv : src) dst[kv.key()].copy_(kv.value());
    }
    if (opt_.resume) {
      // Rank 0 reads the checkpoint and sends it: the other ranks' machines need no copy.
      std::string bytes;
      if (rank0_ && fs::exists(ckpt_)) bytes = readFile(ckpt_);
      bytes = group_->broadcastBytes(bytes, "sending the checkpoint");
      if (bytes.empty())
        fail(rank0_ ? ckpt_ + ": no checkpoint to resume from" : "--resume: rank 0 has no checkpoint to resume from (" + ckpt_ + " there)");
      start_ = loadCheckpoint(ckpt_, bytes, task_, *optim_, rng_, device, seconds_before_, *group_, opt_.seed);
      if (rank0_) {
        truncateCsv(csv_, start_);
        truncateCsv(vcsv_, start_);
      }
    } else {
      if (rank0_) {
        fs::remove(csv_, ec);
        fs::remove(vcsv_, ec);
      }
      // Each rank its own dropout masks and noise (rank 0 keeps the single process's stream).
      if (group_->rank() > 0) torch::manual_seed(opt_.seed + uint64_t(group_->rank()) * 1000003u);
    }
    if (group_->distributed()) reducer_ = std::make_unique<GradientReducer>(group_, params_, group_->bucketMb());
    end_ = opt_.stop_after > 0 ? std::min(opt_.steps, start_ + opt_.stop_after) : opt_.steps;
  }

  TrainResult run() {
    try {
      return loop();
    } catch (...) {
      // A rank that fails leaves the others' collectives unfinished: its group must not wait for
      // them at destruction (the process's exit closes the connections, which stops the others).
      ProcessGroup::abandon(group_);
      if (reducer_) reducer_.release();  // NOLINT: kept to the exit with the group it points into
      throw;
    }
  }

 private:
  const TrainerOptions& opt_;
  TrainingTask& task_;
  const std::string ckpt_, csv_, vcsv_;
  std::mt19937_64 rng_;
  std::shared_ptr<ProcessGroup> group_;
  bool rank0_ = true;
  std::unique_ptr<GradientReducer> reducer_;
  std::vector<torch::Tensor> params_, clipped_;
  std::unique_ptr<torch::optim::AdamW> optim_;
  torch::OrderedDict<std::string, torch::Tensor> ema_params_, model_params_;
  int64_t start_ = 0, end_ = 0;
  double seconds_before_ = 0;  // trained in earlier runs of this output folder
  std::chrono::steady_clock::time_point t0_;
  TrainResult result_;
  std::vector<std::string> columns_;
  std::map<std::string, double> sums_;  // losses over the steps since the last CSV row
  int in_window_ = 0;
  int skipped_in_a_row_ = 0;
  bool stop_ = false;  // Ctrl-C on this rank or any other: stop after this step
  bool checkpoint_due_ = false;  // --checkpoint-minutes have passed (on rank 0): checkpoint after this step
  std::chrono::steady_clock::time_point last_checkpoint_;

  double trained() const { return seconds_before_ + std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count(); }

  TrainResult loop() {
    SigintScope sigint;
    ProgressBar bar(task_.name(), opt_.steps - start_, opt_.progress && rank0_);
    t0_ = last_checkpoint_ = std::chrono::steady_clock::now();
    ema_params_ = task_.emaModel().named_parameters();
    // Frozen parameters keep their values in the average too (x d + x (1 - d) rounds off x).
    model_params_.clear();
    for (const auto& kv : task_.model().named_parameters())
      if (kv.value().requires_grad()) model_params_.insert(kv.key(), kv.value());
    clipped_ = task_.clippedParameters();
    int64_t step = start_;
    for (; step < end_; ++step) {
      const double lr = learningRate(opt_, step);
      for (auto& g : optim_->param_groups()) static_cast<torch::optim::AdamWOptions&>(g.options()).lr(lr);
      const auto losses = optimise(step);
      for (const auto& [k, v] : losses) sums_[k] += v;
      sums_["lr"] += lr;
      ++in_window_;
      bar.add();
      if (in_window_ == opt_.log_every || step + 1 == end_) logLosses(step + 1, bar);
      const bool last = step + 1 == end_;
      if (stop_ || last || checkpoint_due_ || (opt_.checkpoint_every > 0 && (step + 1) % opt_.checkpoint_every == 0)) {
        if (group_->distributed()) {
          // Rank 0's weights on every rank again: ranks on machines that round differently
          // (another instruction set) would otherwise drift apart.
          group_->broadcast(moduleTensors({&task_.model(), &task_.emaModel()}), "sending rank 0's weights");
        }
        saveCheckpoint(ckpt_, task_, *optim_, step + 1, rng_, opt_, trained(), *group_);
        last_checkpoint_ = std::chrono::steady_clock::now();
        if (rank0_) writeLossPlot(csv_, opt_.out_dir + "/losses.svg", task_.name() + " losses");  // curves while it runs
      }
      if (!last && opt_.validate_every > 0 && (step + 1) % opt_.validate_every == 0) validate(step + 1);
      if (stop_ && !last) {
        ++step;
        result_.interrupted = true;
        break;
      }
    }
    bar.finish();
    if (!result_.interrupted && step == opt_.steps) validate(step);
    if (rank0_) writeLossPlot(csv_, opt_.out_dir + "/losses.svg", task_.name() + " losses");
    result_.steps_done = step;
    result_.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count();
    return result_;
  }

  // The losses' values averaged over the ranks (with several), whether any rank was
  // interrupted and whether rank 0's clock calls for a checkpoint or the end of the run (one sum
  // for all).
  std::map<std::string, double> rankMeans(const std::map<std::string, torch::Tensor>& losses) {
    std::map<std::string, double> out;
    const auto now = std::chrono::steady_clock::now();
    const auto minutesSince = [&](std::chrono::steady_clock::time_point t) { return std::chrono::duration<double>(now - t).count() / 60.0; };
    const bool due = rank0_ && opt_.checkpoint_minutes > 0 && minutesSince(last_checkpoint_) >= opt_.checkpoint_minutes;
    const bool time_up = rank0_ && opt_.stop_after_minutes > 0 && minutesSince(t0_) >= opt_.stop_after_minutes;
    if (!group_->distributed()) {
      for (const auto& [k, v] : losses) out[k] = v.item<double>();
      stop_ = g_interrupted != 0 || time_up;
      checkpoint_due_ = due;
      result_.out_of_time = time_up;
      return out;
    }
    auto packed = torch::empty({int64_t(losses.size()) + 3}, torch::kDouble);
    int64_t i = 0;
    for (const auto& [k, v] : losses) packed[i++] = v.detach().to(torch::kCPU, torch::kDouble).reshape({});
    packed[i] = g_interrupted ? 1.0 : 0.0;
    packed[i + 1] = due ? 1.0 : 0.0;
    packed[i + 2] = time_up ? 1.0 : 0.0;
    group_->allReduceSum(packed, "averaging the losses");
    i = 0;
    for (const auto& [k, v] : losses) out[k] = packed[i++].item<double>() / group_->size();
    result_.out_of_time = packed[i + 2].item<double>() > 0;
    stop_ = packed[i].item<double>() > 0 || result_.out_of_time;
    checkpoint_due_ = packed[i + 1].item<double>() > 0;
    return out;
  }

  // One optimisation step's losses, backward pass and update (with the EMA), or a skipped step.
  std::map<std::string, double> optimise(int64_t step) {
    task_.model().train();
    const bool detect = opt_.detect_anomaly_from > 0 && step + 1 >= opt_.detect_anomaly_from;
    if (detect) torch::autograd::AnomalyMode::set_enabled(true);
    auto losses = task_.step(rng_, step);
    const std::map<std::string, double> means = rankMeans(losses);
    // A diverged loss would carry NaN into the weights, the checkpoint and any bundle made from
    // it: stop before the step, keeping the last checkpoint as it was.
    const double total = means.at("total");
    if (!std::isfinite(total))
      fail(opt_.out_dir + ": the loss is not finite at step " + std::to_string(step + 1) + " (" + std::to_string(total) +
           "); training stopped, the last checkpoint is unchanged (try a lower --lr)");
    optim_->zero_grad();
    if (reducer_) reducer_->prepare();
    try {
      losses.at("total").backward();
    } catch (const std::exception& e) {
      if (!detect) throw;
      std::string what = e.what();
      what = what.substr(0, what.find('\n'));
      fail(opt_.out_dir + ": anomaly detection at step " + std::to_string(step + 1) + " (loss " + std::to_string(total) + "): " + what);
    }
    if (reducer_) reducer_->finish();  // every rank's gradient is now the ranks' mean
    // A finite loss can still give a gradient that is not (one batch's numerical accident, such as
    // a square root at zero): that step would put NaN into every weight, so it is skipped, and
    // kMaxSkippedInARow such steps in a row stop the run.
    if (!gradientsFinite(params_)) {
      ++result_.skipped_steps;
      if (rank0_)
        std::fprintf(stderr, "\n%s: step %lld skipped: its gradient is not finite (loss %.6g; %lld skipped so far)\n", opt_.out_dir.c_str(),
                     (long long)(step + 1), total, (long long)result_.skipped_steps);
      if (++skipped_in_a_row_ >= kMaxSkippedInARow)
        fail(opt_.out_dir + ": the gradient is not finite at " + std::to_string(kMaxSkippedInARow) + " steps in a row (up to step " +
             std::to_string(step + 1) + "); training stopped, the last checkpoint is unchanged (try a lower --lr)");
      optim_->zero_grad();
    } else {
      skipped_in_a_row_ = 0;
      if (opt_.grad_clip > 0) torch::nn::utils::clip_grad_norm_(clipped_, opt_.grad_clip);
      optim_->step();
      torch::NoGradGuard ng;
      const double decay = emaDecay(opt_, step);
      for (auto& kv : model_params_) ema_params_[kv.key()].mul_(decay).add_(kv.value(), 1.0 - decay);
    }
    return means;
  }

  // A row of losses.csv (the mean of each loss since the last row) and the progress bar's status.
  void logLosses(int64_t steps_done, ProgressBar& bar) {
    if (columns_.empty())
      for (const auto& [k, v] : sums_) columns_.push_back(k);
    std::string status, row = std::to_string(steps_done);
    for (const auto& c : columns_) {
      const double avg = sums_[c] / in_window_;
      std::ostringstream v;
      v << "," << avg;
      row += v.str();
      result_.last_losses[c] = avg;
      if (c == "total" || (c != "lr" && status.size() < 60)) {
        char b[64];
        std::snprintf(b, sizeof b, " %s %.4g", c.c_str(), avg);
        status += b;
      }
    }
    sums_.clear();
    in_window_ = 0;
    if (!rank0_) return;
    const bool fresh = !fs::exists(csv_);
    std::ofstream out(csv_, std::ios::app);
    if (fresh) {
      out << "step";
      for (const auto& c : columns_) out << "," << c;
      out << "\n";
    }
    out << row << "\n";
    bar.setStatus(status);
  }

  // Validation with the EMA model, on rank 0: a row of validation.csv (step, hours, the task's
  // figures). The other ranks go on to the next step and wait there.
  void validate(int64_t step) {
    if (!rank0_) return;
    task_.emaModel().eval();
    auto v = task_.validate();
    result_.last_validation = v;
    const bool fresh = !fs::exists(vcsv_);
    // A resumed run keeps its file's columns (a figure added by a newer build is left out, one it
    // no longer computes is nan), so every row matches the header.
    std::vector<std::string> columns;
    if (!fresh) {
      std::ifstream in(vcsv_);
      std::string header, name;
      std::getline(in, header);
      std::istringstream names(header);
      for (int i = 0; std::getline(names, name, ','); ++i)
        if (i >= 2) columns.push_back(name);
    } else {
      for (const auto& [k, x] : v) columns.push_back(k);
    }
    std::ofstream out(vcsv_, std::ios::app);
    if (fresh) {
      out << "step,hours";
      for (const auto& k : columns) out << "," << k;
      out << "\n";
    }
    const double hours = trained() / 3600.0;
    out << step << "," << hours;
    for (const auto& k : columns) {
      auto it = v.find(k);
      out << ",";
      if (it == v.end()) out << "nan";
      else out << it->second;
    }
    out << "\n";
    out.close();
    if (opt_.on_validated) opt_.on_validated(step, hours);
  }
};

}  // namespace

TrainResult Trainer::run(TrainingTask& task) { return TrainingRun(opt_, task).run(); }

bool gradientsFinite(const std::vector<torch::Tensor>& params) {
  // One sum over every gradient: finite exactly when each of them is (a NaN or an infinity
  // carries through), at the cost of one read of the gradients.
  torch::NoGradGuard ng;
  double sum = 0;
  for (const auto& p : params)
    if (p.grad().defined()) sum += p.grad().sum().item<double>();
  return std::isfinite(sum);
}

bool writeLossPlot(const std::string& csv_path, const std::string& svg_path, const std::string& title) {
  CsvTable t;
  try {
    t = readCsvTable(csv_path);
  } catch (const Error&) {
    return false;
  }
  if (t.names.empty() || t.rows() == 0) return false;
  const std::vector<double>& steps = t.columns[t.names[0]];
  std::vector<Curve> curves;
  for (size_t i = 1; i < t.names.size(); ++i)
    if (t.names[i] != "lr") curves.push_back({t.names[i], steps, t.columns[t.names[i]]});
  LinePlotOptions o;
  o.title = title;
  o.x_label = "step";
  o.log_y = true;
  return writeLinePlot(svg_path, curves, o);
}

}  // namespace mocha::train
