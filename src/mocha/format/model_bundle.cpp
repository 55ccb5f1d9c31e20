#include "mocha/format/model_bundle.h"

#include <cmath>

#include <nlohmann/json.hpp>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/format/container.h"

namespace mocha {

using json = nlohmann::json;

namespace {
const char kMagic[8] = {'M', 'O', 'C', 'H', 'A', 'M', 'D', 'L'};

json floats(const std::vector<float>& v) { return json(v); }
}  // namespace

SkeletonMap ModelBundle::skeletonMap() const {
  SkeletonMap m = mapSkeleton(profile, skeleton, "model skeleton");
  m.skeleton = skeleton;
  return m;
}

bool nearlyEqual(const NormStats& a, const NormStats& b) {
  auto same = [](const std::vector<float>& x, const std::vector<float>& y) {
    if (x.size() != y.size()) return false;
    for (size_t i = 0; i < x.size(); ++i)
      if (std::abs(x[i] - y[i]) > 1e-5f * (1.f + std::abs(y[i]))) return false;
    return true;
  };
  return same(a.x_mean, b.x_mean) && same(a.x_std, b.x_std) && same(a.y_mean, b.y_mean) && same(a.y_std, b.y_std) &&
         same(a.root_mean, b.root_mean) && same(a.root_std, b.root_std);
}

bool sameStage1Networks(const ModelBundle& a, const ModelBundle& b) {
  const auto gen = [](const ModelBundle& m) {
    const auto it = m.sections.find("generator");
    return it == m.sections.end() ? std::string() : it->second;
  };
  return a.generator_json == b.generator_json && gen(a) == gen(b) && nearlyEqual(a.stats, b.stats);
}

ModelBundle withCharactersOf(const ModelBundle& base, const ModelBundle& other, const std::vector<std::string>& names,
                             const std::string& other_path) {
  if (!sameStage1Networks(base, other))
    fail(other_path + ": its generator is not the base bundle's (another stage-1 model, or stored in another number format); "
         "its characters were not trained on these networks");
  std::vector<std::string> take = names;
  if (take.empty())
    for (const auto& [name, meta] : other.characters) take.push_back(name);
  ModelBundle out = base;
  for (const std::string& name : take) {
    const auto meta = other.characters.find(name);
    const auto section = other.sections.find("character/" + name);
    if (meta == other.characters.end() || section == other.sections.end()) fail(other_path + ": no character '" + name + "'");
    out.characters[name] = meta->second;
    out.sections["character/" + name] = section->second;
  }
  return out;
}

void writeModelBundle(const std::string& path, const ModelBundle& b) {
  json h;
  h["format"] = "mocha-model";
  h["generator"] = json::parse(b.generator_json);
  h["features"] = json::parse(b.features.toJson());
  h["profile"] = json::parse(b.profile.toJson());
  h["skeleton"] = json::parse(b.skeleton.toJson());
  h["stats"] = {{"x_mean", floats(b.stats.x_mean)}, {"x_std", floats(b.stats.x_std)},       {"y_mean", floats(b.stats.y_mean)},
                {"y_std", floats(b.stats.y_std)},   {"root_mean", floats(b.stats.root_mean)}, {"root_std", floats(b.stats.root_std)}};
  h["metadata"] = json::parse(b.metadata_json);
  h["characters"] = json::object();
  for (const auto& [name, meta] : b.characters) {
    if (!b.sections.count("character/" + name)) fail(path + ": character '" + name + "' has no section (internal error)");
    h["characters"][name] = json::parse(meta);
  }
  h["sections"] = json::array();
  size_t offset = 0;
  for (const auto& [name, bytes] : b.sections) {
    h["sections"].push_back({{"name", name}, {"offset", offset}, {"bytes", bytes.size()}});
    offset += bytes.size();
  }
  // The sections back to back are the container's body; the header gives each one's place.
  std::string body;
  body.reserve(offset);
  for (const auto& [name, bytes] : b.sections) body += bytes;
  writeContainer(path, kMagic, kModelBundleVersion, h.dump(), body);
}

ModelBundle readModelBundle(const std::string& path) { return parseModelBundle(readFile(path), path); }

ModelBundle parseModelBundle(const std::string& d, const std::string& path) {
  const uint32_t version = containerVersion(d, path, kMagic, "model file");
  if (version < 1 || version > kModelBundleVersion)
    fail(path + ": model file format version " + std::to_string(version) + ", this mocha reads versions 1 to " +
         std::to_string(kModelBundleVersion));
  // Version 1 (the shipped models before the one container framing): the same header and
  // sections, framed without the body's length.
  const ContainerView v = version == 1 ? viewLegacyContainer(d, path, kMagic, 12, "model file")
                                       : viewContainer(d, path, kMagic, 2, kModelBundleVersion, "model file");
  ModelBundle b;
  try {
    const json h = json::parse(v.header);
    if (h.at("format") != "mocha-model") fail(path + ": not a mocha model file");
    b.generator_json = h.at("generator").dump();
    b.features = FeatureOptions::fromJson(h.at("features").dump(), path + " (features)");
    b.profile = SkeletonProfile::fromJson(h.at("profile").dump(), path + " (profile)");
    b.skeleton = Skeleton::fromJson(h.at("skeleton").dump(), path + " (skeleton)");
    const json& s = h.at("stats");
    b.stats.x_mean = s.at("x_mean").get<std::vector<float>>();
    b.stats.x_std = s.at("x_std").get<std::vector<float>>();
    b.stats.y_mean = s.at("y_mean").get<std::vector<float>>();
    b.stats.y_std = s.at("y_std").get<std::vector<float>>();
    b.stats.root_mean = s.at("root_mean").get<std::vector<float>>();
    b.stats.root_std = s.at("root_std").get<std::vector<float>>();
    const size_t per = size_t(b.skeleton.size()) * kJointChannels;
    if (b.stats.x_mean.size() != per || b.stats.x_std.size() != per || b.stats.y_mean.size() != per || b.stats.y_std.size() != per)
      fail(path + ": normalisation statistics do not match the skeleton (" + std::to_string(b.skeleton.size()) + " joints)");
    b.metadata_json = h.at("metadata").dump();
    const size_t data_bytes = v.body.size();
    for (const auto& sec : h.at("sections")) {
      const json &jo = sec.at("offset"), &jn = sec.at("bytes");
      if (!jo.is_number_unsigned() || !jn.is_number_unsigned()) fail(path + ": corrupt model file (a section's offset or size is not a whole number)");
      const uint64_t off = jo, n = jn;
      if (off > data_bytes || n > data_bytes - off) fail(path + ": corrupt model file (section '" + sec.at("name").get<std::string>() + "' out of range)");
      b.sections[sec.at("name")] = std::string(v.body.substr(off, n));
    }
    if (h.contains("characters"))
      for (const auto& [name, meta] : h.at("characters").items()) {
        if (!b.sections.count("character/" + name)) fail(path + ": character '" + name + "' has no weights (section missing)");
        b.characters[name] = meta.dump();
      }
  } catch (const json::exception& e) {
    fail(path + ": corrupt model header (" + e.what() + ")");
  }
  b.skeletonMap();  // throws if the profile does not fit the stored skeleton
  return b;
}

}  // namespace mocha
