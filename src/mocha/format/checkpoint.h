// A training checkpoint's framing and header, without libtorch: the container (format/container.h) with magic
// "MOCHACKP", and a JSON header naming the task, what it was written for, the step and the
// batch sampler's random state. The trainer (trainer.h) writes the body, libtorch's archive of the
// weights, optimiser and task state, and reads it back only after the header has been validated.
#pragma once

#include <cstdint>
#include <random>
#include <string>
#include <string_view>

namespace mocha::train {

constexpr uint32_t kCheckpointVersion = 1;
extern const char kCheckpointMagic[8];

struct CheckpointHeader {
  std::string task;      // TrainingTask::name()
  std::string identity;  // TrainingTask::identity(); empty in checkpoints written before it existed
  int64_t step = 0;      // steps done
  std::mt19937_64 rng;   // the batch sampler's state after `step` steps
  int64_t steps = 0;     // the run's planned steps
  uint64_t seed = 0;
  // Wall-clock seconds the run has trained for up to `step`, over every resume (0 in checkpoints
  // written before it was kept): the time axis of the time-to-quality curves.
  double seconds = 0;

  // JSON (core/json.h). fromJson validates every field (types, ranges, the random state's text)
  // and throws mocha::Error naming `source` and the field.
  std::string toJson() const;
  static CheckpointHeader fromJson(const std::string& text, const std::string& source);
};


}  // namespace mocha::train
