// The model bundle: one file per trained system, everything the runtime needs.
//
// Layout: the container (format/container.h) with magic "MOCHAMDL", whose body is the sections'
// bytes back to back. (Version 1 framed the same header and sections without the body's length;
// it is still read.)
// The header holds the configuration (network options, feature options), the skeleton profile,
// the network skeleton of the training data, the normalisation statistics, free-form training
// metadata, and the list of sections {name, offset, bytes}. Sections hold weights (libtorch
// archives): "generator" (the EMA generator) and, per character, "character/<name>" (its context
// matcher, feature statistics and nearest-neighbour database; see nn/character_model.h). The
// header's "characters" object holds each character's metadata (JSON: configuration, output
// skeleton, source clips, proportions, training record); a character is added to a bundle by
// adding both, without retraining stage 1.
// Written atomically; validated on load (magic, version, sizes, checksum), with messages that
// name the file and what is wrong.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "mocha/core/features.h"

namespace mocha {

// Version 3: sections may hold float16 parameters (`mocha model pack`), which a reader of version 2
// would load without converting them. Versions 1 (before the container framing) and 2 are read too.
constexpr uint32_t kModelBundleVersion = 3;

struct NormStats {
  std::vector<float> x_mean, x_std, y_mean, y_std;  // [joints][15]
  std::vector<float> root_mean, root_std;           // [6]
};

// Every statistic within 1e-5 relative of the other's (the same dataset cache's, whatever
// rounding a file format added).
bool nearlyEqual(const NormStats& a, const NormStats& b);

struct ModelBundle {
  std::string generator_json;   // nn::GeneratorOptions as JSON (see nn/generator_options.h)
  FeatureOptions features;
  SkeletonProfile profile;
  Skeleton skeleton;            // network joints of the training data (rest offsets, metres)
  NormStats stats;
  std::string metadata_json = "{}";  // training command, data, wall time, figures
  std::map<std::string, std::string> sections;  // name -> bytes
  std::map<std::string, std::string> characters;  // name -> metadata JSON (section "character/<name>")

  SkeletonMap skeletonMap() const;  // profile applied to `skeleton`
};

// Whether two bundles hold the same stage-1 networks: the generator's configuration, its stored
// weights (in the same number format) and the normalisation statistics.
bool sameStage1Networks(const ModelBundle& a, const ModelBundle& b);

// `base` with the characters `names` of `other` (all of them when `names` is empty) added, or
// replacing base's of the same name: characters trained on the same stage-1 networks in several
// runs, put into one bundle. Throws mocha::Error when other's generator weights, configuration
// or statistics are not base's, or a name is not among other's characters; `other_path` names
// it in messages.
ModelBundle withCharactersOf(const ModelBundle& base, const ModelBundle& other, const std::vector<std::string>& names,
                             const std::string& other_path);

void writeModelBundle(const std::string& path, const ModelBundle& bundle);
ModelBundle readModelBundle(const std::string& path);
// The same on bytes already read; `path` names them in messages.
ModelBundle parseModelBundle(const std::string& bytes, const std::string& path);

}  // namespace mocha
