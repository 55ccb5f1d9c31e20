// Data-parallel scaling of stage-1 training on this machine: the same global batch trained by
// one process with T threads and by P processes (ranks over loopback Gloo, distributed.h) with
// T / P threads each, through the real trainer (Trainer::run with Stage1Task) on a dataset cache.
// Prints windows per second side by side and their ratio.
//
//   build/bench/distributed_train_bench --data CACHE.mdc [--config cpu|paper] [--batch 16 (global)]
//        [--steps 20] [--procs 2] [--threads T (default: all cores)] [--rounds 2] [--device cpu|cuda]
//
// Each run is a child process (forked before libtorch starts its threads), timed from its first
// step to its last (the loading and the rendezvous left out), the first 2 steps as a warm-up;
// the two kinds alternate for --rounds rounds and the faster run of each counts.
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <string>
#include <thread>

#include "mocha/core/error.h"
#include "mocha/data/dataset_cache.h"
#include "mocha/train/distributed.h"
#include "mocha/train/stage1.h"

using namespace mocha;

namespace {

struct Setup {
  std::string data, config = "cpu", device = "cpu";
  int batch = 16, steps = 20, procs = 2, threads = 0, port = 0, rounds = 2;
};

// Trains `steps` (+ 2 warm-up) steps as rank `rank` of `world`; the steps' seconds.
double trainRank(const Setup& s, const DatasetCache& cache, int rank, int world, int threads) {
  torch::set_num_threads(threads);
  train::DistributedOptions d;
  d.world_size = world;
  d.rank = rank;
  d.master = "127.0.0.1:" + std::to_string(s.port);
  d.timeout_s = 600;
  auto group = train::ProcessGroup::connect(d);
  train::Stage1Options o;
  o.generator = nn::GeneratorOptions::preset(s.config);
  o.generator.window = cache.features.window;
  o.batch = s.batch / world;
  train::Stage1Data data(cache, o);
  torch::manual_seed(1);
  train::Stage1Task task(data, o);
  char dir[] = "/tmp/mocha-dist-bench-XXXXXX";
  if (!mkdtemp(dir)) fail("cannot make a temporary folder");
  auto run = [&](int64_t steps, bool resume) {
    train::TrainerOptions t;
    t.out_dir = dir;
    t.steps = 1000000000;  // never reached: no final validation, a constant learning rate
    t.stop_after = steps;
    t.resume = resume;
    t.checkpoint_every = 1000000;
    t.validate_every = 0;
    t.progress = false;
    t.device = s.device;
    t.group = group;
    return train::Trainer(t).run(task).seconds;
  };
  // The warm-up's checkpoint is where the timed run resumes (its time includes writing one
  // checkpoint at the end).
  run(2, false);
  const double seconds = run(s.steps, true);
  std::filesystem::remove_all(dir);
  return seconds;
}

// Runs `world` children with `threads` each; rank 0's seconds (every rank waits for the slowest).
double measure(const Setup& base, const DatasetCache& cache, int world, int threads) {
  Setup s = base;
  static int runs = 0;
  s.port = 20000 + int(getpid() % 20000) + 2 * (++runs);
  int fds[2];
  if (pipe(fds) != 0) fail("pipe");
  std::vector<pid_t> kids;
  for (int r = 0; r < world; ++r) {
    const pid_t pid = fork();
    if (pid == 0) {
      close(fds[0]);
      double seconds = -1;
      try {
        seconds = trainRank(s, cache, r, world, threads);
      } catch (const std::exception& e) {
        std::fprintf(stderr, "rank %d: %s\n", r, e.what());
      }
      if (r == 0 && write(fds[1], &seconds, sizeof seconds) != sizeof seconds) _exit(3);
      _exit(seconds > 0 ? 0 : 1);
    }
    kids.push_back(pid);
  }
  close(fds[1]);
  double seconds = -1;
  if (read(fds[0], &seconds, sizeof seconds) != sizeof seconds) seconds = -1;
  close(fds[0]);
  for (pid_t k : kids) waitpid(k, nullptr, 0);
  if (seconds <= 0) fail("a run failed (its message is above)");
  return seconds;
}

}  // namespace

int main(int argc, char** argv) {
  Setup s;
  for (int i = 1; i < argc; ++i) {
    auto next = [&] { return i + 1 < argc ? std::string(argv[++i]) : std::string(); };
    const std::string a = argv[i];
    if (a == "--data") s.data = next();
    else if (a == "--config") s.config = next();
    else if (a == "--device") s.device = next();
    else if (a == "--batch") s.batch = std::atoi(next().c_str());
    else if (a == "--steps") s.steps = std::atoi(next().c_str());
    else if (a == "--procs") s.procs = std::atoi(next().c_str());
    else if (a == "--threads") s.threads = std::atoi(next().c_str());
    else if (a == "--rounds") s.rounds = std::atoi(next().c_str());
    else {
      std::fprintf(stderr, "usage: %s --data CACHE.mdc [--config cpu|paper] [--batch 16] [--steps 20] [--procs 2] [--threads T] [--rounds 2] [--device cpu|cuda]\n", argv[0]);
      return 2;
    }
  }
  const int cores = int(std::max(1u, std::thread::hardware_concurrency()));
  if (s.threads <= 0) s.threads = cores;
  if (s.data.empty() || s.procs < 2 || s.batch % s.procs != 0 || s.steps < 1 || s.threads < s.procs || s.rounds < 1) {
    std::fprintf(stderr, "--data is required; --procs >= 2 must divide --batch and be at most --threads\n");
    return 2;
  }
  try {
    const DatasetCache cache = readDatasetCache(s.data);
    std::printf("stage 1, config %s, global batch %d, %d timed steps, %s, %d cores\n", s.config.c_str(), s.batch, s.steps, s.device.c_str(), cores);
    // Interleaved, twice each, the faster run of each kept (a slower machine for a moment
    // touches both kinds alike).
    double one = 1e30, many = 1e30;
    for (int round = 0; round < s.rounds; ++round) {
      const double a = measure(s, cache, 1, s.threads), b = measure(s, cache, s.procs, s.threads / s.procs);
      std::printf("round %d: 1 x %d threads %.2f s/step, %d x %d threads %.2f s/step\n", round + 1, s.threads, a / s.steps, s.procs,
                  s.threads / s.procs, b / s.steps);
      one = std::min(one, a);
      many = std::min(many, b);
    }
    std::printf("1 process  x %d threads: %6.2f s/step  %6.2f windows/s\n", s.threads, one / s.steps, s.batch * s.steps / one);
    std::printf("%d processes x %d threads: %6.2f s/step  %6.2f windows/s\n", s.procs, s.threads / s.procs, many / s.steps,
                s.batch * s.steps / many);
    std::printf("processes / threads: %.2fx the windows per second\n", one / many);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
  return 0;
}
