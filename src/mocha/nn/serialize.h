// Module weights in and out of libtorch archives held in memory (the sections of model bundles,
// checkpoints and classifiers), with the shape check libtorch leaves out.
#pragma once

#include <torch/torch.h>

#include <string>
#include <vector>

namespace mocha::nn {

// A per-joint statistic ([joints][15] floats, as NormStats and FeatureStats store them) as a
// (joints, 15) tensor.
torch::Tensor jointStats(const std::vector<float>& values, int joints);

// How a module's parameters are stored in an archive. Buffers (constants such as pooling
// matrices and positional codes) always stay float32.
enum class StoredPrecision {
  Float32,  // exact: checkpoints, and bundles as training writes them
  Float16,  // half the size of a model file (`mocha model pack`); about 3 significant digits
};

// Module::load with the checks libtorch leaves out: each tensor is copied into the module's own
// (same shape required; libtorch would silently take the archive's), converted to the module's
// number format, so an archive of float16 parameters loads into a float32 module. Throws
// mocha::Error naming `what` and the tensor (missing, another shape).
void loadModuleChecked(torch::nn::Module& m, torch::serialize::InputArchive& archive, const std::string& what);

// Module::save, with the parameters in `precision` (floating-point ones only).
void saveModule(torch::nn::Module& m, torch::serialize::OutputArchive& archive, StoredPrecision precision);

// A module's parameters and buffers as a libtorch archive in memory, and back.
std::string moduleToBytes(torch::nn::Module& m, StoredPrecision precision = StoredPrecision::Float32);
void moduleFromBytes(torch::nn::Module& m, const std::string& bytes, const std::string& what);

// The number of parameters of a module and its children.
long long countParameters(torch::nn::Module& m);

}  // namespace mocha::nn
