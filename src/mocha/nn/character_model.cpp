#include "mocha/nn/character_model.h"

#include <nlohmann/json.hpp>
#include <sstream>

#include "mocha/core/error.h"
#include "mocha/nn/serialize.h"

namespace mocha::nn {

using json = nlohmann::json;

torch::Tensor temporalWeight(int tokens, int parts, double max_weight) {
  const int steps = tokens / parts;
  auto w = steps > 1 ? torch::linspace(1.0, max_weight, steps) : torch::ones({1});
  return w.repeat_interleave(parts).unsqueeze(1).to(torch::kFloat32);
}

torch::Tensor squaredRowNorms(const torch::Tensor& keys) { return (keys * keys).sum(1); }

torch::Tensor nearestRows(const torch::Tensor& keys, const torch::Tensor& key_norms, const torch::Tensor& queries) {
  // |k - q|^2 = |k|^2 - 2 k.q (+ |q|^2, the same for every key of a query).
  return (key_norms.unsqueeze(0) - 2 * torch::matmul(queries, keys.t())).argmin(1);
}

torch::Tensor nearestRows(const torch::Tensor& keys, const torch::Tensor& queries) {
  return nearestRows(keys, squaredRowNorms(keys), queries);
}

FeatureNorm FeatureNorm::to(const torch::Device& d) const {
  return {weight.to(d), src_cnt_mean.to(d), src_cnt_std.to(d), z_mean.to(d), z_std.to(d), search_mean.to(d), search_std.to(d)};
}

namespace {
const char* kTensorNames[] = {"src_cnt_mean", "src_cnt_std", "z_mean", "z_std", "search_mean", "search_std", "database_z", "database_action"};
}

std::string CharacterModel::sectionBytes(StoredPrecision precision) {
  torch::serialize::OutputArchive ar, ncm_ar;
  ncm->to(torch::kCPU);
  saveModule(*ncm, ncm_ar, precision);
  ar.write("ncm", ncm_ar);
  const torch::Tensor* ts[] = {&norm.src_cnt_mean, &norm.src_cnt_std, &norm.z_mean,  &norm.z_std,
                               &norm.search_mean,  &norm.search_std,  &database_z, &database_action};
  for (int i = 0; i < 8; ++i) {
    torch::Tensor t = ts[i]->to(torch::kCPU);
    if (i == 6) t = t.to(torch::kHalf);  // the database is stored in half precision
    ar.write(kTensorNames[i], t);
  }
  std::ostringstream out;
  ar.save_to(out);
  return out.str();
}

std::string CharacterModel::headerJson() const {
  json j = json::parse(metadata_json);
  j["description"] = description;
  j["ncm"] = json::parse(ncm_options.toJson());
  j["temporal_weight_max"] = temporal_weight_max;
  j["skeleton"] = json::parse(skeleton.toJson());
  return j.dump();
}

CharacterModel CharacterModel::fromBundle(const std::string& name, const std::string& header_json, const std::string& bytes,
                                          const std::string& source) {
  CharacterModel c;
  c.name = name;
  const std::string what = source + " (character '" + name + "')";
  try {
    json j = json::parse(header_json);
    c.description = j.value("description", "");
    c.ncm_options = NcmOptions::fromJson(j.at("ncm").dump(), what);
    c.temporal_weight_max = j.at("temporal_weight_max");
    c.skeleton = Skeleton::fromJson(j.at("skeleton").dump(), what + " (skeleton)");
    for (const char* k : {"description", "ncm", "temporal_weight_max", "skeleton"}) j.erase(k);
    c.metadata_json = j.dump();
  } catch (const json::exception& e) {
    fail(what + ": bad character metadata (" + e.what() + ")");
  }
  c.skeleton.validate(what);
  c.ncm = NeuralContextMatcher(c.ncm_options);
  torch::serialize::InputArchive ar;
  try {
    std::istringstream in(bytes);
    ar.load_from(in);
    torch::serialize::InputArchive ncm_ar;
    ar.read("ncm", ncm_ar);
    loadModuleChecked(*c.ncm, ncm_ar, what);
    torch::Tensor* ts[] = {&c.norm.src_cnt_mean, &c.norm.src_cnt_std, &c.norm.z_mean, &c.norm.z_std,
                           &c.norm.search_mean,  &c.norm.search_std,  &c.database_z,  &c.database_action};
    for (int i = 0; i < 8; ++i) ar.read(kTensorNames[i], *ts[i]);
  } catch (const c10::Error& e) {
    fail(what + ": unreadable character data (" + std::string(e.what_without_backtrace()).substr(0, 300) + ")");
  }
  const std::vector<int64_t> shape = {c.ncm_options.tokens, c.ncm_options.channels};
  for (torch::Tensor* t : {&c.norm.src_cnt_mean, &c.norm.src_cnt_std, &c.norm.z_mean, &c.norm.z_std, &c.norm.search_mean, &c.norm.search_std})
    if (t->sizes().vec() != shape) fail(what + ": feature statistics have the wrong shape");
  if (c.database_z.dim() != 3 || c.database_z.size(0) < 1 || c.database_z.sizes().slice(1).vec() != shape ||
      c.database_action.dim() != 1 || c.database_action.size(0) != c.database_z.size(0))
    fail(what + ": the feature database has the wrong shape");
  c.database_z = c.database_z.to(torch::kFloat32);
  c.norm.weight = temporalWeight(c.ncm_options.tokens, 6, c.temporal_weight_max);
  c.ncm->freeze();  // eval mode, the constant first decoder block precomputed
  return c;
}

}  // namespace mocha::nn
