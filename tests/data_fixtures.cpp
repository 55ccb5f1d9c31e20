#include "data_fixtures.h"

#include <cstdio>
#include <filesystem>
#include <fstream>

#include "mocha/format/bvh.h"
#include "test_util.h"

namespace mocha::test {

std::string makeBandaiLikeDataset(const std::string& name, const std::vector<std::string>& contents,
                                  const std::vector<std::string>& styles, int takes, int frames) {
  const std::string root = tempDir("ds") + "/" + name;
  std::filesystem::create_directories(root + "/cfg");
  std::filesystem::create_directories(root + "/data");
  {
    std::ofstream c(root + "/cfg/content_label.txt"), s(root + "/cfg/style_label.txt");
    for (const auto& x : contents) c << "dataset-9_" << x << "\n";
    for (const auto& x : styles) s << "dataset-9_" << x << "\n";
  }
  unsigned seed = 1;
  for (size_t ci = 0; ci < contents.size(); ++ci)
    for (size_t si = 0; si < styles.size(); ++si)
      for (int t = 1; t <= takes; ++t) {
        char take[16];
        std::snprintf(take, sizeof take, "%03d", t % 1000);
        const std::string stem = root + "/data/" + name + "_" + contents[ci] + "_" + styles[si] + "_" + take;
        Motion m = syntheticMotion(mochaSkeleton(), frames, 30, seed++);
        writeBvh(stem + ".bvh", m, nullptr, {});
        std::ofstream(stem + ".json") << "{\"content\": " << ci << ", \"style\": " << si << "}";
      }
  return root;
}


}  // namespace mocha::test
