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

// Module::load with the check libtorch leaves out: every parameter and buffer keeps its shape
// (libtorch would silently take the archive's). Throws mocha::Error naming `what` and the tensor.
void loadModuleChecked(torch::nn::Module& m, torch::serialize::InputArchive& archive, const std::string& what);

// A module's parameters and buffers as a libtorch archive in memory, and back.
std::string moduleToBytes(torch::nn::Module& m);
void moduleFromBytes(torch::nn::Module& m, const std::string& bytes, const std::string& what);

// The number of parameters of a module and its children.
long long countParameters(torch::nn::Module& m);

}  // namespace mocha::nn
