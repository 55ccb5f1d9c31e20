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

namespace {

void loadInto(torch::nn::Module& m, torch::serialize::InputArchive& archive, const std::string& prefix, const std::string& what) {
  auto copy = [&](const std::string& key, const torch::Tensor& into, bool is_buffer) {
    if (!into.defined()) return;  // an unused optional tensor (as Module::load: nothing to fill)
    const std::string name = prefix + key;
    torch::Tensor stored;
    try {
      archive.read(key, stored, is_buffer);
    } catch (const c10::Error&) {
      fail(what + ": weights do not fit the network (tensor '" + name + "' is missing: different configuration or skeleton?)");
    }
    if (stored.sizes() != into.sizes())
      fail(what + ": weights do not fit the network (tensor '" + name + "' has another shape: different configuration or skeleton?)");
    if (stored.is_floating_point() != into.is_floating_point())
      fail(what + ": weights do not fit the network (tensor '" + name + "' has another kind of number)");
    into.copy_(stored);
  };
  for (const auto& p : m.named_parameters(/*recurse=*/false)) copy(p.key(), p.value(), false);
  for (const auto& b : m.named_buffers(/*recurse=*/false)) copy(b.key(), b.value(), true);
  for (const auto& c : m.named_children()) {
    if (!c.value()->is_serializable()) continue;
    torch::serialize::InputArchive child;
    try {
      archive.read(c.key(), child);
    } catch (const c10::Error&) {
      fail(what + ": weights do not fit the network (module '" + prefix + c.key() + "' is missing: different configuration?)");
    }
    loadInto(*c.value(), child, prefix + c.key() + ".", what);
  }
}

}  // namespace

void loadModuleChecked(torch::nn::Module& m, torch::serialize::InputArchive& archive, const std::string& what) {
  torch::NoGradGuard ng;
  try {
    loadInto(m, archive, "", what);
  } catch (const c10::Error& e) {
    fail(what + ": weights do not fit the network (" + std::string(e.what_without_backtrace()).substr(0, 300) + ")");
  }
}

void saveModule(torch::nn::Module& m, torch::serialize::OutputArchive& archive, StoredPrecision precision) {
  if (precision == StoredPrecision::Float32) {
    m.save(archive);
    return;
  }
  // Module::save's layout (this module's parameters, its buffers, then one nested archive per
  // child), so that Module::load reads it too.
  torch::NoGradGuard ng;
  for (const auto& p : m.named_parameters(/*recurse=*/false)) {
    const torch::Tensor& t = p.value();
    archive.write(p.key(), t.defined() && t.is_floating_point() ? t.detach().to(torch::kHalf) : t);
  }
  for (const auto& b : m.named_buffers(/*recurse=*/false)) archive.write(b.key(), b.value(), /*is_buffer=*/true);
  for (const auto& c : m.named_children()) {
    if (!c.value()->is_serializable()) continue;
    torch::serialize::OutputArchive child(archive.compilation_unit());
    saveModule(*c.value(), child, precision);
    archive.write(c.key(), child);
  }
}

std::string moduleToBytes(torch::nn::Module& m, StoredPrecision precision) {
  torch::serialize::OutputArchive ar;
  saveModule(m, ar, precision);
  std::ostringstream out;
  ar.save_to(out);
  return out.str();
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
