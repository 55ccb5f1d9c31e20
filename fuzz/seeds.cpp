// Writes the fuzz corpus's seed files: synthetic files made with the tests' generators (a
// skeleton and motion, tests/test_util.h) in every binary format the targets read, plus shortened
// copies of real BVH files. scripts/fuzz.sh runs it and adds the built-in profile and character
// JSON files from data/.
//   fuzz_seeds CORPUS_DIR [REAL.bvh ...]
#include <cstdio>
#include <filesystem>
#include <string>

#include "mocha/core/error.h"
#include "mocha/core/features.h"
#include "mocha/core/file.h"
#include "mocha/core/motion_ops.h"
#include "mocha/data/character.h"
#include "mocha/data/dataset_cache.h"
#include "mocha/format/bvh.h"
#include "mocha/live/vmc.h"
#include "mocha/format/checkpoint.h"
#include "mocha/format/container.h"
#include "mocha/format/model_bundle.h"
#include "test_util.h"

namespace fs = std::filesystem;
using namespace mocha;

namespace {

std::string dir;

void put(const std::string& target, const std::string& name, const std::string& bytes) {
  fs::create_directories(dir + "/" + target);
  writeFileAtomic(dir + "/" + target + "/" + name, bytes);
}

// The hierarchy and the first `frames` data lines of a real BVH file.
std::string shortened(const std::string& text, int frames) {
  const size_t at = text.find("Frames:");
  const size_t time = text.find("Frame Time:", at);
  if (at == std::string::npos || time == std::string::npos) return text.substr(0, 4096);
  size_t end = text.find('\n', time);
  const std::string frame_time = text.substr(time, end - time);
  std::string out = text.substr(0, at) + "Frames: " + std::to_string(frames) + "\n" + frame_time + "\n";
  for (int f = 0; f < frames && end != std::string::npos; ++f) {
    const size_t next = text.find('\n', end + 1);
    out += text.substr(end + 1, next == std::string::npos ? std::string::npos : next - end);
    end = next;
  }
  return out;
}

NormStats statsFor(int joints) {
  const size_t n = size_t(joints) * kJointChannels;
  return {std::vector<float>(n, 0.f), std::vector<float>(n, 1.f), std::vector<float>(n, 0.f), std::vector<float>(n, 1.f),
          std::vector<float>(kRootChannels, 0.f), std::vector<float>(kRootChannels, 1.f)};
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: fuzz_seeds CORPUS_DIR [REAL.bvh ...]\n");
    return 2;
  }
  dir = argv[1];
  try {
    const SkeletonMap map = mapSkeleton(findProfile("mocha24"), test::mochaSkeleton(), "seed");
    const Motion motion = test::syntheticMotion(map.skeleton, 6, 30);
    put("bvh", "synthetic.bvh", formatBvh(motion, nullptr));
    {
      // A VMC frame: a bundle of the root, two bones, OK and the time.
      live::VmcFrame f;
      f.has_root = true;
      f.root = {"root", {0, 0, 0}, Quat()};
      f.bones = {{"Hips", {0, 0.9, 0}, Quat()}, {"LeftUpperLeg", {0.1, -0.05, 0}, Quat()}};
      f.time = 1.5;
      put("osc", "vmc-frame.osc", live::encodeVmcFrame(f));
    }
    for (int i = 2; i < argc; ++i) put("bvh", fs::path(argv[i]).stem().string() + "-short.bvh", shortened(readFile(argv[i]), 3));

    ModelBundle b;
    b.generator_json = R"({"channels": 16})";
    b.profile = map.profile;
    b.skeleton = map.skeleton;
    b.stats = statsFor(map.joints());
    b.sections["generator"] = "weights";
    b.sections["character/proud"] = "matcher";
    b.characters["proud"] = R"({"description": "seed"})";
    const std::string tmp = dir + "/.seed.tmp";
    writeModelBundle(tmp, b);
    put("model_bundle", "synthetic.mocha", readFile(tmp));

    train::CheckpointHeader h;
    h.task = "stage2";
    h.identity = "stage2, character 'proud'";
    h.step = 40;
    h.steps = 100;
    h.seed = 1777;
    writeContainer(tmp, train::kCheckpointMagic, train::kCheckpointVersion, h.toJson(), "torch archive");
    put("checkpoint", "synthetic.mck", readFile(tmp));

    DatasetCache c;
    c.map = map;
    c.characters.push_back(Character::fromJson(R"({"format": "mocha-character", "version": 1, "name": "tall", "clips": {"dataset": "toy", "style": "proud"}, "bone_scale": {"global": 1.2}})", "seed"));
    CacheEntry e;
    e.clip.name = "toy_walk_proud_001";
    e.clip.path = "/nonexistent/toy_walk_proud_001.bvh";
    e.clip.dataset = "toy";
    e.clip.content = "walk";
    e.clip.style = "proud";
    e.character = "tall";
    e.frames = buildClipFrames(test::syntheticMotion(map.skeleton, 20, c.features.fps), map, c.features);
    c.entries.push_back(e);
    const NormStats s = statsFor(map.joints());
    c.stats = {s.x_mean, s.x_std, s.y_mean, s.y_std, s.root_mean, s.root_std, 1};
    writeDatasetCache(tmp, c);
    put("dataset_cache", "synthetic.mdc", readFile(tmp));
    fs::remove(tmp);

  } catch (const Error& e) {
    std::fprintf(stderr, "fuzz_seeds: %s\n", e.what());
    return 1;
  }
  return 0;
}
