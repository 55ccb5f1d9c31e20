// Tiny trained models for the tests of the runtime, training, evaluation and the tools (built once
// per process). Synthetic datasets on disk are data_fixtures.h.
#pragma once

#include <string>
#include <vector>

#include "mocha/data/dataset_cache.h"
#include "mocha/train/stage1.h"
#include "mocha/train/stage2.h"
#include "data_fixtures.h"

namespace mocha::test {

// A small dataset cache (contents walk and run, styles normal and proud, 10 takes of 60 frames at
// 30 fps, window 16) with characters normal, proud and giant (proud at 1.3x), and stage-1
// options for a tiny generator (C = 16).
struct ToySetup {
  DatasetCache cache;
  train::Stage1Options stage1;
};
ToySetup makeToySetup();

// Trainer options for tests: `steps`, CPU, no progress, a CSV row per step.
train::TrainerOptions toyTrainerOptions(const std::string& dir, int64_t steps);

// Stage-2 options for the toy (batch 4, rollout 4, dense sequences, small database).
train::Stage2Options toyStage2Options(const std::string& character);

// A stage-1 bundle trained for 3 steps on the toy, and one with the characters `proud` and
// `giant` added by stage 2 (2 iterations each); built once per process.
const std::string& toyStage1Bundle();
const std::string& toyCharacterBundle();

}  // namespace mocha::test
