#include "mocha/data/dataset_cache.h"

#include <sys/stat.h>

#include <algorithm>
#include <cmath>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <nlohmann/json.hpp>
#include <set>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/data/augment.h"
#include "mocha/data/parallel.h"
#include "mocha/data/progress.h"
#include "mocha/format/bvh.h"
#include "mocha/format/container.h"
#include "mocha/format/network_motion.h"

namespace mocha {

using json = nlohmann::json;

namespace {

const char kMagic[8] = {'M', 'O', 'C', 'H', 'A', 'D', 'S', '\0'};

void fileStamp(const std::string& path, int64_t& size, int64_t& mtime) {
  struct stat st;
  if (::stat(path.c_str(), &st) != 0) {
    size = -1;
    mtime = -1;
    return;
  }
  size = int64_t(st.st_size);
  mtime = int64_t(st.st_mtim.tv_sec) * 1000000000 + st.st_mtim.tv_nsec;
}

// A source clip on the network joints, with its mapping.
struct NetworkClip {
  Motion motion;
  SkeletonMap map;
};

// One source clip on the network joints -> its cache entries (per character, plain and mirrored).
std::vector<CacheEntry> convertClip(const ClipInfo& info, const NetworkClip& clip, const std::vector<const Character*>& chars,
                                    const DatasetBuildOptions& opt, const MirrorFrames& mirror) {
  const Motion& net = clip.motion;
  const SkeletonMap& map = clip.map;
  std::vector<CacheEntry> out;
  int64_t size = 0, mtime = 0;
  fileStamp(info.path, size, mtime);
  std::vector<const Character*> targets = chars;
  if (targets.empty()) targets.push_back(nullptr);
  for (const Character* c : targets) {
    Motion m = c && c->hasProportions() ? scaleBones(net, map, c->boneScale(map)) : net;
    for (int mirrored = 0; mirrored < (opt.mirror ? 2 : 1); ++mirrored) {
      CacheEntry e;
      e.clip = info;
      e.character = c ? c->name : "";
      e.mirrored = mirrored;
      e.source_size = size;
      e.source_mtime = mtime;
      e.frames = buildClipFrames(mirrored ? mirrorMotion(m, map, mirror) : m, map, opt.features);
      out.push_back(std::move(e));
    }
  }
  return out;
}

void appendBytes(std::string& s, const void* p, size_t n) { s.append(static_cast<const char*>(p), n); }
template <typename T> void appendPod(std::string& s, const T& v) { appendBytes(s, &v, sizeof v); }

class Reader {
 public:
  Reader(std::string_view data, const std::string& path) : d_(data), path_(path) {}
  void read(void* dst, size_t n) {
    if (n > d_.size() - pos_) fail(path_ + ": truncated (the file ends inside its data)");
    std::memcpy(dst, d_.data() + pos_, n);
    pos_ += n;
  }
  template <typename T> T pod() { T v; read(&v, sizeof v); return v; }
  size_t pos() const { return pos_; }

 private:
  std::string_view d_;
  const std::string& path_;
  size_t pos_ = 0;
};

}  // namespace


long long DatasetCache::totalFrames() const {
  long long n = 0;
  for (const auto& e : entries) n += e.frames.frames;
  return n;
}

std::vector<int> windowStarts(int frames, int window, int stride) {
  std::vector<int> s;
  for (int j = 0; j < frames - 15 && j + window <= frames; j += std::max(1, stride)) s.push_back(j);
  return s;
}

uint64_t datasetFingerprint(const DatasetBuildOptions& opt, const std::vector<ClipInfo>& clips) {
  json j;
  // What a cache holds, not how it is framed: version 2 only changed the framing, so caches built
  // before it stay up to date.
  j["version"] = 1;
  j["profile"] = opt.profile;
  j["characters"] = json::array();
  for (const auto& c : loadCharacters(opt.characters)) j["characters"].push_back(c.toJson());
  j["features"] = json::parse(opt.features.toJson());
  j["mirror"] = opt.mirror;
  j["stats_stride"] = opt.stats_stride;
  std::string s = j.dump();
  uint64_t h = fnv1a(s.data(), s.size());
  for (const auto& c : clips) {
    int64_t size, mtime;
    fileStamp(c.path, size, mtime);
    std::string k = c.path + "|" + std::to_string(size) + "|" + std::to_string(mtime) + "|" + splitName(c.split);
    h = fnv1a(k.data(), k.size(), h);
  }
  return h;
}

FeatureStats computeStats(const std::vector<CacheEntry>& entries, int window, int stride, int threads, bool progress) {
  FeatureStats st;
  if (entries.empty()) return st;
  const int J = entries[0].frames.bones - 1, C = kJointChannels;
  const size_t n = size_t(J) * C;
  struct Acc {
    std::vector<double> xs, xq, ys, yq, rs, rq;
    long long windows = 0, frames = 0;
  };
  std::vector<Acc> acc(entries.size());
  long long total = 0;
  for (const auto& e : entries)
    if (e.clip.split == Split::Train) total += (long long)windowStarts(e.frames.frames, window, stride).size();
  ProgressBar bar("statistics", total, progress);
  parallelFor(int(entries.size()), threadCount(threads), [&](int i) {
    const CacheEntry& e = entries[i];
    if (e.clip.split != Split::Train) return;
    Acc& a = acc[i];
    a.xs.assign(n, 0); a.xq.assign(n, 0); a.ys.assign(n, 0); a.yq.assign(n, 0);
    a.rs.assign(kRootChannels, 0); a.rq.assign(kRootChannels, 0);
    WindowFeatures w;
    for (int s : windowStarts(e.frames.frames, window, stride)) {
      computeWindow(e.frames, s + window - 1, window, w);
      for (int t = 0; t < window; ++t) {
        const float* x = w.X.data() + size_t(t) * n;
        const float* y = w.Y.data() + size_t(t) * n;
        for (size_t k = 0; k < n; ++k) {
          a.xs[k] += x[k]; a.xq[k] += double(x[k]) * x[k];
          a.ys[k] += y[k]; a.yq[k] += double(y[k]) * y[k];
        }
        for (int k = 0; k < kRootChannels; ++k) {
          const double r = w.root[size_t(t) * kRootChannels + k];
          a.rs[k] += r; a.rq[k] += r * r;
        }
      }
      a.frames += window;
      ++a.windows;
      bar.add();
    }
  });
  bar.finish();
  // Merge in entry order (deterministic whatever the thread count).
  std::vector<double> xs(n, 0), xq(n, 0), ys(n, 0), yq(n, 0), rs(kRootChannels, 0), rq(kRootChannels, 0);
  long long frames = 0;
  for (const auto& a : acc) {
    if (a.windows == 0) continue;
    for (size_t k = 0; k < n; ++k) { xs[k] += a.xs[k]; xq[k] += a.xq[k]; ys[k] += a.ys[k]; yq[k] += a.yq[k]; }
    for (int k = 0; k < kRootChannels; ++k) { rs[k] += a.rs[k]; rq[k] += a.rq[k]; }
    frames += a.frames;
    st.windows += a.windows;
  }
  if (frames == 0) fail("dataset: no training windows (clips shorter than the window, or no training clips)");
  auto finish = [&](const std::vector<double>& s, const std::vector<double>& q, std::vector<float>& mean, std::vector<float>& sd) {
    mean.resize(s.size());
    sd.resize(s.size());
    for (size_t k = 0; k < s.size(); ++k) {
      const double m = s[k] / double(frames);
      const double v = std::max(0.0, q[k] / double(frames) - m * m);
      mean[k] = float(m);
      sd[k] = float(std::sqrt(v) + 1e-6);
    }
  };
  finish(xs, xq, st.x_mean, st.x_std);
  finish(ys, yq, st.y_mean, st.y_std);
  finish(rs, rq, st.root_mean, st.root_std);
  return st;
}

DatasetCache buildDatasetCache(const DatasetBuildOptions& opt) {
  if (opt.sources.empty()) fail("dataset build: no data given (use --data PATH, e.g. ../shared/datasets/bandai-namco-2.tar.xz)");
  if (opt.features.window < 4 || opt.features.window > 10000) fail("dataset build: window must be between 4 and 10000 frames");
  if (!(opt.features.fps > 0) || opt.features.fps > 1000) fail("dataset build: fps must be between 0 and 1000");
  DatasetIndex index;
  for (const auto& s : opt.sources) index.add(indexDataset(s, opt.dataset));
  DatasetCache cache;
  cache.features = opt.features;
  cache.mirror = opt.mirror;
  cache.stats_stride = opt.stats_stride;
  cache.fingerprint = datasetFingerprint(opt, index.clips);
  // Characters that select at least one clip.
  for (const auto& c : loadCharacters(opt.characters))
    for (const auto& clip : index.clips)
      if (c.selects(clip)) {
        cache.characters.push_back(c);
        break;
      }
  // Profile: given, or detected on the first clip (every clip must then fit it).
  SkeletonProfile profile;
  if (!opt.profile.empty()) {
    profile = findProfile(opt.profile);
  } else {
    BvhClip first = readBvh(index.clips.front().path);
    SkeletonMap m;
    std::vector<ProfileMatch> all;
    if (detectProfile(first.motion.skeleton, &m, &all) < 0) {
      std::string why;
      for (size_t i = 0; i < all.size(); ++i) why += "\n  " + builtinProfiles()[i].name + ": " + all[i].describe();
      fail(index.clips.front().path + ": no built-in skeleton profile fits (give one with --profile FILE):" + why);
    }
    profile = m.profile;
  }
  // Every clip is read and put on the network joints once: the first few (the mirror sample) before
  // the others, and kept for their conversion.
  auto load = [&](size_t i) {
    NetworkClip c;
    try {
      c.motion = loadNetworkMotion(index.clips[i].path, profile, opt.features.fps, c.map);
    } catch (const Error& e) {
      if (!opt.profile.empty() || std::string(e.what()).find("does not fit profile") == std::string::npos) throw;
      fail(std::string(e.what()) + "\n(profile '" + profile.name + "' was detected on " + index.clips.front().path +
           "; a cache holds one skeleton: build one cache per skeleton, or pass --profile)");
    }
    return c;
  };
  const size_t sampled = std::min<size_t>(index.clips.size(), opt.mirror ? 16 : 1);
  std::vector<NetworkClip> sample(sampled);
  parallelFor(int(sampled), threadCount(opt.threads), [&](int i) { sample[i] = load(size_t(i)); });
  cache.map = sample.front().map;
  // Mirror frames from the first clips (left and right move alike over many clips).
  if (opt.mirror) {
    std::vector<const Motion*> ptrs;
    for (const auto& c : sample) ptrs.push_back(&c.motion);
    cache.mirror_frames = detectMirrorFrames(cache.map, ptrs);
  }
  std::vector<std::vector<CacheEntry>> per_clip(index.clips.size());
  ProgressBar bar("clips", (long long)index.clips.size(), opt.progress);
  parallelFor(int(index.clips.size()), threadCount(opt.threads), [&](int i) {
    std::vector<const Character*> chars;
    for (const auto& c : cache.characters)
      if (c.selects(index.clips[i])) chars.push_back(&c);
    if (size_t(i) < sampled) {
      per_clip[i] = convertClip(index.clips[i], sample[i], chars, opt, cache.mirror_frames);
      sample[i] = NetworkClip();
    } else {
      per_clip[i] = convertClip(index.clips[i], load(size_t(i)), chars, opt, cache.mirror_frames);
    }
    bar.add();
  });
  bar.finish();
  for (auto& v : per_clip)
    for (auto& e : v) cache.entries.push_back(std::move(e));
  cache.stats = computeStats(cache.entries, opt.features.window, opt.stats_stride, opt.threads, opt.progress);
  return cache;
}

void writeDatasetCache(const std::string& path, const DatasetCache& c) {
  std::string payload;
  json clips = json::array();
  for (const auto& e : c.entries) {
    const ClipFrames& f = e.frames;
    const size_t start = payload.size();
    for (int b = 0; b < f.bones; ++b) {
      bool constant = true;
      for (int t = 1; t < f.frames && constant; ++t) {
        const Vec3f d = f.pos[f.at(t, b)] - f.pos[f.at(0, b)];
        constant = std::abs(d.x) + std::abs(d.y) + std::abs(d.z) == 0.0f;
      }
      payload.push_back(char(constant));
      if (constant) appendPod(payload, f.pos[f.at(0, b)]);
      else
        for (int t = 0; t < f.frames; ++t) appendPod(payload, f.pos[f.at(t, b)]);
    }
    appendBytes(payload, f.rot.data(), f.rot.size() * sizeof(Quatf));
    appendBytes(payload, f.contacts.data(), f.contacts.size());
    clips.push_back({{"name", e.clip.name},          {"path", e.clip.path},       {"dataset", e.clip.dataset},
                     {"content", e.clip.content},    {"style", e.clip.style},     {"take", e.clip.take},
                     {"split", splitName(e.clip.split)}, {"character", e.character}, {"mirrored", e.mirrored},
                     {"source_size", e.source_size}, {"source_mtime", e.source_mtime}, {"frames", f.frames},
                     {"offset", start},              {"bytes", payload.size() - start}});
  }
  auto appendFloats = [&](const std::vector<float>& v) { appendBytes(payload, v.data(), v.size() * sizeof(float)); };
  const size_t stats_offset = payload.size();
  for (const auto* v : {&c.stats.x_mean, &c.stats.x_std, &c.stats.y_mean, &c.stats.y_std, &c.stats.root_mean, &c.stats.root_std}) appendFloats(*v);
  json h;
  h["format"] = "mocha-dataset-cache";
  h["fingerprint"] = std::to_string(c.fingerprint);
  h["profile"] = json::parse(c.map.profile.toJson());
  h["skeleton"] = json::parse(c.map.skeleton.toJson());
  h["features"] = json::parse(c.features.toJson());
  h["mirror"] = c.mirror;
  h["mirror_frames"] = json::array();
  for (const auto& A : c.mirror_frames.A) h["mirror_frames"].push_back({A.m[0][0], A.m[0][1], A.m[0][2], A.m[1][0], A.m[1][1], A.m[1][2], A.m[2][0], A.m[2][1], A.m[2][2]});
  h["stats_stride"] = c.stats_stride;
  h["characters"] = json::array();
  for (const auto& ch : c.characters) h["characters"].push_back(json::parse(ch.toJson()));
  h["clips"] = clips;
  h["bones"] = c.map.joints() + 1;
  h["stats"] = {{"offset", stats_offset}, {"windows", c.stats.windows}, {"joints", c.map.joints()}};
  h["payload_bytes"] = payload.size();
  writeContainer(path, kMagic, kDatasetCacheVersion, h.dump(), payload);
}

DatasetCache readDatasetCache(const std::string& path, const CacheReadOptions& options) {
  return parseDatasetCache(readFile(path), path, options);
}

DatasetCache parseDatasetCache(const std::string& data, const std::string& path, const CacheReadOptions& options) {
  if (data.size() < 12 || std::memcmp(data.data(), kMagic, 8) != 0)
    fail(path + ": not a mocha dataset cache (build one with 'mocha dataset build')");
  const uint32_t version = containerVersion(data, path, kMagic, "dataset cache");
  if (version < 1 || version > kDatasetCacheVersion)
    fail(path + ": dataset cache format version " + std::to_string(version) + ", but this mocha reads versions 1 to " +
         std::to_string(kDatasetCacheVersion) + ": rebuild it with 'mocha dataset build'");
  // Version 1 framed the same header and payload without the payload's length, after a u32 of
  // padding; it is still read.
  const ContainerView v = version == 1 ? viewLegacyContainer(data, path, kMagic, 16, "dataset cache")
                                       : viewContainer(data, path, kMagic, 2, kDatasetCacheVersion, "dataset cache");
  const std::string header(v.header);
  DatasetCache c;
  try {
    json h = json::parse(header);
    if (h.at("format") != "mocha-dataset-cache") fail(path + ": not a mocha dataset cache");
    const json& jp = h.at("payload_bytes");
    if (!jp.is_number_unsigned()) fail(path + ": corrupt header (payload_bytes)");
    const uint64_t payload_bytes = jp;
    if (payload_bytes != v.body.size()) fail(path + ": truncated or corrupt (payload size disagrees with the file size)");
    {
      // Written as decimal digits (a JSON number would lose the top bits of a 64-bit value).
      const std::string f = h.at("fingerprint").get<std::string>();
      const bool digits = !f.empty() && f.size() <= 20 && f.find_first_not_of("0123456789") == std::string::npos;
      errno = 0;
      c.fingerprint = digits ? std::strtoull(f.c_str(), nullptr, 10) : 0;
      if (!digits || errno == ERANGE) fail(path + ": corrupt header (fingerprint '" + f.substr(0, 40) + "' is not a 64-bit decimal number)");
    }
    SkeletonProfile profile = SkeletonProfile::fromJson(h.at("profile").dump(), path + " (profile)");
    Skeleton sk = Skeleton::fromJson(h.at("skeleton").dump(), path + " (skeleton)");  // validated
    c.map = mapSkeleton(profile, sk, path);
    c.map.skeleton = sk;
    c.features = FeatureOptions::fromJson(h.at("features").dump(), path + " (features)");
    c.mirror = h.at("mirror");
    for (const auto& a : h.at("mirror_frames")) {
      Mat3 A;
      for (int k = 0; k < 9; ++k) A.m[k / 3][k % 3] = a.at(k);
      c.mirror_frames.A.push_back(A);
    }
    c.stats_stride = h.at("stats_stride");
    for (const auto& ch : h.at("characters")) c.characters.push_back(Character::fromJson(ch.dump(), path + " (character)"));
    const int bones = h.at("bones");
    if (bones != c.map.joints() + 1) fail(path + ": corrupt (bone count disagrees with the skeleton)");
    const char* payload = v.body.data();
    for (const auto& cj : h.at("clips")) {
      CacheEntry e;
      e.clip.name = cj.at("name");
      e.clip.path = cj.at("path");
      e.clip.dataset = cj.at("dataset");
      e.clip.content = cj.at("content");
      e.clip.style = cj.at("style");
      e.clip.take = cj.at("take");
      e.clip.split = cj.at("split") == "test" ? Split::Test : Split::Train;
      e.character = cj.at("character");
      e.mirrored = cj.at("mirrored");
      e.source_size = cj.at("source_size");
      e.source_mtime = cj.at("source_mtime");
      const int frames = cj.at("frames");
      const json &jo = cj.at("offset"), &jb = cj.at("bytes");
      if (!jo.is_number_unsigned() || !jb.is_number_unsigned()) fail(path + ": corrupt (clip '" + e.clip.name + "' has no offset or size)");
      const uint64_t off = jo, bytes = jb;
      if (frames < 1 || off > payload_bytes || bytes > payload_bytes - off) fail(path + ": corrupt (clip '" + e.clip.name + "' lies outside the data)");
      // Its rotations and contacts alone take this much: checked before anything is allocated.
      if (uint64_t(frames) * uint64_t(bones) * sizeof(Quatf) + uint64_t(frames) * 2 > bytes)
        fail(path + ": corrupt (clip '" + e.clip.name + "' is shorter than its " + std::to_string(frames) + " frames)");
      ClipFrames& f = e.frames;
      f.frames = frames;
      f.bones = bones;
      f.fps = c.features.fps;
      f.parents.assign(size_t(bones), -1);
      for (int b = 1; b < bones; ++b) f.parents[b] = c.map.skeleton.parents[b - 1] + 1;
      f.pos.resize(size_t(frames) * bones);
      f.rot.resize(size_t(frames) * bones);
      f.contacts.resize(size_t(frames) * 2);
      Reader cr(std::string_view(payload + off, bytes), path);
      for (int b = 0; b < bones; ++b) {
        const bool constant = cr.pod<char>();
        if (constant) {
          const Vec3f p = cr.pod<Vec3f>();
          for (int t = 0; t < frames; ++t) f.pos[f.at(t, b)] = p;
        } else {
          for (int t = 0; t < frames; ++t) f.pos[f.at(t, b)] = cr.pod<Vec3f>();
        }
      }
      cr.read(f.rot.data(), f.rot.size() * sizeof(Quatf));
      cr.read(f.contacts.data(), f.contacts.size());
      if (cr.pos() != bytes) fail(path + ": corrupt (clip '" + e.clip.name + "' has extra bytes)");
      c.entries.push_back(std::move(e));
    }
    const json& js = h.at("stats").at("offset");
    if (!js.is_number_unsigned()) fail(path + ": corrupt header (stats offset)");
    const uint64_t stats_offset = js;
    const int J = c.map.joints();
    const size_t need = (size_t(4) * J * kJointChannels + 2 * kRootChannels) * sizeof(float);
    if (stats_offset > payload_bytes || payload_bytes - stats_offset != need) fail(path + ": corrupt (statistics block has the wrong size)");
    const char* s = payload + stats_offset;  // not aligned for float: copied, not cast
    auto take = [&](std::vector<float>& v, size_t n) {
      v.resize(n);
      std::memcpy(v.data(), s, n * sizeof(float));
      s += n * sizeof(float);
    };
    take(c.stats.x_mean, size_t(J) * kJointChannels);
    take(c.stats.x_std, size_t(J) * kJointChannels);
    take(c.stats.y_mean, size_t(J) * kJointChannels);
    take(c.stats.y_std, size_t(J) * kJointChannels);
    take(c.stats.root_mean, kRootChannels);
    take(c.stats.root_std, kRootChannels);
    c.stats.windows = h.at("stats").at("windows");
  } catch (const json::exception& e) {
    fail(path + ": corrupt header (" + e.what() + ")");
  }
  if (!options.allow_stale) {
    const int stale = staleSources(c);
    if (stale > 0)
      fail(path + ": stale: " + std::to_string(stale) + " source file(s) changed or vanished since it was built; rebuild it with 'mocha dataset build'");
  }
  if (options.velocities) parallelFor(int(c.entries.size()), threadCount(0), [&](int i) { computeClipVelocities(c.entries[i].frames); });
  return c;
}

int staleSources(const DatasetCache& c) {
  int stale = 0;
  std::string last;
  for (const auto& e : c.entries) {
    if (e.clip.path == last) continue;
    last = e.clip.path;
    int64_t size, mtime;
    fileStamp(e.clip.path, size, mtime);
    stale += (size != e.source_size || mtime != e.source_mtime);
  }
  return stale;
}

Motion motionFromClipFrames(const ClipFrames& c, const Skeleton& sk) {
  Motion m;
  m.skeleton = sk;
  m.frame_time = 1.0 / c.fps;
  m.resize(c.frames);
  for (int f = 0; f < c.frames; ++f) {
    const Quat rr = Quat(c.rot[c.at(f, 0)]);
    const Vec3 rp = Vec3(c.pos[c.at(f, 0)]);
    m.position(f, 0) = rr.rotate(Vec3(c.pos[c.at(f, 1)])) + rp;
    m.rotation(f, 0) = normalize(rr * Quat(c.rot[c.at(f, 1)]));
    for (int j = 1; j < sk.size(); ++j) {
      m.position(f, j) = Vec3(c.pos[c.at(f, j + 1)]);
      m.rotation(f, j) = Quat(c.rot[c.at(f, j + 1)]);
    }
  }
  return m;
}

double trainingFloor(const DatasetCache& cache) {
  const int lt = cache.map.left_toe, rt = cache.map.right_toe;
  if (lt < 0 || rt < 0) fail("dataset cache: its skeleton profile '" + cache.map.profile.name + "' names no toes, so it has no floor");
  std::set<std::string> proportioned, seen;
  for (const Character& c : cache.characters)
    if (c.hasProportions()) proportioned.insert(c.name);
  std::vector<double> floors;
  for (const CacheEntry& en : cache.entries) {
    if (en.mirrored || en.clip.split != Split::Train || proportioned.count(en.character) || en.frames.frames < 1) continue;
    if (!seen.insert(en.clip.path).second) continue;
    floors.push_back(floorHeight(motionFromClipFrames(en.frames, cache.map.skeleton), lt, rt));
  }
  if (floors.empty()) fail("dataset cache: its training split has no clip to measure the floor on");
  std::nth_element(floors.begin(), floors.begin() + long(floors.size() / 2), floors.end());
  return floors[floors.size() / 2];
}

}  // namespace mocha
