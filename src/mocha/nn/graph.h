// Graphs for the spatio-temporal graph convolutions, built from a skeleton profile (reference
// spec 5.1), as plain arrays (no libtorch here).
//
// - Joint graph: self-loops plus child-parent edges; hop distance capped at max_hop; A_tot[v][w]
//   = 1 when hop(v, w) <= max_hop; normalised AD = A_tot D^-1 with D_ww the column sum; the
//   'distance' partition gives max_hop + 1 slices A[k][v][w] = AD[v][w] where hop(v, w) = k.
// - Body graph: one node per body part (network part order), parts adjacent when a joint of one
//   has its parent in the other (a star around the spine for humans), same construction.
// - Pooling: P[j][p] = 1 / |part p| for the joints of part p (joint -> part mean);
//   unpooling U[p][j] = 1 (part -> its joints, copied).
#pragma once

#include <vector>

#include "mocha/core/profile.h"

namespace mocha::nn {

struct GraphSlices {
  int slices = 0, nodes = 0;
  std::vector<float> A;  // [slices][nodes][nodes], row-major
  float at(int k, int v, int w) const { return A[(size_t(k) * nodes + v) * nodes + w]; }
};

// Edges given as parent indices (-1 = none).
GraphSlices distanceGraph(const std::vector<int>& parents, int max_hop);
// Parent index of every body part in the part tree (-1 for the part holding the root).
std::vector<int> bodyPartParents(const SkeletonMap& map);
GraphSlices jointGraph(const SkeletonMap& map, int max_hop = 2);
GraphSlices bodyGraph(const SkeletonMap& map, int max_hop = 1);
std::vector<float> poolMatrix(const SkeletonMap& map);    // [joints][parts]
std::vector<float> unpoolMatrix(const SkeletonMap& map);  // [parts][joints]

}  // namespace mocha::nn
