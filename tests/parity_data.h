// The authors' parity vectors (../shared/reference/parity): named tensors from JSON + binary.
#pragma once

#include <torch/torch.h>

#include <map>
#include <string>

#include <nlohmann/json.hpp>

namespace mocha::test {

struct ParityData {
  nlohmann::json config;
  std::map<std::string, torch::Tensor> tensors;
  const torch::Tensor& at(const std::string& name) const;
};

// Loads mocha-c64.{json,bin}; returns false (test skipped) when the folder is absent.
bool loadParity(ParityData& out);

// Same shape and max |a - b| < tol (a gtest expectation naming `what` and the error).
void expectTensorsClose(const torch::Tensor& a, const torch::Tensor& b, const std::string& what, double tol = 1e-4);

}  // namespace mocha::test
