// Motion datasets on disk: indexing, labels and the train/test split.
//
// Supported sources (detected from the path):
// - Bandai Namco Research Motion dataset 1 or 2: a folder with data/*.bvh, data/*.json
//   ({"content": i, "style": j}) and cfg/content_label.txt, cfg/style_label.txt; or dataset 2's
//   `.tar.xz`, unpacked once (by `tar`) into the cache folder.
// - The Xia et al. 2015 subset: *.bvh named <style>_<content>_<take>.bvh.
// - Any other folder of BVH files: every file is its own take, style and content "unknown".
#pragma once

#include <map>
#include <string>
#include <vector>

namespace mocha {

enum class Split { Train = 0, Test = 1 };
const char* splitName(Split s);

struct ClipInfo {
  std::string path;     // the BVH file
  std::string name;     // file stem
  std::string dataset;  // "bandai-namco-1", "bandai-namco-2", "xia", or the folder name
  std::string content;  // action label, e.g. "walk"
  std::string style;    // style label, e.g. "elderly"
  int take = 0;
  Split split = Split::Train;
};

struct DatasetIndex {
  std::vector<ClipInfo> clips;  // sorted by path
  std::vector<std::string> sources;  // the folders indexed
  void add(const DatasetIndex& other);
  std::map<std::string, int> countBy(const std::string& field) const;  // "content", "style", "dataset", "split"
};

struct DatasetOptions {
  // Where dataset 2's archive is unpacked; "" = $MOCHA_CACHE_DIR, else $XDG_CACHE_HOME/mocha,
  // else ~/.cache/mocha.
  std::string cache_dir;
  bool quiet = false;
};

std::string defaultCacheDir();

// Indexes a dataset folder or archive. Throws mocha::Error naming the path and the problem.
DatasetIndex indexDataset(const std::string& path, const DatasetOptions& options = {});

// The deterministic 90/10 split by take: within each (dataset, content, style) group the takes
// are sorted and every tenth is held out, starting at an offset taken from a hash of the group,
// so that groups with a single take are held out one time in ten.
void assignSplit(std::vector<ClipInfo>& clips);

// Resolves a dataset name ("bandai-namco-1", "bandai-namco-2", "xia-subset") to a path under
// ../shared/datasets (or $MOCHA_DATASETS); returns the input unchanged when it is a path.
std::string resolveDatasetPath(const std::string& name_or_path);

}  // namespace mocha
