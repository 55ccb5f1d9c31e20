#include "mocha/nn/graph.h"

#include <algorithm>

#include "mocha/core/error.h"

namespace mocha::nn {

GraphSlices distanceGraph(const std::vector<int>& parents, int max_hop) {
  const int n = int(parents.size());
  const int inf = 1 << 20;
  std::vector<int> hop(size_t(n) * n, inf);
  for (int v = 0; v < n; ++v) hop[size_t(v) * n + v] = 0;
  for (int v = 0; v < n; ++v)
    if (parents[v] >= 0) hop[size_t(v) * n + parents[v]] = hop[size_t(parents[v]) * n + v] = 1;
  // Floyd-Warshall (graphs are tiny).
  for (int k = 0; k < n; ++k)
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < n; ++j)
        hop[size_t(i) * n + j] = std::min(hop[size_t(i) * n + j], hop[size_t(i) * n + k] + hop[size_t(k) * n + j]);
  std::vector<double> deg(size_t(n), 0.0);
  for (int v = 0; v < n; ++v)
    for (int w = 0; w < n; ++w) deg[w] += hop[size_t(v) * n + w] <= max_hop;
  GraphSlices g;
  g.slices = max_hop + 1;
  g.nodes = n;
  g.A.assign(size_t(g.slices) * n * n, 0.f);
  for (int v = 0; v < n; ++v)
    for (int w = 0; w < n; ++w) {
      const int h = hop[size_t(v) * n + w];
      if (h <= max_hop) g.A[(size_t(h) * n + v) * n + w] = float(1.0 / deg[w]);
    }
  return g;
}

std::vector<int> bodyPartParents(const SkeletonMap& map) {
  std::vector<int> pp(kBodyParts, -2);
  const Skeleton& sk = map.skeleton;
  for (int j = 0; j < sk.size(); ++j) {
    const int p = sk.parents[j];
    const int pj = map.part_of[j];
    if (p < 0) {
      pp[pj] = -1;
    } else if (map.part_of[p] != pj) {
      if (pp[pj] != -2 && pp[pj] != map.part_of[p])
        fail("skeleton profile '" + map.profile.name + "': body part '" + bodyPartName(map.profile.parts[pj].part) +
             "' hangs from two different parts");
      pp[pj] = map.part_of[p];
    }
  }
  for (int p = 0; p < kBodyParts; ++p)
    if (pp[p] == -2) pp[p] = -1;  // a part reached only through itself (cannot happen for trees)
  return pp;
}

GraphSlices jointGraph(const SkeletonMap& map, int max_hop) { return distanceGraph(map.skeleton.parents, max_hop); }
GraphSlices bodyGraph(const SkeletonMap& map, int max_hop) { return distanceGraph(bodyPartParents(map), max_hop); }

std::vector<float> poolMatrix(const SkeletonMap& map) {
  const int J = map.joints();
  std::vector<int> count(kBodyParts, 0);
  for (int j = 0; j < J; ++j) ++count[map.part_of[j]];
  std::vector<float> P(size_t(J) * kBodyParts, 0.f);
  for (int j = 0; j < J; ++j) P[size_t(j) * kBodyParts + map.part_of[j]] = 1.f / float(count[map.part_of[j]]);
  return P;
}

std::vector<float> unpoolMatrix(const SkeletonMap& map) {
  const int J = map.joints();
  std::vector<float> U(size_t(kBodyParts) * J, 0.f);
  for (int j = 0; j < J; ++j) U[size_t(map.part_of[j]) * J + j] = 1.f;
  return U;
}

}  // namespace mocha::nn
