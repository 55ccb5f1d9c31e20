// Names of the reference implementation's parameters (PyTorch state_dict keys, reference spec
// 5.7) mapped to ours, for loading the parity vectors and converting official checkpoints.
#pragma once

#include <string>

namespace mocha::nn {

// "generator.mot_embedding.2.blk.tcn.weight" -> "embedding.joint_block.tcn.weight", etc.
// The prefix ("generator.", "projector.", "cvae.") is kept off the result. Returns "" for names
// with no counterpart (none for the generator and projector).
std::string referenceToMochaName(const std::string& reference_name);

}  // namespace mocha::nn
