#include "mocha/nn/bundle_storage.h"

#include <cstdio>

#include <nlohmann/json.hpp>

#include "mocha/core/error.h"
#include "mocha/nn/character_model.h"
#include "mocha/nn/generator.h"

namespace mocha::nn {

namespace {

nlohmann::json metadataOf(const ModelBundle& b, const std::string& what) {
  nlohmann::json m;
  try {
    m = nlohmann::json::parse(b.metadata_json);
  } catch (const nlohmann::json::exception& e) {
    fail(what + ": unreadable metadata (" + std::string(e.what()) + ")");
  }
  if (!m.is_object()) fail(what + ": the metadata is not a JSON object");
  return m;
}

}  // namespace

ModelBundle withStoredPrecision(const ModelBundle& in, StoredPrecision precision, const std::string& what) {
  ModelBundle out = in;
  Generator g = loadGenerator(in, what);
  out.sections["generator"] = moduleToBytes(*g, precision);
  for (const auto& [name, header] : in.characters) {
    auto it = in.sections.find("character/" + name);
    if (it == in.sections.end()) fail(what + ": character '" + name + "' has no section");
    CharacterModel c = CharacterModel::fromBundle(name, header, it->second, what);
    out.sections[it->first] = c.sectionBytes(precision);
  }
  nlohmann::json m = metadataOf(in, what);
  m["weights"] = precision == StoredPrecision::Float16 ? "float16" : "float32";
  out.metadata_json = m.dump();
  return out;
}

ModelBundle withGenerator(const ModelBundle& in, const std::string& what, const ModelBundle& stage1, const std::string& stage1_what) {
  GeneratorOptions mine = GeneratorOptions::fromJson(in.generator_json, what);
  GeneratorOptions theirs = GeneratorOptions::fromJson(stage1.generator_json, stage1_what);
  theirs.dropout = mine.dropout;  // training only
  if (mine.toJson() != theirs.toJson())
    fail(stage1_what + ": its generator's configuration differs from " + what + "'s (" + theirs.toJson() + " against " + mine.toJson() + ")");
  if (!nearlyEqual(in.stats, stage1.stats))
    fail(stage1_what + ": its normalisation statistics differ from " + what + "'s (another dataset cache)");
  if (in.skeleton.names != stage1.skeleton.names || in.profile.name != stage1.profile.name)
    fail(stage1_what + ": its skeleton differs from " + what + "'s");
  Generator a = loadGenerator(in, what), b = loadGenerator(stage1, stage1_what);
  auto params_b = b->named_parameters();
  for (const auto& p : a->named_parameters()) {
    const std::string& name = p.key();
    if (!feedsTheMatchers(name)) continue;
    const torch::Tensor* other = params_b.find(name);
    if (!other || other->sizes() != p.value().sizes()) fail(stage1_what + ": its generator has no tensor '" + name + "' of " + what + "'s shape");
    // Float16 rounding (a packed bundle against the float32 run that kept its values) is 2^-11 relative.
    const torch::Tensor diff = (p.value() - *other).abs() - 1e-3 * other->abs() - 1e-7;
    if (diff.numel() > 0 && diff.max().item<float>() > 0) {
      char d[64];
      std::snprintf(d, sizeof d, "%.3g", (p.value() - *other).abs().max().item<float>());
      fail(stage1_what + ": its encoder differs from " + what + "'s (tensor '" + name + "', by up to " + d +
           "): the bundle's context matchers were trained on the other one; train stage 1 with --init " + what +
           " --freeze-encoder, or stage 2 again");
    }
  }
  ModelBundle out = in;
  nlohmann::json m = metadataOf(in, what);
  const StoredPrecision precision = m.value("weights", "float32") == "float16" ? StoredPrecision::Float16 : StoredPrecision::Float32;
  out.sections["generator"] = moduleToBytes(*b, precision);
  nlohmann::json from = metadataOf(stage1, stage1_what);
  m["generator_from"] = {{"model", stage1_what}, {"metadata", from}};
  out.metadata_json = m.dump();
  return out;
}

}  // namespace mocha::nn
