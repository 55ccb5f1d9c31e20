#include "mocha/runtime/nn/packed_linear.h"

#include <cassert>
#include <mutex>
#include <unordered_map>
#include <vector>

#ifdef MOCHA_HAVE_ONEDNN
#include <oneapi/dnnl/dnnl.hpp>
#endif

namespace mocha::nn {

namespace {

// Inference tensors (made under c10::InferenceMode) keep no version counter: -1, unchecked.
int64_t versionOf(const torch::Tensor& t) { return !t.defined() || t.is_inference() ? -1 : int64_t(t._version()); }

torch::Tensor activate(torch::Tensor y, Activation act) {
  switch (act) {
    case Activation::Relu: return torch::relu(y);
    case Activation::Gelu: return torch::gelu(y);
    case Activation::None: break;
  }
  return y;
}

}  // namespace

#ifdef MOCHA_HAVE_ONEDNN

bool packedProductsAvailable() { return true; }

namespace {

dnnl::engine& cpuEngine() {
  static dnnl::engine engine(dnnl::engine::kind::cpu, 0);
  return engine;
}

}  // namespace

// One matmul primitive per row count M (the weights' packed layout may depend on M), each with
// its own reordered copy of the weights.
struct PackedLinear::Impl {
  struct Entry {
    int64_t rows;
    dnnl::matmul primitive;
    dnnl::memory weights;
  };
  int64_t in = 0, out = 0;
  Activation act = Activation::None;
  ProductPrecision precision = ProductPrecision::Float32;
  torch::Tensor weight, bias;  // float32, contiguous: (N, K), (1, N) or undefined
  mutable std::mutex mutex;
  mutable std::vector<Entry> entries;

  const Entry& entry(int64_t rows) const {
    std::lock_guard<std::mutex> lock(mutex);
    for (const auto& e : entries)
      if (e.rows == rows) return e;
    using dt = dnnl::memory::data_type;
    using tag = dnnl::memory::format_tag;
    const dt product = precision == ProductPrecision::BFloat16 ? dt::bf16 : dt::f32;
    const dnnl::memory::desc src({rows, in}, product, tag::ab);
    const dnnl::memory::desc wany({in, out}, product, tag::any);
    const dnnl::memory::desc dst({rows, out}, dt::f32, tag::ab);
    dnnl::primitive_attr attr;
    if (act != Activation::None) {
      dnnl::post_ops ops;
      ops.append_eltwise(1.f, act == Activation::Relu ? dnnl::algorithm::eltwise_relu : dnnl::algorithm::eltwise_gelu_erf, 0.f, 0.f);
      attr.set_post_ops(ops);
    }
    auto& eng = cpuEngine();
    const auto desc = bias.defined() ? dnnl::matmul::desc(src, wany, dnnl::memory::desc({1, out}, dt::f32, tag::ab), dst)
                                     : dnnl::matmul::desc(src, wany, dst);
    const dnnl::matmul::primitive_desc pd(desc, attr, eng);
    // torch's (N, K) row-major weight is the (K, N) matrix in column-major ("ba") order.
    dnnl::memory user({{in, out}, dt::f32, tag::ba}, eng, weight.data_ptr<float>());
    dnnl::memory packed(pd.weights_desc(), eng);
    dnnl::stream stream(eng);
    dnnl::reorder(user, packed).execute(stream, user, packed);
    stream.wait();
    entries.push_back({rows, dnnl::matmul(pd), packed});
    return entries.back();
  }
};

PackedLinear::PackedLinear(const torch::Tensor& weight, const torch::Tensor& bias, Activation act, ProductPrecision precision,
                           const torch::Tensor& owner)
    : weight_(weight), bias_(bias), owner_(owner.defined() ? owner : weight), act_(act), version_(versionOf(owner_)) {
  if (!weight.defined() || weight.dim() != 2 || !weight.device().is_cpu() || weight.scalar_type() != torch::kFloat32) return;
  impl_ = std::make_shared<Impl>();
  impl_->out = weight.size(0);
  impl_->in = weight.size(1);
  impl_->act = act;
  impl_->precision = precision;
  torch::NoGradGuard no_grad;
  impl_->weight = weight.detach().contiguous();
  if (bias.defined()) impl_->bias = bias.detach().reshape({1, -1}).to(torch::kFloat32).contiguous();
}

torch::Tensor PackedLinear::run(const torch::Tensor& x) const {
  if (!impl_ || x.scalar_type() != torch::kFloat32 || !x.device().is_cpu() || x.size(-1) != impl_->in) return reference(x);
  auto x2 = x.reshape({-1, impl_->in});
  if (impl_->precision == ProductPrecision::BFloat16) x2 = x2.to(torch::kBFloat16);
  x2 = x2.contiguous();
  const int64_t rows = x2.size(0);
  const auto& e = impl_->entry(rows);
  std::vector<int64_t> shape(x.sizes().begin(), x.sizes().end());
  shape.back() = impl_->out;
  auto y = torch::empty(shape, x.options());
  using dt = dnnl::memory::data_type;
  using tag = dnnl::memory::format_tag;
  auto& eng = cpuEngine();
  const dt product = impl_->precision == ProductPrecision::BFloat16 ? dt::bf16 : dt::f32;
  dnnl::memory src({{rows, impl_->in}, product, tag::ab}, eng, x2.data_ptr());
  dnnl::memory dst({{rows, impl_->out}, dt::f32, tag::ab}, eng, y.data_ptr());
  std::unordered_map<int, dnnl::memory> args{{DNNL_ARG_SRC, src}, {DNNL_ARG_WEIGHTS, e.weights}, {DNNL_ARG_DST, dst}};
  if (impl_->bias.defined())
    args.emplace(DNNL_ARG_BIAS, dnnl::memory({{1, impl_->out}, dt::f32, tag::ab}, eng, impl_->bias.data_ptr()));
  dnnl::stream stream(eng);
  e.primitive.execute(stream, args);
  stream.wait();
  return y;
}

#else

bool packedProductsAvailable() { return false; }
struct PackedLinear::Impl {};
PackedLinear::PackedLinear(const torch::Tensor& weight, const torch::Tensor& bias, Activation act, ProductPrecision,
                           const torch::Tensor& owner)
    : weight_(weight), bias_(bias), owner_(owner.defined() ? owner : weight), act_(act), version_(versionOf(owner_)) {}
torch::Tensor PackedLinear::run(const torch::Tensor& x) const { return reference(x); }

#endif

bool PackedLinear::current(const torch::Tensor& owner) const {
  // The same tensor (this object keeps it alive, so no other tensor can take its place at the
  // same address) with no in-place update since packing (views share the version counter).
  return impl_ && owner.defined() && owner.unsafeGetTensorImpl() == owner_.unsafeGetTensorImpl() && versionOf(owner) == version_;
}

bool PackedLinear::usable(const torch::Tensor& owner, const torch::Tensor& x) const {
  if (!current(owner)) return false;
  if (torch::GradMode::is_enabled() && (owner.requires_grad() || x.requires_grad())) return false;
  return x.scalar_type() == torch::kFloat32 && x.device().is_cpu() && x.dim() >= 1 && x.size(-1) == weight_.size(1);
}

torch::Tensor PackedLinear::reference(const torch::Tensor& x) const {
  return activate(torch::nn::functional::linear(x, weight_, bias_), act_);
}

const char* productsName(Products p) {
  switch (p) {
    case Products::Libtorch: return "libtorch";
    case Products::Packed: return "packed";
    case Products::PackedBFloat16: return "packed-bf16";
  }
  return "?";
}

ProductPrecision productPrecision(Products p) {
  return p == Products::PackedBFloat16 ? ProductPrecision::BFloat16 : ProductPrecision::Float32;
}

PackedLinear packLinear(const torch::nn::Linear& l, Activation act, Products products) {
  if (!l || products == Products::Libtorch) return {};
  return PackedLinear(l->weight, l->bias, act, productPrecision(products));
}

torch::Tensor runLinear(const torch::nn::Linear& l, const PackedLinear& p, const torch::Tensor& x, Activation act) {
  if (p.usable(l->weight, x)) {
    assert(p.activation() == act);
    return p.run(x);
  }
  return activate(l.ptr()->forward(x), act);
}

}  // namespace mocha::nn
