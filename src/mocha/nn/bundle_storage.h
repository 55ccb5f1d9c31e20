// A model bundle's networks stored anew in another number format (`mocha model pack`): the same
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

}  // namespace mocha::nn
