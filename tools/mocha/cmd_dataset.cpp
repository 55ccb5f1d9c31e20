#include <chrono>
#include <cstdio>
#include <filesystem>
#include <memory>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/data/dataset_cache.h"
#include "commands.h"
#include "options.h"

namespace mocha::cli {

namespace {

struct BuildArgs {
  std::vector<std::string> data;
  std::string out, profile, characters = "builtin", reference = "pelvis", cache_dir;
  double fps = 60;
  int window = 60, threads = 0, stride = 20;
  bool no_mirror = false, force = false, quiet = false;
};

void printCounts(const char* title, const std::map<std::string, long long>& m) {
  std::printf("%s:\n", title);
  for (const auto& [k, v] : m) std::printf("  %-28s %lld\n", k.empty() ? "(none)" : k.c_str(), v);
}

void build(const BuildArgs& a) {
  DatasetBuildOptions o;
  o.sources = a.data;
  o.profile = a.profile;
  o.characters = a.characters;
  o.features.fps = a.fps;
  o.features.window = a.window;
  if (a.reference == "pelvis") o.features.reference.mode = ReferenceMode::Pelvis;
  else if (a.reference == "smoothed") o.features.reference.mode = ReferenceMode::Smoothed;
  else fail("--reference must be 'pelvis' (the paper) or 'smoothed' (the reference code), not '" + a.reference + "'");
  o.mirror = !a.no_mirror;
  o.stats_stride = a.stride;
  o.threads = a.threads;
  o.dataset.cache_dir = a.cache_dir;
  o.dataset.quiet = a.quiet;
  o.progress = !a.quiet;
  for (const std::string& s : a.data) refuseOverwritingInput(a.out, "-o", s);
  checkWritable(a.out);
  std::error_code ec;
  if (!a.force && std::filesystem::exists(a.out, ec)) {
    try {
      DatasetCache old = readDatasetCache(a.out, {false, true});
      DatasetIndex idx;
      for (const auto& s : o.sources) idx.add(indexDataset(s, o.dataset));
      if (old.fingerprint == datasetFingerprint(o, idx.clips)) {
        std::printf("%s is up to date (use --force to rebuild)\n", a.out.c_str());
        return;
      }
    } catch (const Error&) {
      // Unreadable or stale: rebuild.
    }
  }
  auto t0 = std::chrono::steady_clock::now();
  DatasetCache c = buildDatasetCache(o);
  writeDatasetCache(a.out, c);
  double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("wrote %s: %zu entries, %lld frames at %g fps, %lld training windows for the statistics, %.1f s\n", a.out.c_str(),
              c.entries.size(), c.totalFrames(), c.features.fps, c.stats.windows, secs);
}

void infoIndex(const std::string& path, const std::string& cache_dir) {
  DatasetOptions o;
  o.cache_dir = cache_dir;
  DatasetIndex idx = indexDataset(path, o);
  std::printf("dataset: %s\n", path.c_str());
  std::printf("clips:   %zu\n", idx.clips.size());
  // Frames and duration need the headers of every file: read Frames/Frame Time quickly.
  long long frames = 0;
  double seconds = 0;
  for (const auto& c : idx.clips) {
    std::FILE* f = std::fopen(c.path.c_str(), "rb");
    if (!f) fail(c.path + ": cannot open");
    char buf[1 << 16];
    std::string head;
    size_t n;
    while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) {
      head.append(buf, n);
      if (head.find("Frame Time") != std::string::npos && head.find('\n', head.find("Frame Time")) != std::string::npos) break;
    }
    std::fclose(f);
    size_t p = head.find("Frames:"), q = head.find("Frame Time:");
    if (p == std::string::npos || q == std::string::npos) fail(c.path + ": no 'Frames:' / 'Frame Time:' header");
    const long long nf = std::atoll(head.c_str() + p + 7);
    const double ft = std::atof(head.c_str() + q + 11);
    frames += nf;
    seconds += nf * ft;
  }
  std::printf("frames:  %lld\nduration: %.1f s (%.1f min)\n", frames, seconds, seconds / 60);
  auto conv = [](const std::map<std::string, int>& m) {
    std::map<std::string, long long> r;
    for (const auto& [k, v] : m) r[k] = v;
    return r;
  };
  printCounts("clips per content", conv(idx.countBy("content")));
  printCounts("clips per style", conv(idx.countBy("style")));
  printCounts("clips per split", conv(idx.countBy("split")));
  std::map<std::string, long long> per_char;
  for (const auto& ch : builtinCharacters())
    for (const auto& c : idx.clips)
      if (ch.selects(c)) ++per_char[ch.name];
  printCounts("clips per built-in character", per_char);
}

void infoCache(const std::string& path) {
  DatasetCache c = readDatasetCache(path, {false, true});
  std::printf("cache:    %s\n", path.c_str());
  std::printf("profile:  %s (%d network joints)\n", c.map.profile.name.c_str(), c.map.joints());
  std::printf("features: %g fps, window %d, reference %s, mirror %s\n", c.features.fps, c.features.window,
              c.features.reference.mode == ReferenceMode::Pelvis ? "pelvis" : "smoothed", c.mirror ? "on" : "off");
  std::printf("entries:  %zu\n", c.entries.size());
  std::printf("frames:   %lld (%.1f min)\n", c.totalFrames(), c.totalFrames() / c.features.fps / 60);
  std::printf("statistics: %lld training windows (stride %d)\n", c.stats.windows, c.stats_stride);
  const int stale = staleSources(c);
  if (stale) std::printf("STALE: %d source files changed since the build: run 'mocha dataset build' again\n", stale);
  std::map<std::string, long long> content, style, character, split, frames_char;
  for (const auto& e : c.entries) {
    ++content[e.clip.content];
    ++style[e.clip.style];
    ++character[e.character];
    ++split[splitName(e.clip.split)];
    frames_char[e.character] += e.frames.frames;
  }
  printCounts("entries per content", content);
  printCounts("entries per style", style);
  printCounts("entries per character", character);
  printCounts("frames per character", frames_char);
  printCounts("entries per split", split);
  std::printf("characters:\n");
  for (const auto& ch : c.characters) {
    std::printf("  %-16s %s / %s", ch.name.c_str(), ch.dataset.c_str(), ch.style.c_str());
    if (ch.hasProportions()) {
      std::printf("  proportions: global %.2f", ch.global_scale);
      for (const auto& [j, f] : ch.joint_scale) std::printf(", %s x%.2f", j.c_str(), f);
    }
    std::printf("\n");
  }
}

}  // namespace

void addDatasetCommands(CLI::App& app) {
  auto* ds = app.add_subcommand("dataset", "Index motion datasets and build feature caches");
  ds->require_subcommand(1);
  auto a = std::make_shared<BuildArgs>();
  auto* b = ds->add_subcommand("build", "Build a versioned dataset cache (clips, characters, normalisation statistics)");
  b->add_option("--data", a->data, "Dataset folder, .tar.xz or name (bandai-namco-1, bandai-namco-2, xia-subset); repeatable")->required();
  b->add_option("-o,--output", a->out, "Cache file to write")->required();
  b->add_option("--profile", a->profile, "Skeleton profile (built-in name or JSON); default: detect");
  b->add_option("--characters", a->characters, "Characters: 'builtin', a folder of JSON files or one file")->capture_default_str();
  b->add_option("--fps", a->fps, "Feature frame rate (clips are resampled)")->capture_default_str()->check(RealIn(1, 1000));
  b->add_option("--window", a->window, "Window length T in frames")->capture_default_str()->check(WholeIn(4, 10000));
  b->add_option("--reference", a->reference, "Reference frame: pelvis (paper) or smoothed (reference code)")->capture_default_str();
  b->add_option("--stats-stride", a->stride, "Window stride for the normalisation statistics")->capture_default_str()->check(WholeIn(1, 100000));
  b->add_flag("--no-mirror", a->no_mirror, "Do not add mirrored copies (mirror augmentation is on by default, as the reference)");
  b->add_option("--threads", a->threads, "Worker threads (0 = all cores)")->capture_default_str()->check(WholeIn(0, 256));
  b->add_option("--cache-dir", a->cache_dir, "Where archives are unpacked (default ~/.cache/mocha)");
  b->add_flag("--force", a->force, "Rebuild even when the cache is up to date");
  b->add_flag("-q,--quiet", a->quiet, "No progress output");
  b->callback([a] { build(*a); });

  auto path = std::make_shared<std::string>();
  auto cache_dir = std::make_shared<std::string>();
  auto* inf = ds->add_subcommand("info", "Clips, frames, duration and counts per content, style and character (folder, archive or cache)");
  inf->add_option("path", *path, "Dataset folder, .tar.xz, name, or a cache built by 'mocha dataset build'")->required();
  inf->add_option("--cache-dir", *cache_dir, "Where archives are unpacked (default ~/.cache/mocha)");
  inf->callback([path, cache_dir] {
    std::error_code ec;
    if (std::filesystem::is_regular_file(*path, ec)) {
      std::FILE* f = std::fopen(path->c_str(), "rb");
      char magic[8] = {0};
      if (f) {
        size_t n = std::fread(magic, 1, 8, f);
        (void)n;
        std::fclose(f);
      }
      if (std::string(magic, 7) == "MOCHADS") return infoCache(*path);
    }
    infoIndex(*path, *cache_dir);
  });
}

}  // namespace mocha::cli
