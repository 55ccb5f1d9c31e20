// The generator's cost model: multiply-adds per runtime frame from the layer sizes alone (no
// libtorch), for the benches' FLOP bounds and `mocha model`.
#pragma once

#include "mocha/nn/generator_options.h"

namespace mocha::nn {

// Multiply-adds of one runtime frame (one source window through the embedding and encoder, the
// decoder against one character feature, and the output head), per component, from the layer
// sizes. FLOPs are twice these.
struct FrameCost {
  long long embedding = 0, encoder = 0, context = 0, decoder = 0, head = 0;
  long long total() const { return embedding + encoder + context + decoder + head; }
};
// The network as written (every layer at full size, the whole output window): the figure a
// FLOP bound of the architecture is measured against.
FrameCost runtimeFrameCost(const GeneratorOptions& o, int joints);
// What the runtime executes for the same output (newestFrame): the embedding's fused temporal
// conv, the head's graph conv per token, the newest frame and, with `root_track` (the root
// motion's hip speed, on unless root scaling is off), the hips over the window; without it only
// the last decoder layer's tokens the newest frame reads.
FrameCost computedFrameCost(const GeneratorOptions& o, int joints, bool root_track = true);

// Token times whose frames the output head's joint-block temporal conv (padding `joint_pad`)
// reads for frame T - 1 of a `window`-frame output with `patch` frames per token.
int jointTokenTimes(int window, int patch, int joint_pad);

}  // namespace mocha::nn
