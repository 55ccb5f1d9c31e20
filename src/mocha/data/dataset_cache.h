// The dataset cache written by `mocha dataset build`: every clip of the chosen datasets, mapped
// to one skeleton profile, resampled to the feature frame rate, optionally mirrored, re-expressed
// for each character that uses it (with that character's proportions), in the reference's
// per-frame layout (ClipFrames: root bone + network joints). Windows' X/Y/root features are
// computed from it on demand (computeWindow), which is fast; the normalisation statistics of
// the training windows are stored with it.
//
// File layout: the container (format/container.h) with magic "MOCHADS\0", its header the JSON
// of writeDatasetCache, its body (little-endian): per entry, per bone a u8 "constant
// translation" flag, the translations (one per bone if constant, else per frame), rotations
// (float w x y z per frame and bone), contacts (u8 [frames][2]); then the statistics as float
// arrays. Written atomically; read back with full validation (magic, version, sizes, checksum).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "mocha/core/features.h"
#include "mocha/data/character.h"
#include "mocha/data/dataset.h"

namespace mocha {

// The file format (format/container.h, magic "MOCHADS\0"); version 1, framed before the
// container, is still read.
constexpr uint32_t kDatasetCacheVersion = 2;

struct FeatureStats {
  // [joints][15] over (windows x frames) of the training split; std has 1e-6 added.
  std::vector<float> x_mean, x_std, y_mean, y_std;
  std::vector<float> root_mean, root_std;  // [6]
  long long windows = 0;
};

struct CacheEntry {
  ClipInfo clip;
  std::string character;  // "" when no character selects the clip
  bool mirrored = false;
  int64_t source_size = 0, source_mtime = 0;  // of clip.path when built (staleness check)
  ClipFrames frames;
};

struct DatasetCache {
  SkeletonMap map;
  FeatureOptions features;
  bool mirror = false;
  MirrorFrames mirror_frames;  // detected on the first clips (empty without mirroring)
  int stats_stride = 20;
  std::vector<Character> characters;
  std::vector<CacheEntry> entries;
  FeatureStats stats;
  uint64_t fingerprint = 0;  // of the inputs and options: equal fingerprints = same build

  // Entries per character, content, style, split.
  long long totalFrames() const;
};

struct DatasetBuildOptions {
  std::vector<std::string> sources;       // dataset folders, archives or names
  std::string profile;                    // "" = detect from the first clip
  std::string characters = "builtin";     // "builtin", a folder or a file
  FeatureOptions features;
  bool mirror = true;                     // the reference's mirror augmentation
  int stats_stride = 20;                  // window stride for the statistics (reference: 20)
  int threads = 0;                        // 0 = all cores
  DatasetOptions dataset;
  bool progress = true;
};

// Indexes, parses and converts everything; throws mocha::Error (naming the file) on bad input.
DatasetCache buildDatasetCache(const DatasetBuildOptions& options);
// The fingerprint a build with these options would have (reads only file sizes and times).
uint64_t datasetFingerprint(const DatasetBuildOptions& options, const std::vector<ClipInfo>& clips);

void writeDatasetCache(const std::string& path, const DatasetCache& cache);
struct CacheReadOptions {
  bool velocities = true;    // false skips ClipFrames::vel/ang (enough for listing the contents)
  bool allow_stale = false;  // false: a cache whose source files changed since the build is an error
};
DatasetCache readDatasetCache(const std::string& path, const CacheReadOptions& options = {});
// The same on bytes already read; `path` names them in messages.
DatasetCache parseDatasetCache(const std::string& bytes, const std::string& path, const CacheReadOptions& options = {});
// Number of source files that changed or vanished since the cache was built.
int staleSources(const DatasetCache& cache);

// A cache entry as a motion on the network joints (hips in world space).
Motion motionFromClipFrames(const ClipFrames& frames, const Skeleton& skeleton);

// The floor of the cache's training split: the median over its unmirrored training clips (on the
// data's own proportions) of each clip's floor, the median over frames of the lower toe's height.
// Bundles record it (format/network_motion.h: setModelFloor) to put retargeted inputs' feet there.
// Throws mocha::Error when the profile names no toes or the split has no clip.
double trainingFloor(const DatasetCache& cache);

// Start frames of the windows of one entry (the reference's rule: starts 0, stride, 2 stride, ...
// while start < frames - 15 and start + window <= frames).
std::vector<int> windowStarts(int frames, int window, int stride);


// Computes the normalisation statistics over the training entries.
FeatureStats computeStats(const std::vector<CacheEntry>& entries, int window, int stride, int threads, bool progress);

}  // namespace mocha
