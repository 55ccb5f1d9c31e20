#include "mocha/format/network_motion.h"

#include "mocha/core/error.h"
#include "mocha/core/motion_ops.h"
#include "mocha/format/bvh.h"

namespace mocha {

Motion loadNetworkMotion(const std::string& path, const SkeletonProfile& profile, double fps, SkeletonMap& map,
                         double metres_per_unit) {
  BvhReadOptions ro;
  BvhUnits units;
  ro.metres_per_unit = metres_per_unit;
  if (ro.metres_per_unit == 0 && !profile.units.empty() && parseUnits(profile.units, units)) ro.metres_per_unit = units.metres_per_unit;
  BvhClip bvh = readBvh(path, ro);
  if (bvh.motion.frames < 2) fail(path + ": the clip has " + std::to_string(bvh.motion.frames) + " frame(s); at least 2 are needed");
  if (!(bvh.motion.fps() >= 1.0 && bvh.motion.fps() <= 1000.0))
    fail(path + ": frame rate " + std::to_string(bvh.motion.fps()) + " fps cannot be resampled (1 to 1000 fps supported)");
  map = mapSkeleton(profile, bvh.motion.skeleton, path);
  Motion net = extractMotion(bvh.motion, map);
  return fps > 0 ? resampleMotion(net, fps) : net;
}

}  // namespace mocha
