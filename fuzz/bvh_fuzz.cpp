// BVH text: the parser (units detected), then what a parsed file goes on to: profile detection,
// the network joints, and the writer, whose output must parse again.
#include "mocha/core/motion_ops.h"
#include "mocha/core/profile.h"
#include "mocha/format/bvh.h"
#include "fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace mocha;
  fuzz::expectParsedOrRefused(fuzz::bytesOf(data, size), [](const std::string& text) {
    const BvhClip clip = parseBvh(text, "fuzz.bvh");
    SkeletonMap map;
    if (detectProfile(clip.motion.skeleton, &map) >= 0) (void)extractMotion(clip.motion, map);
    const std::string again = formatBvh(clip.motion, &clip.channels, {clip.units.metres_per_unit, 6});
    const BvhClip back = parseBvh(again, "fuzz-again.bvh", {clip.units.metres_per_unit});
    if (back.motion.frames != clip.motion.frames || back.motion.joints() != clip.motion.joints()) __builtin_trap();
  });
  return 0;
}
