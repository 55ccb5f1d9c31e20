// Stage-1 training throughput (windows per second) at batch 16 for the `cpu` and `paper`
// configurations, on synthetic windows of the MOCHA 24-joint skeleton (the network cost does
// not depend on the data). Also prints the time split between batch building and the step.
//
//   build/bench/stage1_train_bench [--steps N] [--batch B] [--config cpu|paper|both] [--threads N]
//                                  [--window T --fps F]   (default 60 frames at 60 fps; the data's
//                                  own 30 fps is --window 32 --fps 30: about the same second of
//                                  motion, the window a multiple of the temporal patch, 4)
//                                  [--autocast]   (also with bfloat16 autocast, float32 master
//                                                  weights: both in one run, and their ratio)
//
// The authors' Python code did 0.9 windows/s at paper size and batch 16 on the 2-core machine.
#include <torch/torch.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <thread>

#include "mocha/nn/cost.h"
#include "mocha/nn/generator.h"
#include "mocha/train/autocast.h"
#include "mocha/train/losses.h"

using namespace mocha;

namespace {

double now() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

std::vector<int> parents25() {
  const std::vector<int> p24 = {-1, 0, 1, 2, 3, 0, 5, 6, 7, 8, 9, 10, 11, 8, 13, 14, 8, 16, 17, 18, 0, 20, 21, 22};
  std::vector<int> p = {-1};
  for (int x : p24) p.push_back(x + 1);
  return p;
}

SkeletonMap mocha24() {
  SkeletonProfile prof = findProfile("mocha24");
  return mapSkeleton(prof, sketchSkeleton(prof), "bench");
}

// The same step as train::Stage1Task::step, on random tensors.
double benchConfig(const std::string& name, int batch, int steps, int window, double fps, bool autocast) {
  nn::GeneratorOptions o = nn::GeneratorOptions::preset(name);
  o.window = window;
  const SkeletonMap map = mocha24();
  nn::Generator G(o, map);
  train::Projector P(o.channels, 1024, 1024);
  std::vector<torch::Tensor> params = G->parameters();
  for (auto& p : P->parameters()) params.push_back(p);
  torch::optim::AdamW opt(params, torch::optim::AdamWOptions(1e-4).weight_decay(1e-4));
  const auto par = parents25();
  auto y25 = [&] {
    auto y = torch::randn({batch, o.window, 25, 15}) * 0.1;
    y.index_put_({torch::indexing::Slice(), torch::indexing::Slice(), 0}, 0);
    return y;
  };
  auto ys = y25(), yc = y25();
  auto xs = torch::randn({batch, o.window, 24, 15}), xc = torch::randn({batch, o.window, 24, 15});
  double t_total = 0;
  for (int s = 0; s < steps + 1; ++s) {
    const double t0 = now();
    // As Stage1Task::step: the networks under autocast, the losses' kinematics in float32.
    auto rec = [&](const torch::Tensor& y, const torch::Tensor& gt) {
      return train::withoutAutocast([&] { return train::reconstructionLoss(y.to(torch::kFloat32), gt, par, fps); });
    };
    torch::Tensor total;
    {
      train::AutocastScope ac(autocast, torch::kCPU);
      auto z_s = G->encode(xs), z_c = G->encode(xc);
      auto y_tra = G->head(G->decode(z_s, z_c)).to(torch::kFloat32);
      auto l_id = 0.5 * (rec(G->head(G->decode(z_s, z_s)), ys) + rec(G->head(G->decode(z_c, z_c)), yc));
      auto x_tra = train::withoutAutocast([&] { return train::xFromY(torch::cat({ys.narrow(2, 0, 1), y_tra}, 2), par).narrow(2, 1, 24); });
      auto z_t = G->encode(x_tra);
      auto l_cyc = 0.5 * (rec(G->head(G->decode(z_t, z_s)), ys) + rec(G->head(G->decode(z_c, z_t)), yc));
      auto ids = torch::arange(z_s.size(1));
      auto q = P->forward(G->context(z_s), ids).to(torch::kFloat32), k = P->forward(G->context(z_t), ids).to(torch::kFloat32);
      auto l_nce = train::withoutAutocast([&] { return train::patchNceLoss(q, k, 0.07, train::NceNegatives::Minibatch, int(z_s.size(1))); });
      total = l_id + l_cyc + 0.1 * l_nce;
    }
    opt.zero_grad();
    total.backward();
    torch::nn::utils::clip_grad_norm_(G->parameters(), 1.0);
    opt.step();
    if (s > 0) t_total += now() - t0;  // the first step warms up
  }
  const double wps = batch * steps / t_total;
  const auto cost = nn::runtimeFrameCost(o, 24);
  std::printf("%-6s C=%3d %-9s batch %d: %.2f s/step, %.2f windows/s  (%.1fx the authors' 0.9 windows/s; forward of one encode+decode %.2f GFLOP)\n",
              name.c_str(), o.channels, autocast ? "bf16-auto" : "fp32", batch, t_total / steps, wps, wps / 0.9, 2.0 * cost.total() / 1e9);
  return wps;
}

}  // namespace

int main(int argc, char** argv) {
  int steps = 5, batch = 16, threads = 0, window = 60;
  double fps = 60;
  std::string config = "both";
  bool autocast = false;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--steps") && i + 1 < argc) steps = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--batch") && i + 1 < argc) batch = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--config") && i + 1 < argc) config = argv[++i];
    else if (!std::strcmp(argv[i], "--threads") && i + 1 < argc) threads = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--window") && i + 1 < argc) window = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--fps") && i + 1 < argc) fps = std::atof(argv[++i]);
    else if (!std::strcmp(argv[i], "--autocast")) autocast = true;
    else {
      std::fprintf(stderr, "usage: %s [--steps N] [--batch B] [--config cpu|paper|both] [--threads N] [--window T --fps F] [--autocast]\n", argv[0]);
      return 2;
    }
  }
  torch::set_num_threads(threads > 0 ? threads : int(std::max(1u, std::thread::hardware_concurrency())));
  torch::manual_seed(1);
  std::printf("libtorch threads: %d\n", torch::get_num_threads());
  if (window < 16 || window > 1000 || !(fps >= 1 && fps <= 1000)) {
    std::fprintf(stderr, "--window must be 16 to 1000 frames and --fps 1 to 1000\n");
    return 2;
  }
  std::printf("windows of %d frames at %g fps\n", window, fps);
  try {
    for (const char* name : {"cpu", "paper"}) {
      if (config != "both" && config != name) continue;
      const double fp32 = benchConfig(name, batch, steps, window, fps, false);
      if (autocast) {
        const double bf16 = benchConfig(name, batch, steps, window, fps, true);
        std::printf("%-6s bfloat16 autocast / float32: %.2fx the windows per second\n", name, bf16 / fp32);
      }
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
  return 0;
}
