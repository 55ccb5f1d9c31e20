#include "parity_data.h"

#include <filesystem>
#include <fstream>
#include <stdexcept>

#include <gtest/gtest.h>

#include "mocha/core/file.h"

namespace mocha::test {

const torch::Tensor& ParityData::at(const std::string& name) const {
  auto it = tensors.find(name);
  if (it == tensors.end()) throw std::runtime_error("parity tensor missing: " + name);
  return it->second;
}

bool loadParity(ParityData& out) {
  const std::filesystem::path dir = std::filesystem::path(MOCHA_SHARED_DIR) / "reference" / "parity";
  if (!std::filesystem::exists(dir / "mocha-c64.json")) return false;
  const auto j = nlohmann::json::parse(readFile((dir / "mocha-c64.json").string()));
  const std::string bin = readFile((dir / "mocha-c64.bin").string());
  out.config = j.at("config");
  for (const auto& t : j.at("tensors")) {
    std::vector<int64_t> shape = t.at("shape");
    const size_t offset = t.at("offset"), bytes = t.at("bytes");
    const auto dtype = t.at("dtype") == "int64" ? torch::kInt64 : torch::kFloat32;
    auto tensor = torch::empty(shape, dtype);
    if (size_t(tensor.nbytes()) != bytes || offset + bytes > bin.size()) throw std::runtime_error("bad parity tensor " + std::string(t.at("name")));
    std::memcpy(tensor.data_ptr(), bin.data() + offset, bytes);
    out.tensors[t.at("name")] = tensor;
  }
  return true;
}

void expectTensorsClose(const torch::Tensor& a, const torch::Tensor& b, const std::string& what, double tol) {
  ASSERT_EQ(a.sizes(), b.sizes()) << what;
  const double err = (a - b).abs().max().item<double>();
  EXPECT_LT(err, tol) << what << ": max abs error " << err;
}

}  // namespace mocha::test
