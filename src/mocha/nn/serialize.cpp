#include "mocha/nn/serialize.h"

#include <sstream>

#include "mocha/core/error.h"

namespace mocha::nn {

long long countParameters(torch::nn::Module& m) {
  long long n = 0;
  for (const auto& p : m.parameters()) n += p.numel();
  return n;
}

torch::Tensor jointStats(const std::vector<float>& v, int joints) {
  if (v.size() != size_t(joints) * 15) fail("statistics: " + std::to_string(v.size()) + " values for " + std::to_string(joints) + " joints");
  return torch::from_blob(const_cast<float*>(v.data()), {joints, 15}, torch::kFloat32).clone();
}

std::string moduleToBytes(torch::nn::Module& m) {
  torch::serialize::OutputArchive ar;
  m.save(ar);
  std::ostringstream out;
  ar.save_to(out);
  return out.str();
}

void loadModuleChecked(torch::nn::Module& m, torch::serialize::InputArchive& archive, const std::string& what) {
  std::vector<std::pair<std::string, std::vector<int64_t>>> shapes;
  for (const auto& p : m.named_parameters(true)) shapes.emplace_back(p.key(), p.value().sizes().vec());
  for (const auto& b : m.named_buffers(true)) shapes.emplace_back(b.key(), b.value().sizes().vec());
  try {
    m.load(archive);
  } catch (const c10::Error& e) {
    fail(what + ": weights do not fit the network (" + std::string(e.what_without_backtrace()).substr(0, 300) + ")");
  }
  auto params = m.named_parameters(true);
  auto buffers = m.named_buffers(true);
  for (const auto& [name, shape] : shapes) {
    const torch::Tensor* t = params.find(name);
    if (!t) t = buffers.find(name);
    if (!t || t->sizes().vec() != shape)
      fail(what + ": weights do not fit the network (tensor '" + name + "' has another shape: different configuration or skeleton?)");
  }
}

void moduleFromBytes(torch::nn::Module& m, const std::string& bytes, const std::string& what) {
  torch::serialize::InputArchive ar;
  try {
    std::istringstream in(bytes);
    ar.load_from(in);
  } catch (const c10::Error& e) {
    fail(what + ": unreadable weights (" + std::string(e.what_without_backtrace()).substr(0, 300) + ")");
  }
  loadModuleChecked(m, ar, what);
}

}  // namespace mocha::nn
