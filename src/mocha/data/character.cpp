#include "mocha/data/character.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <set>

#include "mocha/core/error.h"
#include "mocha/core/file.h"

namespace mocha {

const std::vector<std::pair<std::string, std::string>>& builtinCharacterFiles();  // generated

using json = nlohmann::json;

Character Character::fromJson(const std::string& text, const std::string& src) {
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {  // parse_error, and out_of_range for numbers too large for a double
    fail(src + ": not valid JSON (" + e.what() + ")");
  }
  auto str = [&](const json& o, const char* key, bool required, const std::string& where) -> std::string {
    if (!o.contains(key)) {
      if (required) fail(src + ": missing field '" + where + key + "'");
      return "";
    }
    if (!o[key].is_string()) fail(src + ": field '" + where + key + "' must be a string");
    return o[key].get<std::string>();
  };
  if (!j.is_object()) fail(src + ": a character must be a JSON object");
  if (str(j, "format", true, "") != "mocha-character") fail(src + ": field 'format' must be \"mocha-character\"");
  if (!j.contains("version") || !j["version"].is_number_integer() || j["version"].get<int>() != 1)
    fail(src + ": field 'version' must be 1 (the version this mocha reads)");
  Character c;
  c.name = str(j, "name", true, "");
  if (c.name.empty() || c.name.find_first_of(" /\\\t\n") != std::string::npos)
    fail(src + ": field 'name' must be a non-empty word without spaces or slashes");
  c.description = str(j, "description", false, "");
  if (!j.contains("clips") || !j["clips"].is_object()) fail(src + ": missing object field 'clips'");
  const json& cl = j["clips"];
  c.dataset = str(cl, "dataset", true, "clips.");
  c.style = str(cl, "style", true, "clips.");
  if (cl.contains("contents")) {
    if (!cl["contents"].is_array()) fail(src + ": field 'clips.contents' must be an array of strings");
    for (const auto& x : cl["contents"]) {
      if (!x.is_string()) fail(src + ": field 'clips.contents' must be an array of strings");
      c.contents.push_back(x);
    }
  }
  if (j.contains("bone_scale")) {
    const json& b = j["bone_scale"];
    if (!b.is_object()) fail(src + ": field 'bone_scale' must be an object");
    auto positive = [&](const json& v, const std::string& what) {
      if (!v.is_number() || !(v.get<double>() > 0) || !std::isfinite(v.get<double>()) || v.get<double>() > 100)
        fail(src + ": " + what + " must be a positive number (at most 100)");
      return v.get<double>();
    };
    if (b.contains("global")) c.global_scale = positive(b["global"], "bone_scale.global");
    if (b.contains("joints")) {
      if (!b["joints"].is_object()) fail(src + ": field 'bone_scale.joints' must be an object of joint: factor");
      for (auto it = b["joints"].begin(); it != b["joints"].end(); ++it)
        c.joint_scale[it.key()] = positive(it.value(), "bone_scale.joints." + it.key());
    }
  }
  return c;
}

Character Character::load(const std::string& path) { return fromJson(readFile(path), path); }

std::string Character::toJson() const {
  json j;
  j["format"] = "mocha-character";
  j["version"] = 1;
  j["name"] = name;
  if (!description.empty()) j["description"] = description;
  j["clips"] = {{"dataset", dataset}, {"style", style}};
  if (!contents.empty()) j["clips"]["contents"] = contents;
  if (hasProportions()) {
    j["bone_scale"]["global"] = global_scale;
    j["bone_scale"]["joints"] = json::object();
    for (const auto& [k, v] : joint_scale) j["bone_scale"]["joints"][k] = v;
  }
  return j.dump(2);
}

bool Character::selects(const ClipInfo& clip) const {
  if (clip.dataset != dataset || clip.style != style) return false;
  return contents.empty() || std::find(contents.begin(), contents.end(), clip.content) != contents.end();
}

BoneScale Character::boneScale(const SkeletonMap& map) const {
  BoneScale s;
  s.global = global_scale;
  if (joint_scale.empty()) return s;
  s.per_joint.assign(size_t(map.joints()), 1.0);
  for (const auto& [joint, f] : joint_scale) {
    int j = map.skeleton.find(joint);
    if (j < 0) fail("character '" + name + "': bone_scale names joint '" + joint + "', which is not in skeleton profile '" + map.profile.name + "'");
    s.per_joint[j] = f;
  }
  return s;
}

const std::vector<Character>& builtinCharacters() {
  static const std::vector<Character> all = [] {
    std::vector<Character> v;
    std::set<std::string> names;
    for (const auto& [file, text] : builtinCharacterFiles()) {
      v.push_back(Character::fromJson(text, "built-in character " + file));
      if (!names.insert(v.back().name).second) fail("built-in character name '" + v.back().name + "' repeats");
    }
    std::sort(v.begin(), v.end(), [](const Character& a, const Character& b) { return a.name < b.name; });
    return v;
  }();
  return all;
}

std::vector<Character> loadCharacters(const std::string& where) {
  if (where.empty() || where == "builtin") return builtinCharacters();
  namespace fs = std::filesystem;
  std::error_code ec;
  std::vector<Character> v;
  if (fs::is_directory(where, ec)) {
    std::vector<fs::path> files;
    for (const auto& e : fs::directory_iterator(where))
      if (e.path().extension() == ".json") files.push_back(e.path());
    std::sort(files.begin(), files.end());
    for (const auto& f : files) v.push_back(Character::load(f.string()));
    if (v.empty()) fail(where + ": no character .json files in this folder");
  } else if (fs::is_regular_file(where, ec)) {
    v.push_back(Character::load(where));
  } else {
    fail(where + ": no such character file or folder");
  }
  std::set<std::string> names;
  for (const auto& c : v)
    if (!names.insert(c.name).second) fail(where + ": character name '" + c.name + "' is used twice");
  return v;
}

}  // namespace mocha
