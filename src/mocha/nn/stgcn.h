// Spatio-temporal graph convolution layers (STGCN; reference spec 5.1) on (B, C, T, V) tensors,
// and their packed channels-last inference form for the six body parts.
#pragma once

#include <torch/torch.h>

#include "mocha/nn/graph.h"
#include "mocha/nn/packed.h"

namespace mocha::nn {

// A 1x1 convolution as one 2-D matrix product (Cout x Cin) x (Cin x B T V): the same function as
// Conv2d with a 1x1 kernel without libtorch's generic convolution path, and without
// torch::matmul's batched path for a (1, Cin, T V) batch (measured 5.6x slower than mm for
// (384 x 32) x (32 x 1440) on one thread). For B = 1 the transposes are views, no copies.
torch::Tensor pointwise(const torch::Tensor& weight, const torch::Tensor& bias, const torch::Tensor& x);
torch::Tensor pointwise(const torch::nn::Conv2d& conv, const torch::Tensor& x);

// LeakyReLU with slope 0.2, the activation of every STGCN block and MLP here.
torch::Tensor leaky(const torch::Tensor& x);

// Reflection padding of p frames on both ends of the time axis (dim 2 of (B, C, T, V), or `dim`),
// as Conv2d's padding_mode reflect; needs p < T.
torch::Tensor reflectPadTime(const torch::Tensor& x, int p, int64_t dim = 2);

// 1x1 conv to K * Cout channels, then sum_k x[k] A[k] over the nodes ("nkctv,kvw->nctw").
// Computed node-mixing first when Cin < Cout (the same function, fewer operations).
class SpatialConvImpl : public torch::nn::Module {
 public:
  SpatialConvImpl(int in, int out, const GraphSlices& graph);
  torch::Tensor forward(const torch::Tensor& x);  // (B, Cin, T, V) -> (B, Cout, T, V)
  torch::nn::Conv2d conv{nullptr};
  torch::Tensor A;
  int out_channels, slices;
};
TORCH_MODULE(SpatialConv);

// Pre-activation STGCN block: LeakyReLU(0.2) -> graph conv -> temporal conv (kt x 1, reflect).
class StgcnBlockImpl : public torch::nn::Module {
 public:
  StgcnBlockImpl(int in, int out, int kt, const GraphSlices& graph);
  torch::Tensor forward(const torch::Tensor& x);  // temporal(spatial(x))
  torch::Tensor spatial(const torch::Tensor& x);   // LeakyReLU -> graph conv (each frame alone)
  torch::Tensor temporal(const torch::Tensor& y);  // reflect padding -> temporal conv
  int pad() const { return int(tcn->weight.size(2) - 1) / 2; }
  SpatialConv gcn{nullptr};
  torch::nn::Conv2d tcn{nullptr};
};
TORCH_MODULE(StgcnBlock);

// A body-level STGCN block on channels-last (B, L, 6, C) through packed products, the same
// function as StgcnBlockImpl::forward on (B, C, L, 6): LeakyReLU, the graph conv mixing the parts
// first and then the K slices' channels in one product, the temporal conv as one product over
// its (channel, tap) windows.
struct PackedBodyBlock {
  PackedLinear gcn, tcn;
  torch::Tensor mix;   // (6 K, 6): row (part w, slice k), column part v: A_k[v, w]
  torch::Tensor bias;  // (6, C): the graph conv's bias after the node mixing
  void pack(StgcnBlockImpl& block, ProductPrecision precision);
  bool current(const StgcnBlockImpl& block) const;  // packed, and the block's weights unchanged since
  torch::Tensor run(const torch::Tensor& y, int pad) const;
};

}  // namespace mocha::nn
