// The smallest streaming consumer of mocha: read a BVH onto the model's joints, push it through
// a Characterizer one frame at a time, as a live stream would arrive, and print each output
// frame's hips position and the rotation of one joint. Links only mocha::runtime (libmocha.so);
// torch is never seen here.
//
//   mocha_stream MODEL.mocha CHARACTER INPUT.bvh [JOINT]
#include <cstdio>
#include <exception>
#include <string>

#include <mocha/core/error.h>
#include <mocha/format/network_motion.h>
#include <mocha/runtime/characterizer.h>

int main(int argc, char** argv) {
  if (argc < 4) {
    std::fprintf(stderr, "usage: %s MODEL.mocha CHARACTER INPUT.bvh [JOINT]\n", argv[0]);
    return 2;
  }
  try {
    const mocha::ModelBundle model = mocha::readModelBundle(argv[1]);
    mocha::CharacterizerOptions options;
    options.character = argv[2];
    mocha::Characterizer characterizer(model, options);

    // The BVH on the model's network joints at the model's rate (a live source would map its
    // skeleton once the same way, then send poses).
    mocha::SkeletonMap map;
    const mocha::Motion source = mocha::loadNetworkMotion(argv[3], model.profile, characterizer.fps(), map);
    const mocha::Skeleton& joints = characterizer.inputSkeleton();
    const int shown = argc > 4 ? joints.find(argv[4]) : 1;
    if (shown < 0) mocha::fail(std::string("no joint named '") + argv[4] + "' in the model");

    std::printf("# %d frames at %.0f fps into %s; columns: frame, hips x y z (m), %s w x y z\n", source.frames,
                characterizer.fps(), argv[2], joints.names[size_t(shown)].c_str());
    mocha::Pose in;
    for (int f = 0; f < source.frames; ++f) {
      in.rotations.assign(source.rotations.begin() + ptrdiff_t(f) * source.joints(),
                          source.rotations.begin() + ptrdiff_t(f + 1) * source.joints());
      in.positions.assign(source.positions.begin() + ptrdiff_t(f) * source.joints(),
                          source.positions.begin() + ptrdiff_t(f + 1) * source.joints());
      const mocha::Pose out = characterizer.push(in);
      const mocha::Vec3& h = out.positions[0];
      const mocha::Quat& q = out.rotations[size_t(shown)];
      std::printf("%d %.4f %.4f %.4f %.4f %.4f %.4f %.4f\n", f, h.x, h.y, h.z, q.w, q.x, q.y, q.z);
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "mocha_stream: %s\n", e.what());
    return 1;
  }
  return 0;
}
