// The one training loop shared by every stage: AdamW, step learning-rate decay, gradient
// clipping, an exponential moving average of the weights, checkpoints (atomic, exact resume),
// Ctrl-C handling, a progress bar, a CSV of every logged loss and an SVG loss plot.
//
// A stage supplies a TrainingTask: its modules, one optimisation step's losses, and validation.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <functional>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "mocha/format/checkpoint.h"
#include "mocha/train/distributed.h"

namespace mocha::train {

struct TrainerOptions {
  std::string out_dir;          // checkpoint.mck, losses.csv, losses.svg, trainer.json go here
  int64_t steps = 10000;        // optimisation steps in all
  double lr = 1e-4;             // AdamW, betas (0.9, 0.999), as the reference
  double weight_decay = 1e-4;
  double grad_clip = 1.0;       // max L2 norm of the clipped parameters' gradients (0 = off)
  double ema_decay = 0.999;     // 0 = no averaging: the "EMA" model is a copy of the model
  // Warm the EMA up: decay min(ema_decay, (1 + step) / (10 + step)), so that early validations
  // and snapshots are of recent weights, not mostly of the initial ones (at step 1,000 a plain
  // 0.999 average still holds 37 % of them). false: the reference's constant decay.
  bool ema_warmup = false;
  double lr_drop_at = 0.8;      // fraction of `steps` after which lr *= lr_gamma (reference: epoch 100 of 125)
  double lr_gamma = 0.1;
  // Linear learning-rate warm-up over the first lr_warmup steps (from lr / lr_warmup to lr);
  // 0 = none (the reference).
  int64_t lr_warmup = 0;
  // Exponential decay instead (stage 2's reference): lr *= lr_decay_gamma every lr_decay_every
  // steps; 0 = the step drop above.
  int64_t lr_decay_every = 0;
  double lr_decay_gamma = 0.99;
  int log_every = 10;           // steps per CSV row (losses averaged over them)
  int checkpoint_every = 250;   // steps (a few minutes of stage 1 on two cores)
  // Also a checkpoint whenever this many minutes of wall clock have passed since the last one
  // (0 = by steps only): for machines whose speed is not known in advance, or a lease that may
  // end at any minute. With several ranks rank 0's clock decides, for all of them.
  double checkpoint_minutes = 0;
  int validate_every = 1000;    // steps (0 = only at the end)
  uint64_t seed = 1777;         // the reference's seed
  std::string device = "auto";  // auto (CUDA when available), cpu, cuda
  bool resume = false;          // continue from out_dir/checkpoint.mck
  bool progress = true;
  int64_t stop_after = 0;       // stop (with a checkpoint) after this many steps in this run; 0 = run to the end
  // Stop (with a checkpoint, as on Ctrl-C) after the step during which this many minutes of this
  // run's wall clock have passed (stage 2: each character's run); 0 = no limit. A lease of
  // fixed length, say. Rank 0's clock.
  double stop_after_minutes = 0;
  // From this step (counted from 1) on, autograd's anomaly detection runs: a backward pass that
  // makes a NaN stops the run naming the operation (slow: for diagnosing a skipped step; 0 = off).
  int64_t detect_anomaly_from = 0;
  // Called after each validation with the step and the hours trained (e.g. to write a snapshot
  // of the EMA model).
  std::function<void(int64_t step, double hours)> on_validated;
  // Data-parallel training over this group's ranks (distributed.h; null = this process alone).
  // Every rank runs Trainer::run with the same options; rank 0 alone writes files, logs,
  // validates and calls on_validated. The task must support sharding (TrainingTask::shard).
  std::shared_ptr<ProcessGroup> group;
};

// The learning rate of step `step` (from 0) under `o`'s schedule: warm-up, then the step drop or
// the exponential decay.
double learningRate(const TrainerOptions& o, int64_t step);
// The EMA decay of step `step` (from 0) under `o`.
double emaDecay(const TrainerOptions& o, int64_t step);

class TrainingTask {
 public:
  virtual ~TrainingTask() = default;
  virtual std::string name() const = 0;
  // What a checkpoint must have been written for to be resumed by this task (saved in its
  // header; e.g. stage 2's character, whose matchers all have the same shapes). Default: name().
  virtual std::string identity() const { return name(); }
  // Parameters the optimiser updates, and those whose gradient norm is clipped.
  virtual std::vector<torch::Tensor> parameters() = 0;
  virtual std::vector<torch::Tensor> clippedParameters() = 0;
  // The module whose weights the EMA follows, and its EMA copy (same structure).
  virtual torch::nn::Module& model() = 0;
  virtual torch::nn::Module& emaModel() = 0;
  // Other modules saved in checkpoints (e.g. a projection head).
  virtual std::vector<std::pair<std::string, torch::nn::Module*>> extraModules() { return {}; }
  virtual void to(const torch::Device& device) = 0;
  // One step's losses; "total" is minimised. `rng` draws the batch; `step` counts from 0.
  virtual std::map<std::string, torch::Tensor> step(std::mt19937_64& rng, int64_t step) = 0;
  // State a task carries between steps (e.g. a rollout in progress), saved in checkpoints.
  virtual void saveState(torch::serialize::OutputArchive&) {}
  virtual void loadState(torch::serialize::InputArchive&) {}
  // Validation figures with the EMA model (names become CSV columns).
  virtual std::map<std::string, double> validate() = 0;
  // Data parallelism: from now on, step() computes this rank's slice of the global batch (the
  // same sampler state on every rank draws the same global batch), and saveState() gathers the
  // slices (a collective: every rank calls it). false: the task cannot be spread.
  virtual bool shard(ProcessGroup&) { return false; }
  // What every rank must agree on besides the trainer's options (the data, the shapes); the
  // ranks compare it before the first step.
  virtual std::string fingerprint() const { return identity(); }
};

// Steps whose gradient is not finite are skipped (Trainer::run); this many in a row stop the run.
constexpr int kMaxSkippedInARow = 5;

struct TrainResult {
  int64_t steps_done = 0;
  int64_t skipped_steps = 0;  // steps of this run whose gradient was not finite (not applied)
  bool interrupted = false;   // stopped before its last step (Ctrl-C or the time limit): resume it
  bool out_of_time = false;   // ... by TrainerOptions::stop_after_minutes
  std::map<std::string, double> last_losses, last_validation;
  double seconds = 0;
};

// True when every parameter's gradient is finite (or undefined): all the optimiser updates.
bool gradientsFinite(const std::vector<torch::Tensor>& params);

class Trainer {
 public:
  explicit Trainer(TrainerOptions options);
  TrainResult run(TrainingTask& task);
  static torch::Device pickDevice(const std::string& name);  // throws mocha::Error

 private:
  TrainerOptions opt_;
};

// With several ranks (TrainerOptions::group) the losses logged are the ranks' means, a step is
// skipped on every rank or none, Ctrl-C on any rank stops every rank after the same step, and the
// weights are broadcast from rank 0 at the start, after a resume and at each checkpoint (so
// machines whose instruction sets round differently cannot drift apart). A checkpoint written by
// W ranks resumes with any number of ranks; with the same number, exactly.
//
// validation.csv: step, hours (wall-clock hours trained up to that step, over every resume,
// validation included), then the task's figures.
// Checkpoint file: checkpoint.h's container and header (a checkpoint without "identity" is
// accepted by name alone), then the torch archive (modules, EMA, optimiser, task state, torch RNG
// state).

// Writes an SVG plot of the CSV columns (log-scale y) next to it. Returns false if no data.
bool writeLossPlot(const std::string& csv_path, const std::string& svg_path, const std::string& title);

}  // namespace mocha::train
