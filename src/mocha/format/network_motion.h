// A BVH file onto a skeleton profile's network joints, in one step: read (units), map the
// skeleton, extract the network joints' motion, resample.
#pragma once

#include <string>

#include "mocha/core/profile.h"

namespace mocha {

// A BVH file on the profile's network joints, resampled to `fps` (0: at the file's own rate);
// `map` receives the mapping.
// Units: `metres_per_unit` when non-zero, else the profile's if it names them, else detected.
// Throws mocha::Error naming the file (unreadable BVH, a skeleton the profile does not fit, fewer
// than 2 frames, a frame rate outside 1-1000 fps).
Motion loadNetworkMotion(const std::string& path, const SkeletonProfile& profile, double fps, SkeletonMap& map,
                         double metres_per_unit = 0);

}  // namespace mocha
