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
#include <nlohmann/json.hpp>
#include <sstream>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/data/plot.h"
#include "mocha/data/progress.h"
#include "mocha/format/container.h"
#include "mocha/nn/generator.h"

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

void saveCheckpoint(const std::string& path, TrainingTask& task, torch::optim::Optimizer& optim, int64_t step,
                    const std::mt19937_64& rng, const TrainerOptions& opt, double seconds) {
  // Never a checkpoint with NaN or infinite weights: the previous one stays.
  for (torch::nn::Module* m : {&task.model(), &task.emaModel()})
    for (const auto& p : m->named_parameters())
      if (!torch::isfinite(p.value()).all().item<bool>())
        fail(path + ": weights not finite after step " + std::to_string(step) + " ('" + p.key() +
             "'); training stopped, the last checkpoint is unchanged (try a lower --lr)");
  torch::serialize::OutputArchive ar;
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
  {
    torch::serialize::OutputArchive state;
    task.saveState(state);
    ar.write("task_state", state);
  }
  {
    auto gen = at::detail::getDefaultCPUGenerator();
    std::lock_guard<std::mutex> lock(gen.mutex());
    ar.write("torch_rng", gen.get_state());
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
int64_t loadCheckpoint(const std::string& path, TrainingTask& task, torch::optim::Optimizer& optim, std::mt19937_64& rng,
                       const torch::Device& device, double& seconds) {
  const Container c = readContainer(path, kCheckpointMagic, kCheckpointVersion, "checkpoint");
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
    torch::Tensor state;
    ar.read("torch_rng", state);
    auto gen = at::detail::getDefaultCPUGenerator();
    std::lock_guard<std::mutex> lock(gen.mutex());
    gen.set_state(state.to(torch::kCPU));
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

TrainResult Trainer::run(TrainingTask& task) {
  if (opt_.out_dir.empty()) fail("training: no output folder given");
  std::error_code ec;
  fs::create_directories(opt_.out_dir, ec);
  if (ec) fail(opt_.out_dir + ": cannot create output folder (" + ec.message() + ")");
  const std::string ckpt = opt_.out_dir + "/checkpoint.mck", csv = opt_.out_dir + "/losses.csv",
                    vcsv = opt_.out_dir + "/validation.csv";
  const torch::Device device = pickDevice(opt_.device);
  task.to(device);
  torch::manual_seed(opt_.seed);
  std::mt19937_64 rng(opt_.seed);

  auto params = task.parameters();
  torch::optim::AdamW optim(params, torch::optim::AdamWOptions(opt_.lr).betas({0.9, 0.999}).weight_decay(opt_.weight_decay));
  {
    // The EMA starts as a copy of the model.
    torch::NoGradGuard ng;
    auto src = task.model().named_parameters(), dst = task.emaModel().named_parameters();
    for (auto& kv : src) dst[kv.key()].copy_(kv.value());
  }
  int64_t start = 0;
  double seconds_before = 0;  // trained in earlier runs of this output folder
  if (opt_.resume) {
    if (!fs::exists(ckpt)) fail(ckpt + ": no checkpoint to resume from");
    start = loadCheckpoint(ckpt, task, optim, rng, device, seconds_before);
    truncateCsv(csv, start);
    truncateCsv(vcsv, start);
  } else {
    fs::remove(csv, ec);
    fs::remove(vcsv, ec);
  }
  const int64_t end = opt_.stop_after > 0 ? std::min(opt_.steps, start + opt_.stop_after) : opt_.steps;

  TrainResult result;
  SigintScope sigint;
  ProgressBar bar(task.name(), opt_.steps - start, opt_.progress);
  std::vector<std::string> columns;
  std::map<std::string, double> sums;
  int in_window = 0;
  const auto t0 = std::chrono::steady_clock::now();
  auto ema_params = task.emaModel().named_parameters();
  auto model_params = task.model().named_parameters();
  auto clipped = task.clippedParameters();
  const auto trained = [&] { return seconds_before + std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };

  auto validate = [&](int64_t step) {
    task.emaModel().eval();
    auto v = task.validate();
    result.last_validation = v;
    const bool fresh = !fs::exists(vcsv);
    std::ofstream out(vcsv, std::ios::app);
    if (fresh) {
      out << "step,hours";
      for (const auto& [k, x] : v) out << "," << k;
      out << "\n";
    }
    const double hours = trained() / 3600.0;
    out << step << "," << hours;
    for (const auto& [k, x] : v) out << "," << x;
    out << "\n";
    out.close();
    if (opt_.on_validated) opt_.on_validated(step, hours);
  };

  int64_t step = start;
  int skipped_in_a_row = 0;
  for (; step < end; ++step) {
    const double lr = learningRate(opt_, step);
    for (auto& g : optim.param_groups()) static_cast<torch::optim::AdamWOptions&>(g.options()).lr(lr);
    task.model().train();
    const bool detect = opt_.detect_anomaly_from > 0 && step + 1 >= opt_.detect_anomaly_from;
    if (detect) torch::autograd::AnomalyMode::set_enabled(true);
    auto losses = task.step(rng, step);
    // A diverged loss would carry NaN into the weights, the checkpoint and any bundle made from
    // it: stop before the step, keeping the last checkpoint as it was.
    const double total = losses.at("total").item<double>();
    if (!std::isfinite(total))
      fail(opt_.out_dir + ": the loss is not finite at step " + std::to_string(step + 1) + " (" + std::to_string(total) +
           "); training stopped, the last checkpoint is unchanged (try a lower --lr)");
    optim.zero_grad();
    try {
      losses.at("total").backward();
    } catch (const std::exception& e) {
      if (!detect) throw;
      std::string what = e.what();
      what = what.substr(0, what.find('\n'));
      fail(opt_.out_dir + ": anomaly detection at step " + std::to_string(step + 1) + " (loss " + std::to_string(total) + "): " + what);
    }
    // A finite loss can still give a gradient that is not (one batch's numerical accident, such as
    // a square root at zero): that step would put NaN into every weight, so it is skipped, and
    // kMaxSkippedInARow such steps in a row stop the run.
    if (!gradientsFinite(params)) {
      ++result.skipped_steps;
      std::fprintf(stderr, "\n%s: step %lld skipped: its gradient is not finite (loss %.6g; %lld skipped so far)\n", opt_.out_dir.c_str(),
                   (long long)(step + 1), total, (long long)result.skipped_steps);
      if (++skipped_in_a_row >= kMaxSkippedInARow)
        fail(opt_.out_dir + ": the gradient is not finite at " + std::to_string(kMaxSkippedInARow) + " steps in a row (up to step " +
             std::to_string(step + 1) + "); training stopped, the last checkpoint is unchanged (try a lower --lr)");
      optim.zero_grad();
    } else {
      skipped_in_a_row = 0;
      if (opt_.grad_clip > 0) torch::nn::utils::clip_grad_norm_(clipped, opt_.grad_clip);
      optim.step();
      torch::NoGradGuard ng;
      const double decay = emaDecay(opt_, step);
      for (auto& kv : model_params) ema_params[kv.key()].mul_(decay).add_(kv.value(), 1.0 - decay);
    }
    for (const auto& [k, v] : losses) sums[k] += v.item<double>();
    sums["lr"] += lr;
    ++in_window;
    bar.add();
    if (in_window == opt_.log_every || step + 1 == end) {
      const bool fresh = !fs::exists(csv);
      if (columns.empty())
        for (const auto& [k, v] : sums) columns.push_back(k);
      std::ofstream out(csv, std::ios::app);
      if (fresh) {
        out << "step";
        for (const auto& c : columns) out << "," << c;
        out << "\n";
      }
      out << step + 1;
      std::string status;
      for (const auto& c : columns) {
        const double avg = sums[c] / in_window;
        out << "," << avg;
        result.last_losses[c] = avg;
        if (c == "total" || (c != "lr" && status.size() < 60)) {
          char b[64];
          std::snprintf(b, sizeof b, " %s %.4g", c.c_str(), avg);
          status += b;
        }
      }
      out << "\n";
      bar.setStatus(status);
      sums.clear();
      in_window = 0;
    }
    const bool last = step + 1 == end;
    if (g_interrupted || last || (opt_.checkpoint_every > 0 && (step + 1) % opt_.checkpoint_every == 0)) {
      saveCheckpoint(ckpt, task, optim, step + 1, rng, opt_, trained());
      writeLossPlot(csv, opt_.out_dir + "/losses.svg", task.name() + " losses");  // curves while it runs
    }
    if (!last && opt_.validate_every > 0 && (step + 1) % opt_.validate_every == 0) validate(step + 1);
    if (g_interrupted) {
      ++step;
      result.interrupted = true;
      break;
    }
  }
  bar.finish();
  if (!result.interrupted && step == opt_.steps) validate(step);
  writeLossPlot(csv, opt_.out_dir + "/losses.svg", task.name() + " losses");
  result.steps_done = step;
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return result;
}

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
