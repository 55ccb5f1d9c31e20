#include "mocha/nn/bundle_storage.h"

#include <nlohmann/json.hpp>

#include "mocha/core/error.h"
#include "mocha/nn/character_model.h"
#include "mocha/nn/generator.h"

namespace mocha::nn {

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
  nlohmann::json m;
  try {
    m = nlohmann::json::parse(in.metadata_json);
  } catch (const nlohmann::json::exception& e) {
    fail(what + ": unreadable metadata (" + std::string(e.what()) + ")");
  }
  if (!m.is_object()) fail(what + ": the metadata is not a JSON object");
  m["weights"] = precision == StoredPrecision::Float16 ? "float16" : "float32";
  out.metadata_json = m.dump();
  return out;
}

}  // namespace mocha::nn
