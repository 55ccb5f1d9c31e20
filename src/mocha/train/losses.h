// Stage-1 losses (paper 5.1; reference spec 6), differentiable, in libtorch.
//
// Tensors of motion features are (B, T, bones, 15) with the channel order of features.h:
// [pos 3 | 6D 6 | linear velocity 3 | angular velocity 3]. "25-bone" tensors carry the reference
// frame (root) as bone 0; `parents` then index that space (the root's parent is -1).
#pragma once

#include <torch/torch.h>

#include <map>
#include <string>
#include <vector>

namespace mocha::train {

// (..., 6) -> (..., 3, 3) with columns c0, c1, c2 (Gram-Schmidt of the reference: c0 as given
// unless normalize_first, c2 = normalise(c0 x c1), c1 = normalise(c2 x c0)).
torch::Tensor matrixFrom6D(const torch::Tensor& six, bool normalize_first);
// (..., 3, 3) -> (..., 6): first two columns, row-major.
torch::Tensor sixDFromMatrix(const torch::Tensor& m);
// Branchy (Shepperd-style) matrix -> unit quaternion (w, x, y, z) of the reference (LMM's
// from_xform), valid for slightly non-orthonormal matrices too.
torch::Tensor quatFromMatrix(const torch::Tensor& m);
torch::Tensor matrixFromQuat(const torch::Tensor& q);
torch::Tensor quatMul(const torch::Tensor& a, const torch::Tensor& b);
torch::Tensor quatRotate(const torch::Tensor& q, const torch::Tensor& v);

// The reference's convert_YtilToX: Y (B, T, 25, 15, bone 0 the root) -> X (B, T, 25, 15):
// quaternions from the 6D, forward kinematics with the Y velocities, everything re-expressed
// relative to bone 0. Not normalised.
// normalize_6d: normalise the first 6D column first (the reference does not, so predicted 6D with
// a non-unit first column scales every bone below it).
torch::Tensor xFromY(const torch::Tensor& y25, const std::vector<int>& parents25, bool normalize_6d = false);

struct ReconstructionWeights {
  // LMM decompressor weights, as the reference (spec 6): Y pos, Y 6D, Y vel, Y ang,
  // X pos, X rot (matrix), X vel, X ang, dY pos, dY 6D, dX pos, dX rot.
  double y_pos = 75, y_rot = 10, y_vel = 10, y_ang = 1.25;
  double x_pos = 15, x_rot = 5, x_vel = 2, x_ang = 0.75;
  double dy_pos = 10, dy_rot = 1.75, dx_pos = 2, dx_rot = 0.75;
};

// rec(Y~, Y): Y~ (B, T, J, 15) predicted (denormalised), Y (B, T, J + 1, 15) ground truth with
// the root as bone 0 (prepended to Y~). Sum of weighted mean absolute errors; `fps` scales the
// finite differences. `terms`, when given, receives the twelve weighted terms by name.
torch::Tensor reconstructionLoss(const torch::Tensor& y_pred, const torch::Tensor& y_true25, const std::vector<int>& parents25,
                                 double fps, const ReconstructionWeights& w = {}, bool normalize_6d = false,
                                 std::map<std::string, torch::Tensor>* terms = nullptr);

// The translation's style loss: each channel's mean and standard deviation over the window's
// frames, per sample and bone, of the prediction against those of a target window of the same
// content (posture and liveliness, whatever the phase). Both (B, T, J, C), normalised; the mean
// absolute difference of the means plus that of the deviations.
torch::Tensor momentsLoss(const torch::Tensor& y_pred, const torch::Tensor& y_target);

// Projection head of the patch contrastive loss: Linear(C, hidden) -> ReLU -> Linear(hidden, out),
// applied per token (not normalised: patchNceLoss normalises).
class ProjectorImpl : public torch::nn::Module {
 public:
  ProjectorImpl(int channels, int hidden, int out);
  // features (B, N, C), patch_ids (N' token indices) -> (B * N', out), sample-major.
  torch::Tensor forward(const torch::Tensor& features, const torch::Tensor& patch_ids);
  torch::nn::Linear fc1{nullptr}, fc2{nullptr};
};
TORCH_MODULE(Projector);

enum class NceNegatives {
  Minibatch,  // reference: every other patch of every sample in the minibatch
  SameMotion,  // paper: only the other patches of the same motion
};

// InfoNCE over patches: query q (M, D) and key k (M, D) rows, L2-normalised here, positives on
// the diagonal; keys are detached; the positive's own slot among the negatives is filled with -10; logits / temperature;
// cross-entropy with target 0, averaged. `patches_per_sample` groups rows for SameMotion.
//
// Data-parallel (Minibatch negatives): `all_keys` holds every rank's key rows (this rank's `k` at
// rows first_row ..), so that the negatives are those of the whole global batch, as in one process.
torch::Tensor patchNceLoss(const torch::Tensor& q, const torch::Tensor& k, double temperature, NceNegatives negatives,
                           int patches_per_sample, const torch::Tensor& all_keys = {}, int64_t first_row = 0);

}  // namespace mocha::train
