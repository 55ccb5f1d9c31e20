// Mixed precision for training: bfloat16 autocast of the networks' forward passes with float32
// master weights (the optimiser, the EMA and checkpoints stay float32), the losses' kinematics
// in float32. On CPUs with AVX512-BF16 or AMX the products run on the bfloat16 units
// (bench/stage1_train_bench --autocast measures it against float32 in one run).
#pragma once

#include <ATen/autocast_mode.h>
#include <torch/torch.h>

namespace mocha::train {

// Autocast on `device` for the scope's lifetime, when `enable`.
class AutocastScope {
 public:
  AutocastScope(bool enable, const torch::Device& device) : on_(enable), cuda_(device.is_cuda()) {
    if (!on_) return;
    if (cuda_) {
      at::autocast::set_autocast_gpu_dtype(at::kBFloat16);
      at::autocast::set_enabled(true);
    } else {
      at::autocast::set_autocast_cpu_dtype(at::kBFloat16);
      at::autocast::set_cpu_enabled(true);
    }
  }
  ~AutocastScope() {
    if (!on_) return;
    if (cuda_) at::autocast::set_enabled(false);
    else at::autocast::set_cpu_enabled(false);
    at::autocast::clear_cache();
  }
  AutocastScope(const AutocastScope&) = delete;
  AutocastScope& operator=(const AutocastScope&) = delete;

 private:
  bool on_, cuda_;
};

// Runs f() with autocast off (float32 losses inside an autocast region).
template <class F>
auto withoutAutocast(F&& f) {
  const bool cpu = at::autocast::is_cpu_enabled(), gpu = at::autocast::is_enabled();
  at::autocast::set_cpu_enabled(false);
  at::autocast::set_enabled(false);
  struct Restore {
    bool cpu, gpu;
    ~Restore() {
      at::autocast::set_cpu_enabled(cpu);
      at::autocast::set_enabled(gpu);
    }
  } restore{cpu, gpu};
  return f();
}

}  // namespace mocha::train
