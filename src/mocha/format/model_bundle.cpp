#include "mocha/format/model_bundle.h"

#include <cstring>
#include <nlohmann/json.hpp>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/format/json_io.h"

namespace mocha {

using json = nlohmann::json;

namespace {
const char kMagic[8] = {'M', 'O', 'C', 'H', 'A', 'M', 'D', 'L'};
const char kEnd[8] = {'M', 'O', 'C', 'H', 'A', 'E', 'N', 'D'};

json floats(const std::vector<float>& v) { return json(v); }
}  // namespace

SkeletonMap ModelBundle::skeletonMap() const {
  SkeletonMap m = mapSkeleton(profile, skeleton, "model skeleton");
  m.skeleton = skeleton;
  return m;
}

void writeModelBundle(const std::string& path, const ModelBundle& b) {
  json h;
  h["format"] = "mocha-model";
  h["generator"] = json::parse(b.generator_json);
  h["features"] = featureOptionsToJson(b.features);
  h["profile"] = json::parse(b.profile.toJson());
  h["skeleton"] = skeletonToJson(b.skeleton);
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
  const std::string header = h.dump();
  std::string head(kMagic, 8);
  const uint32_t version = kModelBundleVersion;
  const uint64_t hl = header.size();
  head.append(reinterpret_cast<const char*>(&version), 4);
  head.append(reinterpret_cast<const char*>(&hl), 8);
  head += header;
  // One checksum call over all sections together (fnv1a works on whole words, so chaining it
  // section by section would differ from the reader's single pass).
  std::string body;
  body.reserve(offset);
  for (const auto& [name, bytes] : b.sections) body += bytes;
  const uint64_t sum = fnv1a(body.data(), body.size(), fnv1a(head.data(), head.size()));
  AtomicFile f(path);
  f.write(head.data(), head.size());
  f.write(body.data(), body.size());
  f.write(&sum, 8);
  f.write(kEnd, 8);
  f.commit();
}

ModelBundle readModelBundle(const std::string& path) { return parseModelBundle(readFile(path), path); }

ModelBundle parseModelBundle(const std::string& d, const std::string& path) {
  if (d.size() < 36 || std::memcmp(d.data(), kMagic, 8) != 0) fail(path + ": not a mocha model file");
  uint32_t version;
  uint64_t hl;
  std::memcpy(&version, d.data() + 8, 4);
  if (version != kModelBundleVersion)
    fail(path + ": model format version " + std::to_string(version) + ", but this mocha reads version " + std::to_string(kModelBundleVersion));
  std::memcpy(&hl, d.data() + 12, 8);
  if (hl > d.size() - 36) fail(path + ": truncated model file");
  if (std::memcmp(d.data() + d.size() - 8, kEnd, 8) != 0) fail(path + ": truncated or corrupt model file (end marker missing)");
  uint64_t stored;
  std::memcpy(&stored, d.data() + d.size() - 16, 8);
  const size_t head_bytes = 20 + hl;
  if (fnv1a(d.data() + head_bytes, d.size() - 16 - head_bytes, fnv1a(d.data(), head_bytes)) != stored)
    fail(path + ": corrupt model file (checksum mismatch)");
  ModelBundle b;
  try {
    const json h = json::parse(d.substr(20, hl));
    if (h.at("format") != "mocha-model") fail(path + ": not a mocha model file");
    b.generator_json = h.at("generator").dump();
    b.features = featureOptionsFromJson(h.at("features"));
    b.profile = SkeletonProfile::fromJson(h.at("profile").dump(), path + " (profile)");
    b.skeleton = skeletonFromJson(h.at("skeleton"));
    b.skeleton.validate(path);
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
    const size_t data_bytes = d.size() - 16 - head_bytes;
    for (const auto& sec : h.at("sections")) {
      const json &jo = sec.at("offset"), &jn = sec.at("bytes");
      if (!jo.is_number_unsigned() || !jn.is_number_unsigned()) fail(path + ": corrupt model file (a section's offset or size is not a whole number)");
      const uint64_t off = jo, n = jn;
      if (off > data_bytes || n > data_bytes - off) fail(path + ": corrupt model file (section '" + sec.at("name").get<std::string>() + "' out of range)");
      b.sections[sec.at("name")] = d.substr(head_bytes + off, n);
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
