// Subcommands of the mocha tool. Each add* registers its options and a callback on the app;
// the work itself lives in the runtime and offline libraries.
#pragma once

#include <CLI/CLI.hpp>

namespace mocha::cli {

void addBvhCommands(CLI::App& app);
void addProfileCommands(CLI::App& app);
void addDatasetCommands(CLI::App& app);
void addModelCommands(CLI::App& app);
void addTrainCommands(CLI::App& app);
void addCharacterizeCommands(CLI::App& app);
void addEvalCommands(CLI::App& app);
void addPlotCommands(CLI::App& app);
void addViewCommands(CLI::App& app);
void addLiveCommands(CLI::App& app);

}  // namespace mocha::cli
