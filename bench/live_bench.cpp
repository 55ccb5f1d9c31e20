// Several live performers on one machine, and receive-to-send latency (issue 20's figures).
//
// 1. Batching: N performers (N = 1, 2, 4, 8 by default), each a 60 Hz stream of a walk on the
//    model's own skeleton, through the stream library's Performer. Each round gives every
//    performer one frame; "batched" characterizes the round with characterizeAll (the networks
//    once for all N, Characterizer::pushBatch), "one by one" each performer's push() in turn. The
//    two run interleaved round by round on the same frames, so their ratio comes from the same
//    moments of the machine. A round must take under 1000/60 = 16.7 ms for N performers at 60 Hz.
// 2. Latency: a LiveSession with N VMC inputs on 127.0.0.1, fed at 60 Hz by a sender thread for
//    --seconds; the session's receive-to-send latency p50 and p99 (what `mocha live --status`
//    shows) and the frames it dropped for waiting too long.
// Both for the networks at every frame and at the model's rate (CharacterizerOptions::
// networks_at_model_rate, `--network-rate model`: the frames between extrapolated).
//
//   build/bench/live_bench [--model B] [--performers 1,2,4,8] [--rounds N] [--threads N] [--seconds S]
//                          [--rate HZ] [--character NAME]
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "mocha/core/error.h"
#include "mocha/format/model_bundle.h"
#include "mocha/format/network_motion.h"
#include "mocha/live/udp.h"
#include "mocha/live/vmc_rig.h"
#include "mocha/runtime/characterizer.h"
#include "mocha/stream/session.h"

using namespace mocha;

namespace {

double now() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

struct Percentiles {
  double median, p99;
};
Percentiles percentiles(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return {v[v.size() / 2], v[std::min(v.size() - 1, size_t(std::ceil(0.99 * double(v.size()))) - 1)]};
}

// A walk-like motion on the model's skeleton: its standing pose swinging, the hips moving forward.
Motion walk(const ModelBundle& model, double fps, int frames, int seed) {
  const HumanoidRig rig = modelRig(model, model.skeleton);
  Motion m;
  m.skeleton = model.skeleton;
  m.frame_time = 1.0 / fps;
  m.resize(frames);
  for (int f = 0; f < frames; ++f) {
    const double t = f / fps + 0.37 * seed;
    for (int j = 0; j < m.joints(); ++j) {
      const Quat swing = quatFromAxisAngle(normalize(Vec3{1, 0.2 * std::sin(j + seed), 0.1}), 0.25 * std::sin(2 * M_PI * t + 0.5 * j));
      m.rotation(f, j) = normalize(rig.standing[size_t(j)] * swing);
      m.position(f, j) = m.skeleton.offsets[size_t(j)];
    }
    m.position(f, 0) = m.skeleton.offsets[0] + Vec3{0.05 * std::sin(2 * M_PI * t), 0, 1.2 * t};
  }
  return m;
}

// Frame f of a walk as a VMC sender gives it: on the receiver's VMC rig (live::vmcSkeleton).
struct VmcWalk {
  Motion m;
  std::unique_ptr<live::VmcPoser> poser;
  std::shared_ptr<const Skeleton> rig;
  VmcWalk(const ModelBundle& model, double fps, int seed) : m(walk(model, fps, 600, seed)), poser(std::make_unique<live::VmcPoser>(modelRig(model, model.skeleton))) {
    rig = std::make_shared<const Skeleton>(live::vmcSkeleton(poser->frame(m, 0)));
  }
  stream::InputFrame frame(int f, double time) const {
    const live::VmcFrame v = poser->frame(m, f % m.frames);
    stream::InputFrame in;
    in.skeleton = rig;
    in.rotations.resize(size_t(rig->size()));
    in.positions.resize(size_t(rig->size()));
    live::vmcPose(v, *rig, in.rotations.data(), in.positions.data());
    in.time = time;
    in.received = time;
    return in;
  }
};

void batching(const ModelBundle& model, const std::string& character, const std::vector<int>& counts, int rounds, double rate, bool model_rate) {
  std::printf("1. batching: %d rounds of one %g Hz frame per performer, '%s', the networks at %s\n", rounds, rate, character.c_str(),
              model_rate ? "the model's rate (the frames between extrapolated)" : "every frame");
  std::printf("   %-10s %22s %22s %9s %16s\n", "performers", "batched ms/round", "one by one ms/round", "ratio", "max rate batched");
  for (int n : counts) {
    stream::PerformerOptions o;
    o.characterizer.character = character;
    o.stream_fps = rate;
    o.max_delay = 1e9;  // the bench's clock is its own
    o.characterizer.networks_at_model_rate = model_rate;
    std::vector<std::unique_ptr<stream::Performer>> a, b;
    std::vector<std::unique_ptr<VmcWalk>> walks;
    for (int k = 0; k < n; ++k) {
      a.push_back(std::make_unique<stream::Performer>(model, o));
      b.push_back(std::make_unique<stream::Performer>(model, o));
      walks.push_back(std::make_unique<VmcWalk>(model, rate, k));
    }
    std::vector<stream::Performer*> pa;
    for (auto& p : a) pa.push_back(p.get());
    std::vector<double> ta, tb;
    const int warmup = 10;
    for (int r = 0; r < rounds + warmup; ++r) {
      const double t = r / rate;
      for (int k = 0; k < n; ++k) {
        const stream::InputFrame in = walks[size_t(k)]->frame(r, t);
        a[size_t(k)]->receive(in);
        b[size_t(k)]->receive(in);
      }
      const double t0 = now();
      const size_t got = stream::characterizeAll(pa).size();
      const double t1 = now();
      size_t got_b = 0;
      for (auto& p : b) got_b += p->characterize().size();
      const double t2 = now();
      if (got != size_t(n) || got_b != size_t(n))
        fail("bench: round " + std::to_string(r) + " gave " + std::to_string(got) + " and " + std::to_string(got_b) + " poses for " + std::to_string(n) + " performers (" + a[0]->counts().last_error + ")");
      if (r >= warmup) {
        ta.push_back(1000 * (t1 - t0));
        tb.push_back(1000 * (t2 - t1));
      }
    }
    const Percentiles pa_ = percentiles(ta), pb = percentiles(tb);
    char col_a[64], col_b[64];
    std::snprintf(col_a, sizeof col_a, "%.2f (p99 %.2f)", pa_.median, pa_.p99);
    std::snprintf(col_b, sizeof col_b, "%.2f (p99 %.2f)", pb.median, pb.p99);
    std::printf("   %-10d %22s %22s %8.2fx %13.0f Hz\n", n, col_a, col_b, pb.median / pa_.median, 1000 / pa_.median);
    std::fflush(stdout);
  }
}

void latency(const ModelBundle& model, const std::string& character, int n, double seconds, double rate, bool model_rate) {
  stream::LiveSessionOptions so;
  so.inputs.assign(size_t(n), "vmc://127.0.0.1:0");
  live::UdpSocket sink({"127.0.0.1", 0});
  sink.setReceiveBuffer(8 << 20);
  so.outputs = {"vmc://127.0.0.1:" + std::to_string(sink.port())};
  so.characters = {character};
  so.performer.stream_fps = rate;
  so.performer.characterizer.networks_at_model_rate = model_rate;
  stream::LiveSession session(model, so);
  const std::vector<int> ports = session.inputPorts();
  // The outputs of performer k go to sink.port() + k: only the first is drained; the others'
  // datagrams are refused by the host (counted as send errors), which costs the sender nothing.
  const HumanoidRig rig = modelRig(model, model.skeleton);
  std::vector<Motion> walks;
  for (int k = 0; k < n; ++k) walks.push_back(walk(model, rate, 600, k));
  const live::VmcPoser poser(rig);
  std::atomic<bool> stop{false};
  std::thread sender([&] {
    live::UdpSocket tx({"127.0.0.1", 0});
    const double t0 = now();
    for (int f = 0; !stop; ++f) {
      std::this_thread::sleep_until(std::chrono::steady_clock::time_point(std::chrono::duration_cast<std::chrono::steady_clock::duration>(
          std::chrono::duration<double>(t0 + f / rate))));
      for (int k = 0; k < n; ++k) {
        live::VmcFrame fr = poser.frame(walks[size_t(k)], f % walks[size_t(k)].frames);
        fr.time = f / rate;
        const std::string d = live::encodeVmcFrame(fr);
        tx.sendTo({"127.0.0.1", ports[size_t(k)]}, d.data(), d.size());
      }
    }
  });
  std::thread drain([&] {
    std::vector<char> buf(65536);
    while (!stop) sink.receive(buf.data(), buf.size(), 50);
  });
  std::atomic<bool> never{false};
  session.run(never, seconds);
  stop = true;
  sender.join();
  drain.join();
  std::vector<double> p50, p99;
  long long dropped = 0, held = 0, out = 0, in = 0;
  for (size_t k = 0; k < session.performers(); ++k) {
    const stream::Performer& p = session.performer(k);
    p50.push_back(1000 * p.latencyStats().percentile(0.5));
    p99.push_back(1000 * p.latencyStats().percentile(0.99));
    dropped += p.counts().dropped;
    held += p.counts().held;
    out += p.counts().out;
    in += p.counts().frames;
  }
  std::printf("   %-10d %10.2f ms %10.2f ms %10lld %10lld %10lld %10lld\n", n, *std::max_element(p50.begin(), p50.end()),
              *std::max_element(p99.begin(), p99.end()), in, out, held, dropped);
  std::fflush(stdout);
}

int run(int argc, char** argv) {
  std::string model_path = "models/mocha-cpu.mocha", character = "feminine";
  std::vector<int> counts{1, 2, 4, 8};
  int rounds = 200, threads = 0;
  double seconds = 10, rate = 60;
  for (int i = 1; i < argc; ++i) {
    const bool more = i + 1 < argc;
    if (!std::strcmp(argv[i], "--model") && more) model_path = argv[++i];
    else if (!std::strcmp(argv[i], "--character") && more) character = argv[++i];
    else if (!std::strcmp(argv[i], "--rounds") && more) rounds = std::max(10, std::atoi(argv[++i]));
    else if (!std::strcmp(argv[i], "--threads") && more) threads = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--seconds") && more) seconds = std::atof(argv[++i]);
    else if (!std::strcmp(argv[i], "--rate") && more) rate = std::atof(argv[++i]);
    else if (!std::strcmp(argv[i], "--performers") && more) {
      counts.clear();
      std::stringstream ss(argv[++i]);
      for (std::string x; std::getline(ss, x, ',');) counts.push_back(std::max(1, std::atoi(x.c_str())));
    } else fail(std::string("live_bench: unknown argument '") + argv[i] + "'");
  }
  setRuntimeThreads(threads);
  const ModelBundle model = readModelBundle(model_path);
  std::printf("%s, %d thread(s) (0: every core), %u cores\n", model_path.c_str(), threads, std::thread::hardware_concurrency());
  for (bool model_rate : {false, true}) batching(model, character, counts, rounds, rate, model_rate);
  for (bool model_rate : {false, true}) {
    std::printf("2. receive-to-send latency over 127.0.0.1, %g s of %g Hz VMC per performer (the worst performer's), the networks at %s\n", seconds,
                rate, model_rate ? "the model's rate" : "every frame");
    std::printf("   %-10s %13s %13s %10s %10s %10s %10s\n", "performers", "p50", "p99", "frames in", "out", "held", "dropped");
    for (int n : counts) latency(model, character, n, seconds, rate, model_rate);
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const Error& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
}
