#include "mocha/data/dataset.h"

#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "mocha/core/error.h"
#include "mocha/core/file.h"

extern char** environ;

namespace fs = std::filesystem;

namespace mocha {

const char* splitName(Split s) { return s == Split::Train ? "train" : "test"; }

void DatasetIndex::add(const DatasetIndex& other) {
  clips.insert(clips.end(), other.clips.begin(), other.clips.end());
  sources.insert(sources.end(), other.sources.begin(), other.sources.end());
  std::sort(clips.begin(), clips.end(), [](const ClipInfo& a, const ClipInfo& b) { return a.path < b.path; });
}

std::map<std::string, int> DatasetIndex::countBy(const std::string& field) const {
  std::map<std::string, int> m;
  for (const auto& c : clips) {
    if (field == "content") ++m[c.content];
    else if (field == "style") ++m[c.style];
    else if (field == "dataset") ++m[c.dataset];
    else if (field == "split") ++m[splitName(c.split)];
  }
  return m;
}

std::string defaultCacheDir() {
  if (const char* d = std::getenv("MOCHA_CACHE_DIR"); d && *d) return d;
  if (const char* d = std::getenv("XDG_CACHE_HOME"); d && *d) return std::string(d) + "/mocha";
  if (const char* h = std::getenv("HOME"); h && *h) return std::string(h) + "/.cache/mocha";
  return ".cache/mocha";
}

namespace {

std::vector<std::string> readLabels(const fs::path& file) {
  std::istringstream in(readFile(file.string(), 1 << 20));
  std::vector<std::string> v;
  std::string line;
  while (std::getline(in, line)) {
    while (!line.empty() && (line.back() == '\r' || line.back() == ' ' || line.back() == '\t')) line.pop_back();
    if (line.empty()) continue;
    // "dataset-1_walk" -> "walk"
    if (line.rfind("dataset-", 0) == 0) {
      size_t u = line.find('_');
      if (u != std::string::npos) line = line.substr(u + 1);
    }
    v.push_back(line);
  }
  if (v.empty()) fail(file.string() + ": no labels");
  return v;
}

int takeFromStem(const std::string& stem) {
  size_t u = stem.find_last_of('_');
  if (u == std::string::npos) return 0;
  const std::string t = stem.substr(u + 1);
  if (t.empty() || t.find_first_not_of("0123456789") != std::string::npos || t.size() > 9) return 0;
  return std::stoi(t);
}

std::vector<fs::path> bvhFiles(const fs::path& dir) {
  std::vector<fs::path> v;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (!e.is_regular_file()) continue;
    std::string ext = e.path().extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), ::tolower);
    if (ext == ".bvh") v.push_back(e.path());
  }
  std::sort(v.begin(), v.end());
  return v;
}

ClipInfo clipFromFile(const fs::path& bvh, const std::string& dataset) {
  ClipInfo c;
  c.path = bvh.string();
  c.name = bvh.stem().string();
  c.dataset = dataset;
  c.take = takeFromStem(c.name);
  return c;
}

DatasetIndex indexBandai(const fs::path& root) {
  const auto contents = readLabels(root / "cfg" / "content_label.txt");
  const auto styles = readLabels(root / "cfg" / "style_label.txt");
  DatasetIndex idx;
  idx.sources.push_back(root.string());
  const std::string dataset = root.filename().string();
  for (const auto& bvh : bvhFiles(root / "data")) {
    ClipInfo c = clipFromFile(bvh, dataset);
    fs::path js = bvh;
    js.replace_extension(".json");
    if (pathKind(js.string()) == PathKind::Missing) fail(js.string() + ": label file missing for " + bvh.filename().string());
    const std::string text = readFile(js.string(), 1 << 20);
    nlohmann::json j;
    try {
      j = nlohmann::json::parse(text);
    } catch (const std::exception& e) {
      fail(js.string() + ": not valid JSON (" + e.what() + ")");
    }
    if (!j.is_object() || !j.contains("content") || !j.contains("style") || !j["content"].is_number_integer() || !j["style"].is_number_integer())
      fail(js.string() + ": expected {\"content\": <int>, \"style\": <int>}");
    const int ci = j["content"], si = j["style"];
    if (ci < 0 || ci >= int(contents.size())) fail(js.string() + ": content " + std::to_string(ci) + " is not in cfg/content_label.txt");
    if (si < 0 || si >= int(styles.size())) fail(js.string() + ": style " + std::to_string(si) + " is not in cfg/style_label.txt");
    c.content = contents[ci];
    c.style = styles[si];
    idx.clips.push_back(std::move(c));
  }
  if (idx.clips.empty()) fail(root.string() + ": no BVH files under data/");
  return idx;
}

DatasetIndex indexXia(const fs::path& root) {
  static const std::map<std::string, std::string> contents = {{"01", "walk"}, {"13", "run"}, {"16", "jump"}, {"18", "punch"}};
  DatasetIndex idx;
  idx.sources.push_back(root.string());
  for (const auto& bvh : bvhFiles(root)) {
    ClipInfo c = clipFromFile(bvh, "xia");
    size_t a = c.name.find('_'), b = c.name.rfind('_');
    if (a == std::string::npos || b == a) fail(c.path + ": Xia file names must be <style>_<content>_<take>.bvh");
    c.style = c.name.substr(0, a);
    std::string code = c.name.substr(a + 1, b - a - 1);
    auto it = contents.find(code);
    c.content = it != contents.end() ? it->second : code;
    idx.clips.push_back(std::move(c));
  }
  if (idx.clips.empty()) fail(root.string() + ": no BVH files");
  return idx;
}

DatasetIndex indexPlain(const fs::path& root) {
  DatasetIndex idx;
  idx.sources.push_back(root.string());
  for (const auto& bvh : bvhFiles(root)) {
    ClipInfo c = clipFromFile(bvh, root.filename().string());
    c.content = "unknown";
    c.style = "unknown";
    idx.clips.push_back(std::move(c));
  }
  if (idx.clips.empty()) fail(root.string() + ": no BVH files found");
  return idx;
}

void runTar(const std::string& archive, const std::string& dest) {
  std::vector<std::string> args = {"tar", "-xJf", archive, "-C", dest};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  pid_t pid;
  if (posix_spawnp(&pid, "tar", nullptr, nullptr, argv.data(), environ) != 0)
    fail(archive + ": cannot run 'tar' to unpack it (install tar and xz-utils)");
  int status = 0;
  if (waitpid(pid, &status, 0) < 0 || !WIFEXITED(status) || WEXITSTATUS(status) != 0)
    fail(archive + ": 'tar -xJf' failed (corrupt archive, or xz-utils missing?)");
}

// Unpacks a .tar.xz once into the cache; returns the unpacked top folder.
fs::path unpackArchive(const fs::path& archive, const DatasetOptions& opt) {
  std::string stem = archive.filename().string();
  for (const char* ext : {".tar.xz", ".txz"})
    if (stem.size() > std::strlen(ext) && stem.compare(stem.size() - std::strlen(ext), std::string::npos, ext) == 0)
      stem = stem.substr(0, stem.size() - std::strlen(ext));
  const fs::path cache = opt.cache_dir.empty() ? fs::path(defaultCacheDir()) : fs::path(opt.cache_dir);
  std::error_code ec;
  const auto size = fs::file_size(archive, ec);
  const fs::path dest = cache / "unpacked" / (stem + "-" + std::to_string(size));
  const fs::path done = dest / ".mocha-unpacked";
  if (fs::exists(done, ec)) return dest / stem;
  fs::create_directories(cache / "unpacked", ec);
  if (ec) fail(cache.string() + ": cannot create cache folder (" + ec.message() + ")");
  const fs::path tmp = cache / "unpacked" / (stem + ".tmp." + std::to_string(::getpid()));
  fs::remove_all(tmp, ec);
  fs::create_directories(tmp, ec);
  if (!opt.quiet) std::fprintf(stderr, "unpacking %s into %s (once)...\n", archive.string().c_str(), dest.string().c_str());
  try {
    runTar(archive.string(), tmp.string());
  } catch (...) {
    fs::remove_all(tmp, ec);
    throw;
  }
  if (!fs::is_directory(tmp / stem)) {
    fs::remove_all(tmp, ec);
    fail(archive.string() + ": the archive does not contain a top folder named '" + stem + "'");
  }
  writeFileAtomic((tmp / ".mocha-unpacked").string(), archive.string() + "\n");
  fs::remove_all(dest, ec);
  fs::rename(tmp, dest, ec);
  if (ec) fail(dest.string() + ": cannot move unpacked data into place (" + ec.message() + ")");
  return dest / stem;
}

// FNV-1a followed by the splitmix64 finaliser, so that every bit (and h % 10) is well mixed.
uint64_t hashString(const std::string& s) {
  uint64_t z = fnv1a(s.data(), s.size());
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  return z ^ (z >> 31);
}

}  // namespace

void assignSplit(std::vector<ClipInfo>& clips) {
  std::map<std::string, std::vector<size_t>> groups;
  for (size_t i = 0; i < clips.size(); ++i) groups[clips[i].dataset + "|" + clips[i].content + "|" + clips[i].style].push_back(i);
  for (auto& [key, members] : groups) {
    std::sort(members.begin(), members.end(), [&](size_t a, size_t b) {
      return clips[a].take != clips[b].take ? clips[a].take < clips[b].take : clips[a].name < clips[b].name;
    });
    const size_t offset = hashString(key) % 10;
    for (size_t r = 0; r < members.size(); ++r) clips[members[r]].split = (r + offset) % 10 == 9 ? Split::Test : Split::Train;
  }
}

DatasetIndex indexDataset(const std::string& path_in, const DatasetOptions& opt) {
  const std::string resolved = resolveDatasetPath(path_in);
  std::error_code ec;
  if (!fs::exists(resolved, ec)) fail(path_in + ": no such file or folder");
  // Absolute paths, so that caches built here stay valid when used from another folder.
  fs::path path = fs::weakly_canonical(fs::absolute(resolved), ec);
  if (ec) path = fs::absolute(resolved);
  if (fs::is_regular_file(path, ec)) {
    const std::string n = path.filename().string();
    if (n.size() < 7 || (n.compare(n.size() - 7, 7, ".tar.xz") != 0 && n.compare(n.size() - 4, 4, ".txz") != 0))
      fail(path.string() + ": expected a dataset folder or a .tar.xz archive");
    path = unpackArchive(path, opt);
  } else if (!fs::is_directory(path, ec)) {
    fail(path_in + ": is " + std::string(pathKindName(pathKind(path.string()))) + "; expected a dataset folder or a .tar.xz archive");
  }
  DatasetIndex idx;
  if (fs::is_regular_file(path / "cfg" / "content_label.txt", ec) && fs::is_directory(path / "data", ec)) {
    idx = indexBandai(path);
  } else {
    bool xia = false;
    for (const auto& f : bvhFiles(path)) {
      const std::string s = f.stem().string();
      size_t a = s.find('_'), b = s.rfind('_');
      xia = a != std::string::npos && b != a && s.substr(a + 1, b - a - 1).find_first_not_of("0123456789") == std::string::npos;
      if (!xia) break;
    }
    idx = xia ? indexXia(path) : indexPlain(path);
  }
  assignSplit(idx.clips);
  return idx;
}

std::string resolveDatasetPath(const std::string& name) {
  std::error_code ec;
  if (fs::exists(name, ec)) return name;
  if (name.find('/') != std::string::npos) return name;
  std::vector<fs::path> roots;
  if (const char* d = std::getenv("MOCHA_DATASETS"); d && *d) roots.emplace_back(d);
  roots.emplace_back("../shared/datasets");
#ifdef MOCHA_SHARED_DIR
  roots.emplace_back(fs::path(MOCHA_SHARED_DIR) / "datasets");
#endif
  for (const auto& r : roots)
    for (const std::string& cand : {name, name + ".tar.xz"})
      if (fs::exists(r / cand, ec)) return (r / cand).string();
  return name;
}

}  // namespace mocha
