// Exact t-SNE (van der Maaten and Hinton 2008) for the context-space plot (paper Figure 8 b), and
// the scatter plot it is drawn as. O(n^2) per iteration: meant for a few thousand points.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace mocha::eval {

struct TsneOptions {
  double perplexity = 30;         // effective neighbours per point (lowered to (n - 1) / 3 for small sets)
  int iterations = 750;           // gradient steps in all
  int exaggeration_iterations = 250;
  double exaggeration = 12;       // P is multiplied by this for the first exaggeration_iterations
  double learning_rate = 0;       // 0: max(n / exaggeration / 4, 50), as scikit-learn's "auto"
  int pca_dims = 50;              // inputs are first projected on their leading principal axes
  uint64_t seed = 1;              // tie-breaking jitter of the (PCA) initialisation
};

// points: n rows of `dims` values, row-major. Returns n rows of 2 values. Deterministic for a
// given input and seed. Needs n >= 4.
std::vector<double> tsne(const std::vector<float>& points, int dims, const TsneOptions& options = {});

struct ScatterHighlight {
  int index = 0;      // point index
  std::string label;  // e.g. "source"
};

// An SVG scatter of 2-D points (as tsne returns them), coloured by group, with a legend and the
// highlighted points drawn large and labelled. Written atomically.
void writeScatterSvg(const std::string& path, const std::vector<double>& xy, const std::vector<int>& group,
                     const std::vector<std::string>& group_names, const std::vector<ScatterHighlight>& highlights,
                     const std::string& title);

}  // namespace mocha::eval
