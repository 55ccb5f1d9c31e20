// mocha: motion characterization (MOCHA, SIGGRAPH Asia 2023) from the command line.
#include <cstdio>
#include <exception>

#include <c10/util/Exception.h>

#include "mocha/core/error.h"
#include "commands.h"

int main(int argc, char** argv) {
  CLI::App app{"mocha: turn neutral motion into a character's style and proportions (MOCHA, SIGGRAPH Asia 2023)"};
  app.require_subcommand(1);
  app.set_version_flag("--version", "mocha 0.1.0");
  mocha::cli::addBvhCommands(app);
  mocha::cli::addProfileCommands(app);
  mocha::cli::addDatasetCommands(app);
  mocha::cli::addModelCommands(app);
  mocha::cli::addTrainCommands(app);
  mocha::cli::addCharacterizeCommands(app);
  mocha::cli::addEvalCommands(app);
  mocha::cli::addPlotCommands(app);
  mocha::cli::addViewCommands(app);
  mocha::cli::addLiveCommands(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const mocha::Error& e) {
    std::fprintf(stderr, "mocha: error: %s\n", e.what());
    return 1;
  } catch (const c10::Error& e) {
    std::fprintf(stderr, "mocha: error (libtorch): %s\n", e.what_without_backtrace());
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "mocha: error: %s\n", e.what());
    return 1;
  }
  return 0;
}
