#include "mocha/nn/cost.h"

#include <algorithm>

#include "mocha/core/profile.h"

namespace mocha::nn {

int jointTokenTimes(int window, int patch, int joint_pad) { return window / patch - (window - 1 - joint_pad) / patch; }

namespace {
struct CostTerms {
  long long T, C, c0, P, Tp, N, Kj, Kb, ie, id;
  explicit CostTerms(const GeneratorOptions& o)
      : T(o.window), C(o.channels), c0(o.channels / o.temporal_patch), P(kBodyParts), Tp(o.window / o.temporal_patch),
        N(o.tokens()), Kj(3), Kb(2), ie(o.heads * o.encoder_dim_head), id(o.heads * o.decoder_dim_head) {}
};
// Graph conv on t frames of v nodes: 1x1 conv to K * Cout, node mixing on the narrower side.
long long spatialCost(long long t, long long v, long long cin, long long cout, long long k) {
  return t * v * cin * cout * k + k * std::min(cin, cout) * t * v * v;
}
long long stgcnCost(long long t, long long v, long long cin, long long cout, long long k, long long kt) {
  return spatialCost(t, v, cin, cout, k) + t * v * cout * cout * kt;
}
long long encoderCost(const GeneratorOptions& o, const CostTerms& c) {
  return o.depth * (3 * c.N * c.C * c.ie + 2 * c.N * c.N * c.ie + c.N * c.ie * c.C + 2 * c.N * c.C * o.mlp_dim);
}
long long contextCost(const GeneratorOptions& o, const CostTerms& c) {
  return o.context == ContextMapping::MlpInstanceNorm ? o.depth * 2 * c.N * c.C * c.C + 2 * c.N * c.C * c.C : 0;
}
// One decoder layer whose output keeps `q` of the N tokens.
long long decoderLayerCost(const GeneratorOptions& o, const CostTerms& c, long long q) {
  return (o.adain ? c.C * 2 * c.C + 4 * c.C * c.C : 0) + q * c.C * c.id + 2 * c.N * c.C * c.id + 2 * q * c.N * c.id + q * c.id * c.C +
         2 * q * c.C * o.mlp_dim;
}
}  // namespace

FrameCost runtimeFrameCost(const GeneratorOptions& o, int J) {
  const CostTerms c(o);
  FrameCost f;
  f.embedding = c.T * J * 15 * c.c0 + stgcnCost(c.T, J, c.c0, c.C, c.Kj, o.joint_kernel) + c.C * c.T * J * c.P +
                stgcnCost(c.Tp, c.P, c.C, c.C, c.Kb, o.body_kernel);
  f.encoder = encoderCost(o, c);
  f.context = contextCost(o, c);
  f.decoder = o.depth * decoderLayerCost(o, c, c.N);
  f.head = stgcnCost(c.Tp, c.P, c.C, c.C, c.Kb, o.body_kernel) + c.C * c.T * c.P * J + stgcnCost(c.T, J, c.C, c.c0, c.Kj, o.joint_kernel) +
           c.T * J * c.c0 * 15;
  return f;
}

FrameCost computedFrameCost(const GeneratorOptions& o, int J, bool root_track) {
  const CostTerms c(o);
  const long long pj = (o.joint_kernel - 1) / 2, pb = (o.body_kernel - 1) / 2;
  const long long Lj = std::min<long long>(c.Tp, jointTokenTimes(o.window, o.temporal_patch, int(pj)));
  const long long Lz = root_track ? c.Tp : std::min(c.Tp, Lj + pb);  // token times through the head
  FrameCost f;
  f.embedding = c.T * J * 15 * c.c0 + spatialCost(c.T, J, c.c0, c.C, c.Kj) + c.C * c.T * J * c.P +
                c.Tp * c.P * c.C * c.C * (o.joint_kernel + o.temporal_patch - 1) + stgcnCost(c.Tp, c.P, c.C, c.C, c.Kb, o.body_kernel);
  f.encoder = encoderCost(o, c);
  f.context = contextCost(o, c);
  f.decoder = (o.depth - 1) * decoderLayerCost(o, c, c.N) + decoderLayerCost(o, c, Lz * c.P);
  const long long tracked = root_track ? c.T : 0;  // frames of the tracked joint
  f.head = stgcnCost(Lz, c.P, c.C, c.C, c.Kb, o.body_kernel) + c.C * Lz * c.P * J + spatialCost(Lz, J, c.C, c.c0, c.Kj) +
           ((pj + 1) * J + tracked) * c.c0 * c.c0 * o.joint_kernel + (J + tracked) * c.c0 * 15;
  return f;
}

}  // namespace mocha::nn
