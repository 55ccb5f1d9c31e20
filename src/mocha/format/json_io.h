// JSON forms of the runtime's settings and skeletons, shared by every file format that stores
// them (dataset caches, model bundles). Readers throw nlohmann::json exceptions on missing
// fields; callers turn them into mocha::Error with the file's name.
#pragma once

#include <nlohmann/json.hpp>

#include "mocha/core/features.h"

namespace mocha {

nlohmann::json skeletonToJson(const Skeleton& s);
Skeleton skeletonFromJson(const nlohmann::json& j);

nlohmann::json featureOptionsToJson(const FeatureOptions& f);
FeatureOptions featureOptionsFromJson(const nlohmann::json& j);

}  // namespace mocha
