// Characters: a named set of clips plus optional body proportions.
//
// JSON (format "mocha-character", version 1):
//   {
//     "format": "mocha-character", "version": 1,
//     "name": "ogre", "description": "...",
//     "clips": {"dataset": "bandai-namco-2", "style": "masculine", "contents": ["walk", "run"]},
//                                      // "contents" optional: all contents when absent
//     "bone_scale": {"global": 1.1, "joints": {"LowerArm_L": 2.0, "LowerArm_R": 2.0}}
//   }
// "bone_scale" is optional; joint factors scale the bone that starts at the named joint (see
// BoneScale in data/augment.h). The paper treats each character-emotion pair as a character; the
// built-in characters are the Bandai and Xia styles plus proportion-changed ones.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "mocha/data/augment.h"
#include "mocha/data/dataset.h"

namespace mocha {

struct Character {
  std::string name, description;
  std::string dataset;                // matches ClipInfo::dataset
  std::string style;                  // matches ClipInfo::style
  std::vector<std::string> contents;  // empty = all
  double global_scale = 1.0;
  std::map<std::string, double> joint_scale;

  static Character fromJson(const std::string& text, const std::string& source);
  static Character load(const std::string& path);
  std::string toJson() const;

  bool selects(const ClipInfo& clip) const;
  bool hasProportions() const { return global_scale != 1.0 || !joint_scale.empty(); }
  // The bone scale on a mapped skeleton; throws when a named joint is not in it.
  BoneScale boneScale(const SkeletonMap& map) const;
};

const std::vector<Character>& builtinCharacters();
// Built-ins, or every *.json in a folder, or one file.
std::vector<Character> loadCharacters(const std::string& folder_or_file_or_builtin);

}  // namespace mocha
