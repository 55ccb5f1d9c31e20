// Rewrites of a model bundle's networks.
//
// withStoredPrecision: a model bundle's networks stored anew in another number format (`mocha model pack`): the same
// networks and characters, each section rewritten with its parameters in float16 (half the
// weights' bytes; the runtime reads either format and computes in float32 as before). Buffers,
// statistics and the characters' databases (already float16) are unchanged. The metadata's
// "weights" records the format of this rewrite (a character added later by stage 2 is float32
// until the bundle is packed again). Throws mocha::Error naming `what` for a bundle whose
// networks do not load.
#pragma once

#include <string>

#include "mocha/format/model_bundle.h"
#include "mocha/nn/serialize.h"

namespace mocha::nn {

ModelBundle withStoredPrecision(const ModelBundle& bundle, StoredPrecision precision, const std::string& what);

// `bundle` with the generator of `stage1` (`mocha model rebase`): its characters, databases and
// statistics kept, its decoder and output head replaced. Valid only where the two generators
// share the body-patch embedding, encoder and context mapping (a run of `mocha train stage1
// --init BUNDLE --freeze-encoder`), since every context matcher was trained on those: they are
// compared parameter by parameter (within float16 rounding, for a packed bundle), with the
// configuration (dropout aside) and the normalisation, and a mismatch throws naming the first
// tensor that differs. The new generator is stored in the bundle's number format; the metadata's
// "generator_from" records `stage1_what` and its training metadata.
ModelBundle withGenerator(const ModelBundle& bundle, const std::string& what, const ModelBundle& stage1, const std::string& stage1_what);

}  // namespace mocha::nn
