// Per-frame latency of the streaming characterizer (Characterizer::push: features, bodypart
// encoder, context matcher, characterizer, output head) on one thread, for the `cpu` and `paper`
// configurations, with random weights (the cost does not depend on them), next to the frame's
// FLOP count divided by the single-thread matrix-product peak measured in the same run (before
// and after the frames, the higher of the two; for the network as written and for what the
// runtime executes: the same output through exact equivalent orders, see nn::computedFrameCost),
// and next to the tail of a loop of constant work of the same median duration (the machine's own
// p99). Each variant's line is followed by the frames that overlapped a machine stall seen from
// the other core (StallWatch) and the median and p99 of the others. Each run also prints the
// time the hypervisor took from this virtual machine during the frames (steal time, /proc/stat).
//
//   build/bench/characterizer_latency_bench [--frames N] [--warmup N] [--config cpu|paper|both]
//                                           [--method ncm|nn] [--profile mocha24|bandai] [--slowest N]
//                                           [--precision fp32|bf16-products|bf16|all]
//                                           [--products packed|libtorch|both] [--ops|--op-shapes]
//                                           [--no-stall-watch]
//
// Several variants (--precision all, --products both) run interleaved frame by frame on the same
// poses, so their ratios come from the same moments of the machine. --products: the dense layers
// through oneDNN's packed products (the default) or libtorch's, nn/packed.h.
//
// --ops adds the frame's operator profile: top-level ATen calls per frame and their time by kind
// (--op-shapes: by kind and input shapes). oneDNN's packed products are not ATen calls: they
// show only as the difference between the profiled total and the frame.
//
// The authors' Python code took 49 ms median per frame at paper size on the 2-core machine.
#include <ATen/record_function.h>
#include <torch/torch.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <functional>
#include <map>
#include <string>
#include <thread>
#include <unistd.h>
#include <utility>
#include <vector>

#include "mocha/nn/character_model.h"
#include "mocha/nn/cost.h"
#include "mocha/nn/generator.h"
#include "mocha/nn/serialize.h"
#include "mocha/nn/packed.h"
#include "mocha/runtime/characterizer.h"

using namespace mocha;

namespace {

double now() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

// Best single-thread float32 matrix-product rate (GFLOP/s) over square products of a few sizes,
// libtorch's (torch::matmul) and, where built, oneDNN's packed ones (the faster of the two is the
// peak: the bound must not flatter the packed products).
double matmulPeak(bool print = false) {
  torch::NoGradGuard ng;
  double best_torch = 0, best_packed = 0;
  for (int n : {256, 384, 512}) {
    auto a = torch::randn({n, n}), b = torch::randn({n, n});
    const nn::PackedLinear packed(b, {});
    for (int which = 0; which < (packed.packed() ? 2 : 1); ++which) {
      auto c = which ? packed.run(a) : torch::matmul(a, b);
      for (int rep = 0; rep < 3; ++rep) {
        const int iters = 20;
        const double t0 = now();
        for (int i = 0; i < iters; ++i) c = which ? packed.run(a) : torch::matmul(a, b);
        const double rate = 2.0 * n * n * n / ((now() - t0) / iters) / 1e9;
        (which ? best_packed : best_torch) = std::max(which ? best_packed : best_torch, rate);
      }
    }
  }
  if (print) std::printf("single-thread float32 matrix-product peak: libtorch %.1f GFLOP/s, oneDNN packed %.1f GFLOP/s\n", best_torch, best_packed);
  return std::max(best_torch, best_packed);
}

// Top-level ATen operators (not the ones they call) of the frames run while an OpProfile is alive:
// how many a frame dispatches and where their time goes (the per-call overhead shows as many
// cheap calls).
struct OpProfile {
  struct Entry { long long calls = 0; double seconds = 0; };
  static thread_local int depth;
  static thread_local double started;
  static std::map<std::string, Entry>& table() { static std::map<std::string, Entry> t; return t; }
  static bool& shapes() { static bool s = false; return s; }
  at::CallbackHandle handle;
  OpProfile() {
    table().clear();
    handle = at::addThreadLocalCallback(at::RecordFunctionCallback(
        [](const at::RecordFunction&) -> std::unique_ptr<at::ObserverContext> {
          if (depth++ == 0) started = now();
          return nullptr;
        },
        [](const at::RecordFunction& fn, at::ObserverContext*) {
          if (--depth == 0) {
            std::string key = fn.name();
            if (shapes())
              for (const auto& v : fn.inputs())
                if (v.isTensor()) {
                  key += " [";
                  for (auto d : v.toTensor().sizes()) key += std::to_string(d) + ",";
                  key += "]";
                }
            auto& e = table()[key];
            ++e.calls;
            e.seconds += now() - started;
          }
        }).scopes({at::RecordScope::FUNCTION}).needsInputs(shapes()));
  }
  ~OpProfile() { at::removeCallback(handle); }
  void print(int frames, double frame_ms) const {
    std::vector<std::pair<std::string, Entry>> rows(table().begin(), table().end());
    std::sort(rows.begin(), rows.end(), [](const auto& a, const auto& b) { return a.second.seconds > b.second.seconds; });
    long long calls = 0;
    double total = 0;
    for (const auto& [n, e] : rows) calls += e.calls, total += e.seconds;
    std::printf("       operators per frame: %.0f top-level calls, %.2f ms of the %.2f ms frame (profiled, so slower)\n", double(calls) / frames,
                total * 1000.0 / frames, frame_ms);
    for (size_t i = 0; i < rows.size() && i < (shapes() ? 40 : 14); ++i)
      std::printf("         %-28s %6.1f calls %7.3f ms  %6.2f us/call\n", rows[i].first.c_str(), double(rows[i].second.calls) / frames,
                  rows[i].second.seconds * 1000.0 / frames, rows[i].second.seconds * 1e6 / rows[i].second.calls);
  }
};
thread_local int OpProfile::depth = 0;
thread_local double OpProfile::started = 0;

struct Percentiles {
  double median = 0, p99 = 0, best = 0;  // best: the fastest frame, the cost without interference
};
Percentiles percentiles(std::vector<double> ms) {
  std::sort(ms.begin(), ms.end());
  return {ms[ms.size() / 2], ms[std::min(ms.size() - 1, size_t(std::ceil(0.99 * ms.size())) - 1)], ms.front()};
}

// Machine stalls seen from the other core: while the frames run, a thread reads the clock in a
// loop and records every gap longer than `threshold_ms` between two readings (its core was not
// running it). On this 2-core virtual machine most such gaps stop both cores at once (a probe on
// each core: 34 of 40 gaps on one overlapped a gap on the other), so a frame that overlaps one
// was most likely stalled too. It keeps the other core busy (the frames use one thread; a
// thread that sleeps instead wakes up late too often on this machine to tell stalls apart);
// --no-stall-watch turns it off. A diagnostic of where the tail comes from, not a correction:
// the p99 reported is over every frame.
class StallWatch {
 public:
  explicit StallWatch(bool on, double threshold_ms = 1.0) : threshold_(threshold_ms / 1000.0), watching_(on) {
    if (!on) return;
    thread_ = std::thread([this] {
      double t0 = now();
      while (running_.load(std::memory_order_relaxed)) {
        const double t1 = now();
        if (t1 - t0 > threshold_) gaps_.emplace_back(t0, t1);
        t0 = t1;
      }
    });
  }
  ~StallWatch() { stop(); }
  void stop() {
    running_ = false;
    if (thread_.joinable()) thread_.join();
  }
  // After stop(): whether [t0, t1] (now() seconds) overlaps a recorded stall.
  bool overlaps(double t0, double t1) const {
    auto it = std::lower_bound(gaps_.begin(), gaps_.end(), std::make_pair(t1, t1));  // gaps starting at or after t1 do not overlap
    return it != gaps_.begin() && std::prev(it)->second > t0;
  }
  size_t count() const { return gaps_.size(); }
  bool watching() const { return watching_; }

 private:
  double threshold_;
  bool watching_;
  std::atomic<bool> running_{true};
  std::vector<std::pair<double, double>> gaps_;  // (start, end), in order; the thread's until stop()
  std::thread thread_;
};

// CPU time the hypervisor gave to other guests while this one's virtual CPUs wanted to run
// ("steal", the 8th number of /proc/stat's "cpu" line, all CPUs together), in seconds; negative
// where the kernel does not report it. Its clock ticks are coarse (sysconf(_SC_CLK_TCK), 10 ms
// here), so it is read over a whole run: what the guest's own kernel says the machine took away.
double stealSeconds() {
  std::FILE* f = std::fopen("/proc/stat", "r");
  if (!f) return -1;
  char name[16] = {};
  long long v[8] = {};
  const int n = std::fscanf(f, "%15s %lld %lld %lld %lld %lld %lld %lld %lld", name, v, v + 1, v + 2, v + 3, v + 4, v + 5, v + 6, v + 7);
  std::fclose(f);
  const long hz = sysconf(_SC_CLK_TCK);
  if (n != 9 || std::strcmp(name, "cpu") != 0 || hz <= 0) return -1;
  return double(v[7]) / double(hz);
}

// The machine's own tail: a loop of identical work (repeated 256 x 256 matrix products, sized to
// the frame's median) timed like the frames. Its p99 / median is what a workload of perfectly
// constant cost gets on this machine in this run (virtual machines stall every thread now and then).
Percentiles constantWorkTail(double target_ms, int iterations) {
  auto a = torch::randn({256, 256}), b = torch::randn({256, 256});
  auto c = torch::matmul(a, b);
  double one = 1e9;
  for (int i = 0; i < 20; ++i) {
    const double t0 = now();
    c = torch::matmul(a, b);
    one = std::min(one, (now() - t0) * 1000.0);
  }
  const int reps = std::max(1, int(target_ms / one));
  std::vector<double> ms;
  for (int i = 0; i < iterations; ++i) {
    const double t0 = now();
    for (int r = 0; r < reps; ++r) c = torch::matmul(a, b);
    ms.push_back((now() - t0) * 1000.0);
  }
  return percentiles(ms);
}

ModelBundle randomBundle(const std::string& config, const std::string& profile_name, int database) {
  const SkeletonProfile prof = findProfile(profile_name);
  SkeletonMap map = mapSkeleton(prof, sketchSkeleton(prof), "bench");
  nn::GeneratorOptions g = nn::GeneratorOptions::preset(config);
  nn::Generator gen(g, map);
  ModelBundle b;
  b.generator_json = g.toJson();
  b.profile = prof;
  b.skeleton = map.skeleton;
  const size_t n = size_t(map.joints()) * kJointChannels;
  b.stats = {std::vector<float>(n, 0.f), std::vector<float>(n, 1.f), std::vector<float>(n, 0.f), std::vector<float>(n, 0.1f),
             std::vector<float>(6, 0.f), std::vector<float>(6, 1.f)};
  b.sections["generator"] = nn::moduleToBytes(*gen);
  nn::CharacterModel c;
  c.name = "bench";
  c.ncm_options = nn::NcmOptions::forGenerator(g);
  c.ncm = nn::NeuralContextMatcher(c.ncm_options);
  const int64_t N = g.tokens(), C = g.channels;
  c.norm.src_cnt_mean = c.norm.z_mean = c.norm.search_mean = torch::zeros({N, C});
  c.norm.src_cnt_std = c.norm.z_std = c.norm.search_std = torch::ones({N, C});
  c.database_z = torch::randn({database, N, C});
  c.database_action = torch::zeros({database}, torch::kLong);
  c.skeleton = map.skeleton;
  b.sections["character/bench"] = c.sectionBytes();
  b.characters["bench"] = c.headerJson();
  return b;
}

// A smooth synthetic walk on the model's joints.
Pose syntheticPose(const Skeleton& sk, int f, double fps) {
  Pose p;
  p.positions = sk.offsets;
  p.rotations.resize(sk.size());
  const double t = f / fps;
  p.positions[0] = Vec3{0.2 * std::sin(t), 0.9 + 0.02 * std::sin(6 * t), 1.2 * t};
  for (int j = 0; j < sk.size(); ++j)
    p.rotations[j] = quatFromAxisAngle(normalize(Vec3{std::sin(j + 1.0), 1.0, std::cos(j * 0.7)}), 0.3 * std::sin(2 * t + j));
  return p;
}

// Median time of each network stage on its own, on the inputs a frame gives it (random ones of
// the same shapes): where the frame's time goes. The rest of a frame (features, normalisation,
// pose output) is the frame's median minus their sum.
void stageBreakdown(const ModelBundle& b, bool ncm_on, nn::Products products, int iterations, double frame_median) {
  c10::InferenceMode inference;
  nn::Generator g = nn::loadGenerator(b, "bench");
  nn::CharacterModel c = nn::CharacterModel::fromBundle("bench", b.characters.at("bench"), b.sections.at("character/bench"), "bench");
  g->freeze(products);
  c.ncm->freeze(products);
  const auto& o = g->options;
  auto x = torch::randn({1, o.window, int64_t(b.skeleton.size()), kJointChannels});
  auto z = g->encode(x), tokens = g->embedding->forward(x) + g->pos_emb;
  auto cond = torch::randn({1, c.ncm_options.conditionTokens(), int64_t(o.channels)});
  auto s = torch::randn({1, int64_t(o.channels)});
  auto dec = g->decode(z, z);
  struct Stage { const char* name; std::function<void()> fn; };
  std::vector<Stage> stages = {
      {"embedding", [&] { g->embedding->forward(x); }},
      {"encoder", [&] { auto t = tokens; for (const auto& l : *g->encoder) t = l->as<nn::EncoderLayer>()->forward(t); }},
      {"context", [&] { g->context(z); }},
      {"decoder", [&] { g->decode(z, z); }},
      {"head", [&] { g->output_head->newestFrame(dec, 0); }},
  };
  if (ncm_on) {
    stages.push_back({"matcher prior", [&] { c.ncm->prior(cond); }});
    stages.push_back({"matcher decoder", [&] { c.ncm->decode(s, cond); }});
  }
  // The whole chain as a frame runs it (each stage's output feeding the next), for comparison with
  // the sum of the stages alone (weights and activations no longer all in cache).
  auto chain = [&] {
    auto zs = g->encode(x);
    auto cnt = g->context(zs);
    torch::Tensor zc = zs;
    if (ncm_on) zc = c.norm.denormZ(c.ncm->sample(torch::cat({c.norm.normSource(cnt), c.norm.normZ(zs)}, 1), false));
    g->newestFrame(zs, zc, 0);
  };
  stages.push_back({"(chain)", chain});
  double sum = 0;
  std::printf("       stages (median of %d runs each):", iterations);
  for (auto& st : stages) {
    for (int i = 0; i < 10; ++i) st.fn();
    std::vector<double> ms;
    for (int i = 0; i < iterations; ++i) {
      const double t0 = now();
      st.fn();
      ms.push_back((now() - t0) * 1000.0);
    }
    const double m = percentiles(ms).median;
    if (st.name[0] != '(') sum += m;
    std::printf(" %s %.2f,", st.name, m);
  }
  std::printf(" rest of the frame %.2f ms\n", frame_median - sum);
}

struct Variant {
  Precision precision = Precision::Float32;
  bool packed = true;
  std::string label() const { return std::string(precisionName(precision)) + (packed ? "" : " (libtorch products)"); }
};

// How far a variant's output poses are from float32 with libtorch's products (the exact port).
void printDeviation(const ModelBundle& b, const CharacterizerOptions& o, const Variant& v, const Skeleton& input, double fps, int frames) {
  CharacterizerOptions exact = o, other = o;
  exact.precision = Precision::Float32;
  exact.packed_products = false;
  other.precision = v.precision;
  other.packed_products = v.packed;
  Characterizer a(b, exact), d(b, other);
  double worst = 0, sum = 0;
  long long n = 0;
  for (int f = 0; f < std::min(frames, 300); ++f) {
    Pose p = syntheticPose(input, f, fps);
    Pose pa = a.push(p), pd = d.push(p);
    for (size_t j = 0; j < pa.rotations.size(); ++j) {
      const double deg = angleBetween(pa.rotations[j], pd.rotations[j]) * 180.0 / M_PI;
      worst = std::max(worst, deg);
      sum += deg;
      ++n;
    }
  }
  std::printf("       against fp32 with libtorch products on the same frames: joint rotations differ by %.4f degrees on average, %.3f at most\n",
              sum / n, worst);
}

void run(const std::string& config, const std::string& profile, const std::string& method, const std::vector<Variant>& variants, int frames,
         int warmup, double& peak, int slowest, bool ops, bool watch) {
  ModelBundle b = randomBundle(config, profile, 128);
  CharacterizerOptions o;
  o.character = "bench";
  o.method = method == "nn" ? MatchMethod::NearestNeighbour : MatchMethod::Ncm;
  std::vector<Characterizer> chars;
  for (const Variant& v : variants) {
    CharacterizerOptions ov = o;
    ov.precision = v.precision;
    ov.packed_products = v.packed;
    chars.emplace_back(b, ov);
  }
  const Skeleton input = chars[0].inputSkeleton();
  const double fps = chars[0].fps();
  // Interleaved: every frame goes through each variant, starting with a different one each time.
  std::vector<std::vector<std::pair<double, double>>> spans(variants.size());  // (start, end) of each timed push, now() seconds
  StallWatch stalls(watch);
  const double steal0 = stealSeconds(), wall0 = now();
  for (int f = 0; f < warmup + frames; ++f) {
    Pose p = syntheticPose(input, f, fps);
    for (size_t k = 0; k < chars.size(); ++k) {
      const size_t i = (k + size_t(f)) % chars.size();
      const double t0 = now();
      Pose out = chars[i].push(p);
      const double t1 = now();
      if (f >= warmup) spans[i].emplace_back(t0, t1);
    }
  }
  stalls.stop();
  const double steal1 = stealSeconds(), wall = now() - wall0;
  const long cpus = sysconf(_SC_NPROCESSORS_ONLN);
  if (steal0 >= 0 && steal1 >= 0 && cpus > 0)
    std::printf("       steal time over the frames (/proc/stat): %.0f ms of the %ld CPUs' %.1f s (%.1f %%), taken by the hypervisor\n",
                (steal1 - steal0) * 1000.0, cpus, wall, 100.0 * (steal1 - steal0) / (wall * double(cpus)));
  std::vector<std::vector<double>> ms(variants.size());
  for (size_t i = 0; i < spans.size(); ++i)
    for (const auto& [t0, t1] : spans[i]) ms[i].push_back((t1 - t0) * 1000.0);
  // The peak again right after the frames: a machine slowed by its neighbours for a while would
  // otherwise give a low peak and a flattering ratio. The higher of the two is used.
  const double again = matmulPeak();
  if (again > peak) std::printf("       matrix-product peak measured again after the frames: %.1f GFLOP/s (used from here on)\n", again);
  peak = std::max(peak, again);
  const nn::GeneratorOptions g = nn::GeneratorOptions::fromJson(b.generator_json, "bench");
  // The network as written (every layer over the whole window) and what the runtime executes for
  // the same output (equivalent orders, the newest frame only; nn::computedFrameCost).
  const long long written = nn::runtimeFrameCost(g, b.skeleton.size()).total();
  const long long executed = nn::computedFrameCost(g, b.skeleton.size(), o.root != RootScaling::None).total();
  const long long ncm = method == "nn" ? 0 : nn::ncmFrameCost(nn::NcmOptions::forGenerator(g));
  const double gflop = 2.0 * double(written + ncm) / 1e9, gflop_run = 2.0 * double(executed + ncm) / 1e9;
  const double bound_ms = gflop / peak * 1000.0, run_bound_ms = gflop_run / peak * 1000.0;
  double first_median = 0;
  for (size_t i = 0; i < variants.size(); ++i) {
    const Variant& v = variants[i];
    if (slowest > 0) {
      std::vector<size_t> order(ms[i].size());
      for (size_t k = 0; k < order.size(); ++k) order[k] = k;
      std::sort(order.begin(), order.end(), [&](size_t a, size_t c) { return ms[i][a] > ms[i][c]; });
      std::printf("slowest frames:");
      for (int k = 0; k < slowest && k < int(order.size()); ++k) std::printf(" #%zu %.1f ms", order[k] + size_t(warmup), ms[i][order[k]]);
      std::printf("\n");
    }
    const auto [median, p99, best] = percentiles(ms[i]);
    if (i == 0) first_median = median;
    std::printf("%-6s %-8s %-4s %-34s %6d frames  median %7.2f ms  p99 %7.2f ms  (%5.0f Hz)", config.c_str(), profile.c_str(),
                method.c_str(), v.label().c_str(), frames, median, p99, 1000.0 / median);
    if (i > 0) std::printf("  %.2fx the first's median", median / first_median);
    std::printf("\n");
    if (stalls.watching()) {
      std::vector<double> calm;
      for (size_t k = 0; k < ms[i].size(); ++k)
        if (!stalls.overlaps(spans[i][k].first, spans[i][k].second)) calm.push_back(ms[i][k]);
      const size_t hit = ms[i].size() - calm.size();
      std::printf("       %zu frames (%.1f %%) overlapped a machine stall (a clock gap over 1 ms on the other core, %zu in the run)", hit,
                  100.0 * double(hit) / double(ms[i].size()), stalls.count());
      if (!calm.empty()) {
        const Percentiles c = percentiles(calm);
        std::printf("; the others: median %.2f ms  p99 %.2f ms", c.median, c.p99);
      }
      std::printf("\n");
    }
    if (v.precision != Precision::Float32 || v.packed) {
      printDeviation(b, o, v, input, fps, frames);
      if (o.method == MatchMethod::Ncm)
        std::printf("       (the matcher samples its prior: the random draws are the same, the sampled features drift apart over frames)\n");
    }
    std::printf("       network as written: %.3f GFLOP/frame, bound %6.2f ms, median/bound %.2fx, fastest frame %.2f ms = %.2fx\n", gflop,
                bound_ms, median / bound_ms, best, best / bound_ms);
    std::printf("       as executed:        %.3f GFLOP/frame, bound %6.2f ms, median/bound %.2fx, fastest frame %.2f ms = %.2fx\n",
                gflop_run, run_bound_ms, median / run_bound_ms, best, best / run_bound_ms);
    if (v.precision == Precision::Float32)
      stageBreakdown(b, method != "nn", v.packed ? nn::Products::Packed : nn::Products::Libtorch, std::min(frames, 300), median);
    if (ops) {
      const int n = std::min(frames, 200);
      OpProfile prof;
      const double t0 = now();
      for (int f = 0; f < n; ++f) chars[i].push(syntheticPose(input, warmup + frames + f, fps));
      prof.print(n, (now() - t0) * 1000.0 / n);
    }
  }
  const double median = percentiles(ms[0]).median, p99 = percentiles(ms[0]).p99;
  const Percentiles machine = constantWorkTail(median, frames);
  std::printf("       constant work of the first's median, same count: median %7.2f ms  p99 %7.2f ms   p99/median: frames %.2fx, constant work %.2fx\n",
              machine.median, machine.p99, p99 / median, machine.p99 / machine.median);
}

}  // namespace

int main(int argc, char** argv) {
  int frames = 1000, warmup = 100, slowest = 0;
  bool ops = false, watch = true;
  std::string config = "both", method = "ncm", profile = "bandai", precision = "fp32", products = "packed";
  for (int i = 1; i < argc; ++i) {
    auto next = [&](const char* flag) -> const char* {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "%s needs a value\n", flag);
        std::exit(2);
      }
      return argv[++i];
    };
    if (!std::strcmp(argv[i], "--frames")) frames = std::max(10, std::atoi(next("--frames")));
    else if (!std::strcmp(argv[i], "--warmup")) warmup = std::max(0, std::atoi(next("--warmup")));
    else if (!std::strcmp(argv[i], "--config")) config = next("--config");
    else if (!std::strcmp(argv[i], "--method")) method = next("--method");
    else if (!std::strcmp(argv[i], "--profile")) profile = next("--profile");
    else if (!std::strcmp(argv[i], "--slowest")) slowest = std::max(0, std::atoi(next("--slowest")));
    else if (!std::strcmp(argv[i], "--precision")) precision = next("--precision");
    else if (!std::strcmp(argv[i], "--products")) products = next("--products");
    else if (!std::strcmp(argv[i], "--ops")) ops = true;
    else if (!std::strcmp(argv[i], "--no-stall-watch")) watch = false;
    else if (!std::strcmp(argv[i], "--op-shapes")) ops = OpProfile::shapes() = true;
    else {
      std::fprintf(stderr, "usage: %s [--frames N] [--warmup N] [--config cpu|paper|both] [--method ncm|nn] [--profile bandai|mocha24] [--slowest N] [--precision fp32|bf16-products|bf16|all] [--products packed|libtorch|both] [--ops|--op-shapes] [--no-stall-watch]\n", argv[0]);
      return 2;
    }
  }
  std::vector<Variant> variants;
  const nn::BFloat16Capability& bf16 = nn::bfloat16Capability();
  bool skipped = false;
  for (Precision p : {Precision::Float32, Precision::BFloat16Products, Precision::BFloat16}) {
    if (precision != "all" && precision != precisionName(p)) continue;
    if (p != Precision::Float32 && bf16.support == nn::BFloat16Support::None) {
      std::printf("%s: skipped, this CPU has no bfloat16 matrix products (oneDNN's instruction set: %s)\n", precisionName(p), bf16.isa.c_str());
      skipped = true;
      continue;
    }
    if (const std::string note = precisionNote(p); !note.empty()) std::printf("note: %s\n", note.c_str());
    // libtorch's products only for float32 networks: bf16-products are the packed ones, and bf16
    // networks run libtorch's anyway (its weights are not float32).
    if (p == Precision::Float32 && products != "packed") variants.push_back({p, false});
    if (p != Precision::Float32 || products != "libtorch") variants.push_back({p, true});
  }
  if (variants.empty() && skipped) return 0;
  if (variants.empty() || (products != "packed" && products != "libtorch" && products != "both")) {
    std::fprintf(stderr, "--precision must be fp32, bf16-products, bf16 or all and --products packed, libtorch or both\n");
    return 2;
  }
  torch::set_num_threads(1);
  torch::manual_seed(1);
  try {
    double peak = matmulPeak(true);
    for (const char* c : {"cpu", "paper"})
      if (config == "both" || config == c) run(c, profile, method, variants, frames, warmup, peak, slowest, ops, watch);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
  return 0;
}
