// Synthetic datasets on disk for the tests of the data library and the tools.
#pragma once

#include <string>
#include <vector>

namespace mocha::test {

// A folder laid out like a Bandai Namco dataset (cfg/ label files, data/*.bvh + *.json) with
// synthetic motion on the MOCHA 24-joint skeleton: one clip per content x style x take.
std::string makeBandaiLikeDataset(const std::string& name, const std::vector<std::string>& contents,
                                  const std::vector<std::string>& styles, int takes, int frames = 80);

}  // namespace mocha::test
