// `--nproc N`: one command starts N training workers on this machine, ranks 0 .. N-1 of one
// process group (distributed.h) that meets at a free loopback port.
#pragma once

#include <string>
#include <vector>

namespace mocha::train {

// The environment variable a launched worker finds the number of workers on its machine in (so
// that each takes its share of the cores).
constexpr const char* kLocalWorldEnv = "MOCHA_LOCAL_WORLD";

// Runs this program (/proc/self/exe) with `args` (without argv[0]) plus "--world-size N --rank R
// --master 127.0.0.1:PORT" as `nproc` workers and waits for them. Rank 0 keeps this terminal's
// output; the others' standard output is discarded (their errors still show). Ctrl-C reaches
// every worker: they checkpoint after the same step and exit. When a worker fails, the others
// are told to stop, and killed after `grace_s` seconds.
// Returns 0 when every worker exited 0; otherwise throws mocha::Error naming the first that
// failed and how.
void launchLocalWorkers(const std::vector<std::string>& args, int nproc, double grace_s = 30);

// This process's command line without argv[0] (from /proc/self/cmdline), with `--flag VALUE`
// and `--flag=VALUE` removed.
std::vector<std::string> commandLineWithout(const std::string& flag);

}  // namespace mocha::train
