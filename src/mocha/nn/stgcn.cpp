#include "mocha/nn/stgcn.h"

#include <string>
#include <vector>

#include "mocha/core/error.h"

namespace mocha::nn {

namespace F = torch::nn::functional;

torch::Tensor pointwise(const torch::Tensor& weight, const torch::Tensor& bias, const torch::Tensor& x) {
  const auto B = x.size(0), Cin = x.size(1), Cout = weight.size(0);
  const auto cols = x.numel() / (B * Cin);
  auto w = weight.reshape({Cout, Cin});
  auto xs = x.reshape({B, Cin, cols}).transpose(0, 1).reshape({Cin, B * cols});
  auto y = bias.defined() ? torch::addmm(bias.view({Cout, 1}), w, xs) : torch::mm(w, xs);
  auto shape = x.sizes().vec();
  shape[1] = Cout;
  return y.view({Cout, B, cols}).transpose(0, 1).reshape(shape);
}
torch::Tensor pointwise(const torch::nn::Conv2d& conv, const torch::Tensor& x) { return pointwise(conv->weight, conv->bias, x); }

torch::Tensor leaky(const torch::Tensor& x) { return F::leaky_relu(x, F::LeakyReLUFuncOptions().negative_slope(0.2)); }

namespace {
torch::Tensor graphTensor(const GraphSlices& g) {
  return torch::from_blob(const_cast<float*>(g.A.data()), {g.slices, g.nodes, g.nodes}, torch::kFloat32).clone();
}
}  // namespace

SpatialConvImpl::SpatialConvImpl(int in, int out, const GraphSlices& graph) : out_channels(out), slices(graph.slices) {
  conv = register_module("conv", torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out * graph.slices, 1)));
  A = register_buffer("A", graphTensor(graph));
}

torch::Tensor SpatialConvImpl::forward(const torch::Tensor& x) {
  const auto B = x.size(0), Cin = x.size(1), T = x.size(2), V = x.size(3);
  const int64_t K = slices, Cout = out_channels;
  if (Cin < Cout) {
    // Mix over the nodes first, on the narrower input: sum_k W_k (x A_k) + sum_k b_k colsum(A_k),
    // the same function with Cin instead of Cout channels in the node products (the embedding's
    // joint block: 32 instead of 128) and one (Cout x K Cin) x (K Cin x T V) product.
    auto mixed = torch::matmul(x.reshape({B * Cin * T, V}), A.permute({1, 0, 2}).reshape({V, K * V}));  // [(b,c,t), (k,w)]
    mixed = mixed.view({B, Cin, T, K, V}).permute({0, 3, 1, 2, 4}).reshape({B, K * Cin, T, V});
    auto w = conv->weight.view({K, Cout, Cin}).permute({1, 0, 2}).reshape({Cout, K * Cin});
    auto y = pointwise(w, torch::Tensor(), mixed);
    if (conv->bias.defined()) y = y + (conv->bias.view({K, Cout, 1}) * A.sum(1).view({K, 1, V})).sum(0).view({1, Cout, 1, V});
    return y;
  }
  auto y = pointwise(conv, x).view({B, K, Cout, T, V});
  // sum_k y[:, k] A[k] ("nkctv,kvw->nctw"), as one small matrix product per slice: each y[:, k]
  // is contiguous, so these are (B C T) x V x V products without copies (einsum permutes).
  auto out = torch::matmul(y.select(1, 0), A[0]);
  for (int64_t k = 1; k < K; ++k) out.add_(torch::matmul(y.select(1, k), A[k]));
  return out;
}

StgcnBlockImpl::StgcnBlockImpl(int in, int out, int kt, const GraphSlices& graph) {
  gcn = register_module("gcn", SpatialConv(in, out, graph));
  tcn = register_module("tcn", torch::nn::Conv2d(torch::nn::Conv2dOptions(out, out, {kt, 1})
                                                     .padding(torch::IntArrayRef{(kt - 1) / 2, 0})
                                                     .padding_mode(torch::kReflect)));
}

torch::Tensor reflectPadTime(const torch::Tensor& x, int p, int64_t dim) {
  // [x_p .. x_1, x_0 .. x_{T-1}, x_{T-2} .. x_{T-1-p}] along `dim`, as padding_mode reflect; one
  // concatenation of slices (libtorch's reflection_pad2d measured 10x slower on (1, 128, 60, 24)).
  const int64_t T = x.size(dim);
  if (p <= 0) return x;
  if (p >= T) fail("reflection padding of " + std::to_string(p) + " frames needs more than " + std::to_string(T) + " frames");
  std::vector<torch::Tensor> parts;
  for (int i = p; i >= 1; --i) parts.push_back(x.narrow(dim, i, 1));
  parts.push_back(x);
  for (int i = 1; i <= p; ++i) parts.push_back(x.narrow(dim, T - 1 - i, 1));
  return torch::cat(parts, dim);
}

torch::Tensor StgcnBlockImpl::spatial(const torch::Tensor& x) { return gcn->forward(leaky(x)); }

torch::Tensor StgcnBlockImpl::temporal(const torch::Tensor& y) {
  // The temporal conv's reflect padding, done here; the conv itself then pads nothing.
  return F::conv2d(reflectPadTime(y, pad()), tcn->weight, F::Conv2dFuncOptions().bias(tcn->bias));
}

torch::Tensor StgcnBlockImpl::forward(const torch::Tensor& x) { return temporal(spatial(x)); }

void PackedBodyBlock::pack(StgcnBlockImpl& block, ProductPrecision precision) {
  const auto& g = block.gcn;
  const int64_t K = g->slices, C = g->out_channels, Cin = g->conv->weight.size(1), V = g->A.size(1);
  mix = g->A.permute({2, 0, 1}).reshape({V * K, V}).contiguous();
  gcn = PackedLinear(g->conv->weight.view({K, C, Cin}).permute({1, 0, 2}).reshape({C, K * Cin}), {}, Activation::None, precision,
                     g->conv->weight);
  bias = g->conv->bias.defined() ? g->A.sum(1).t().matmul(g->conv->bias.view({K, C})).contiguous() : torch::zeros({V, C});
  tcn = PackedLinear(block.tcn->weight.reshape({C, -1}), block.tcn->bias, Activation::None, precision, block.tcn->weight);
}

bool PackedBodyBlock::current(const StgcnBlockImpl& block) const {
  return gcn.current(block.gcn->conv->weight) && tcn.current(block.tcn->weight);
}

torch::Tensor PackedBodyBlock::run(const torch::Tensor& y, int pad) const {
  const int64_t B = y.size(0), L = y.size(1), V = y.size(2), C = bias.size(1);
  auto h = gcn.run(mixNodes(mix, leaky(y).reshape({B * L, V, -1})).view({B * L * V, -1})).view({B, L, V, C}) + bias;
  auto win = reflectPadTime(h, pad, 1).unfold(1, 2 * pad + 1, 1);  // (B, L, V, C, kt)
  return tcn.run(win.reshape({B * L * V, -1})).view({B, L, V, C});
}

}  // namespace mocha::nn
