#include "mocha/nn/packed.h"

#include <cassert>
#include <cmath>
#include <deque>
#include <map>
#include <memory>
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

const char* isaName(dnnl::cpu_isa isa) {
  switch (isa) {
    case dnnl::cpu_isa::sse41: return "SSE41";
    case dnnl::cpu_isa::avx: return "AVX";
    case dnnl::cpu_isa::avx2: return "AVX2";
    case dnnl::cpu_isa::avx2_vnni: return "AVX2_VNNI";
    case dnnl::cpu_isa::avx512_mic: return "AVX512_MIC";
    case dnnl::cpu_isa::avx512_mic_4ops: return "AVX512_MIC_4OPS";
    case dnnl::cpu_isa::avx512_core: return "AVX512_CORE";
    case dnnl::cpu_isa::avx512_core_vnni: return "AVX512_CORE_VNNI";
    case dnnl::cpu_isa::avx512_core_bf16: return "AVX512_CORE_BF16";
    case dnnl::cpu_isa::avx512_core_amx: return "AVX512_CORE_AMX";
    default: break;
  }
  return "unknown";
}

}  // namespace

const BFloat16Capability& bfloat16Capability() {
  static const BFloat16Capability capability = [] {
    BFloat16Capability c;
    const dnnl::cpu_isa isa = dnnl::get_effective_cpu_isa();
    c.isa = isaName(isa);
    // The enum's values are bit sets: a later instruction set contains the earlier ones' bits.
    auto has = [isa](dnnl::cpu_isa want) { return (int(isa) & int(want)) == int(want); };
    try {
      using dt = dnnl::memory::data_type;
      using tag = dnnl::memory::format_tag;
      const dnnl::memory::desc a({8, 16}, dt::bf16, tag::ab), b({16, 8}, dt::bf16, tag::ab), y({8, 8}, dt::f32, tag::ab);
      const dnnl::matmul::primitive_desc pd(dnnl::matmul::desc(a, b, y), cpuEngine());
      c.support = has(dnnl::cpu_isa::avx512_core_bf16) || has(dnnl::cpu_isa::avx512_core_amx) ? BFloat16Support::Native
                                                                                               : BFloat16Support::Emulated;
    } catch (const dnnl::error&) {
      c.support = BFloat16Support::None;
    }
    return c;
  }();
  return capability;
}

namespace {

// Primitives built once per shape key and kept (a process-wide cache for one kind). Shared
// pointers: a caller keeps its primitive even if the cache is cleared meanwhile; it is cleared
// past 256 entries (shapes come from a few layers: only a misuse grows it).
template <class T>
class PrimitiveCache {
 public:
  template <class Make>
  std::shared_ptr<const T> get(const std::vector<int64_t>& key, Make make) {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = cache_.find(key);
    if (it != cache_.end()) return it->second;
    if (cache_.size() > 256) cache_.clear();
    auto made = std::make_shared<const T>(make());
    cache_.emplace(key, made);
    return made;
  }

 private:
  std::mutex mutex_;
  std::map<std::vector<int64_t>, std::shared_ptr<const T>> cache_;
};

}  // namespace

// One matmul primitive per row count M (the weights' packed layout may depend on M), each with
// its own reordered copy of the weights. A deque: entries handed out stay where they are while
// another thread adds one.
struct PackedLinear::Impl {
  struct Entry {
    int64_t rows;
    dnnl::matmul primitive;
    dnnl::memory weights;
  };
  int64_t in = 0, out = 0;
  Activation act = Activation::None;
  ProductPrecision precision = ProductPrecision::Float32;
  bool bf16_out = false;       // ProductOutput::ProductFormat with bfloat16 products
  torch::Tensor weight, bias;  // float32, contiguous: (N, K), (1, N) or undefined
  mutable std::mutex mutex;
  mutable std::deque<Entry> entries;

  const Entry& entry(int64_t rows) const {
    std::lock_guard<std::mutex> lock(mutex);
    for (const auto& e : entries)
      if (e.rows == rows) return e;
    using dt = dnnl::memory::data_type;
    using tag = dnnl::memory::format_tag;
    const dt product = precision == ProductPrecision::BFloat16 ? dt::bf16 : dt::f32;
    const dnnl::memory::desc src({rows, in}, product, tag::ab);
    const dnnl::memory::desc wany({in, out}, product, tag::any);
    const dnnl::memory::desc dst({rows, out}, bf16_out ? dt::bf16 : dt::f32, tag::ab);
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
                           const torch::Tensor& owner, ProductOutput output)
    : weight_(weight), bias_(bias), owner_(owner.defined() ? owner : weight), act_(act), precision_(precision), version_(versionOf(owner_)) {
  if (!weight.defined() || weight.dim() != 2 || !weight.device().is_cpu() || weight.scalar_type() != torch::kFloat32) return;
  // No bfloat16 products on this CPU: left unpacked, run() takes libtorch's float32 path (the
  // Characterizer refuses bfloat16 precisions here before it comes to this).
  if (precision == ProductPrecision::BFloat16 && bfloat16Capability().support == BFloat16Support::None) return;
  impl_ = std::make_shared<Impl>();
  impl_->out = weight.size(0);
  impl_->in = weight.size(1);
  impl_->act = act;
  impl_->precision = precision;
  impl_->bf16_out = output == ProductOutput::ProductFormat && precision == ProductPrecision::BFloat16;
  if (impl_->bf16_out) out_type_ = torch::kBFloat16;
  torch::NoGradGuard no_grad;
  impl_->weight = weight.detach().contiguous();
  if (bias.defined()) impl_->bias = bias.detach().reshape({1, -1}).to(torch::kFloat32).contiguous();
}

torch::Tensor PackedLinear::run(const torch::Tensor& x) const {
  if (!impl_ || !inputQualifies(x) || x.size(-1) != impl_->in) return reference(x).to(out_type_);
  auto x2 = x.reshape({-1, impl_->in});
  if (impl_->precision == ProductPrecision::BFloat16) x2 = x2.to(torch::kBFloat16);
  x2 = x2.contiguous();
  const int64_t rows = x2.size(0);
  const auto& e = impl_->entry(rows);
  std::vector<int64_t> shape(x.sizes().begin(), x.sizes().end());
  shape.back() = impl_->out;
  auto y = torch::empty(shape, x.options().dtype(out_type_));
  using dt = dnnl::memory::data_type;
  using tag = dnnl::memory::format_tag;
  auto& eng = cpuEngine();
  const dt product = impl_->precision == ProductPrecision::BFloat16 ? dt::bf16 : dt::f32;
  dnnl::memory src({{rows, impl_->in}, product, tag::ab}, eng, x2.data_ptr());
  dnnl::memory dst({{rows, impl_->out}, impl_->bf16_out ? dt::bf16 : dt::f32, tag::ab}, eng, y.data_ptr());
  std::unordered_map<int, dnnl::memory> args{{DNNL_ARG_SRC, src}, {DNNL_ARG_WEIGHTS, e.weights}, {DNNL_ARG_DST, dst}};
  if (impl_->bias.defined())
    args.emplace(DNNL_ARG_BIAS, dnnl::memory({{1, impl_->out}, dt::f32, tag::ab}, eng, impl_->bias.data_ptr()));
  dnnl::stream stream(eng);
  e.primitive.execute(stream, args);
  stream.wait();
  return y;
}

namespace {

// The two products and the softmax for one set of shapes, strides and dtype, built once and kept.
struct AttentionPrimitives {
  dnnl::matmul scores, mix;
  dnnl::softmax_v2_forward softmax;
  dnnl::memory::desc q, kt, score, prob, v, out;
};

std::shared_ptr<const AttentionPrimitives> attentionPrimitives(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                                                               int64_t heads, double scale) {
  using dt = dnnl::memory::data_type;
  using md = dnnl::memory::desc;
  const int64_t B = q.size(0), Lq = q.size(1), Lk = k.size(1), d = q.size(2) / heads;
  const bool half = q.scalar_type() == torch::kBFloat16;
  const std::vector<int64_t> key = {B, Lq, Lk, heads, d, q.stride(0), q.stride(1), k.stride(0), k.stride(1), v.stride(0), v.stride(1),
                                    int64_t(std::llround(scale * 1e9)), half};
  static PrimitiveCache<AttentionPrimitives> cache;
  return cache.get(key, [&] {
    const dt io = half ? dt::bf16 : dt::f32;
    AttentionPrimitives p;
    // (B, H, L, d) views of the (B, L, H d) rows; k read transposed as (B, H, d, Lk).
    p.q = md({B, heads, Lq, d}, io, {q.stride(0), d, q.stride(1), 1});
    p.kt = md({B, heads, d, Lk}, io, {k.stride(0), d, 1, k.stride(1)});
    p.score = md({B, heads, Lq, Lk}, dt::f32, dnnl::memory::format_tag::abcd);
    p.prob = md({B, heads, Lq, Lk}, io, dnnl::memory::format_tag::abcd);
    p.v = md({B, heads, Lk, d}, io, {v.stride(0), d, v.stride(1), 1});
    p.out = md({B, heads, Lq, d}, io, {Lq * heads * d, d, heads * d, 1});
    auto& eng = cpuEngine();
    dnnl::primitive_attr scaled;
    scaled.set_output_scales(0, {float(scale)});
    p.scores = dnnl::matmul(dnnl::matmul::primitive_desc(dnnl::matmul::desc(p.q, p.kt, p.score), scaled, eng));
    p.softmax = dnnl::softmax_v2_forward(dnnl::softmax_v2_forward::primitive_desc(
        dnnl::softmax_v2_forward::desc(dnnl::prop_kind::forward_inference, dnnl::algorithm::softmax_accurate, p.score, p.prob, 3), eng));
    p.mix = dnnl::matmul(dnnl::matmul::primitive_desc(dnnl::matmul::desc(p.prob, p.v, p.out), eng));
    return p;
  });
}

}  // namespace

torch::Tensor attention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v, int64_t heads, double scale) {
  if (!packedAttentionUsable(q, k, v)) return attentionReference(q, k, v, heads, scale);
  const auto primitives = attentionPrimitives(q, k, v, heads, scale);
  const AttentionPrimitives& p = *primitives;
  const int64_t B = q.size(0), Lq = q.size(1), Lk = k.size(1);
  // float32 inputs: the softmax in place; bfloat16: into a bfloat16 copy for the second product.
  const bool half = q.scalar_type() == torch::kBFloat16;
  auto scores = torch::empty({B, heads, Lq, Lk}, q.options().dtype(torch::kFloat32));
  auto probs = half ? torch::empty({B, heads, Lq, Lk}, q.options()) : scores;
  auto out = torch::empty({B, Lq, q.size(2)}, q.options());
  auto& eng = cpuEngine();
  dnnl::memory mq(p.q, eng, q.data_ptr()), mk(p.kt, eng, k.data_ptr()), ms(p.score, eng, scores.data_ptr()), mp(p.prob, eng, probs.data_ptr()),
      mv(p.v, eng, v.data_ptr()), mo(p.out, eng, out.data_ptr());
  dnnl::stream stream(eng);
  p.scores.execute(stream, {{DNNL_ARG_SRC, mq}, {DNNL_ARG_WEIGHTS, mk}, {DNNL_ARG_DST, ms}});
  p.softmax.execute(stream, {{DNNL_ARG_SRC, ms}, {DNNL_ARG_DST, mp}});
  p.mix.execute(stream, {{DNNL_ARG_SRC, mp}, {DNNL_ARG_WEIGHTS, mv}, {DNNL_ARG_DST, mo}});
  stream.wait();
  return out;
}

namespace {

std::shared_ptr<const dnnl::matmul> mixPrimitive(int64_t N, int64_t R, int64_t V, int64_t C) {
  using dt = dnnl::memory::data_type;
  using tag = dnnl::memory::format_tag;
  const std::vector<int64_t> key = {N, R, V, C};
  static PrimitiveCache<dnnl::matmul> cache;
  return cache.get(key, [&] {
    const dnnl::memory::desc m({1, R, V}, dt::f32, tag::abc), y({N, V, C}, dt::f32, tag::abc), out({N, R, C}, dt::f32, tag::abc);
    return dnnl::matmul(dnnl::matmul::primitive_desc(dnnl::matmul::desc(m, y, out), cpuEngine()));
  });
}

}  // namespace

torch::Tensor mixNodes(const torch::Tensor& M, const torch::Tensor& y) {
  const bool fits = M.dim() == 2 && y.dim() == 3 && M.size(1) == y.size(1) && M.scalar_type() == torch::kFloat32 &&
                    y.scalar_type() == torch::kFloat32 && M.device().is_cpu() && y.device().is_cpu() &&
                    !(torch::GradMode::is_enabled() && (M.requires_grad() || y.requires_grad()));
  if (!fits) return torch::matmul(M, y);
  const auto Mc = M.contiguous(), yc = y.contiguous();
  const int64_t N = y.size(0), R = M.size(0), V = M.size(1), C = y.size(2);
  const auto prim = mixPrimitive(N, R, V, C);
  auto out = torch::empty({N, R, C}, y.options());
  using dt = dnnl::memory::data_type;
  using tag = dnnl::memory::format_tag;
  auto& eng = cpuEngine();
  dnnl::memory mm({{1, R, V}, dt::f32, tag::abc}, eng, Mc.data_ptr()), my({{N, V, C}, dt::f32, tag::abc}, eng, yc.data_ptr()),
      mo({{N, R, C}, dt::f32, tag::abc}, eng, out.data_ptr());
  dnnl::stream stream(eng);
  prim->execute(stream, {{DNNL_ARG_SRC, mm}, {DNNL_ARG_WEIGHTS, my}, {DNNL_ARG_DST, mo}});
  stream.wait();
  return out;
}

#else

bool packedProductsAvailable() { return false; }
const BFloat16Capability& bfloat16Capability() {
  static const BFloat16Capability none{BFloat16Support::None, "no oneDNN in this build"};
  return none;
}
torch::Tensor mixNodes(const torch::Tensor& M, const torch::Tensor& y) { return torch::matmul(M, y); }
torch::Tensor attention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v, int64_t heads, double scale) {
  return attentionReference(q, k, v, heads, scale);
}
struct PackedLinear::Impl {};
PackedLinear::PackedLinear(const torch::Tensor& weight, const torch::Tensor& bias, Activation act, ProductPrecision precision,
                           const torch::Tensor& owner, ProductOutput)
    : weight_(weight), bias_(bias), owner_(owner.defined() ? owner : weight), act_(act), precision_(precision), version_(versionOf(owner_)) {}
torch::Tensor PackedLinear::run(const torch::Tensor& x) const { return reference(x); }

#endif

torch::Tensor attentionReference(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v, int64_t heads, double scale) {
  const int64_t B = q.size(0), Lq = q.size(1), Lk = k.size(1), d = q.size(2) / heads;
  auto qh = q.reshape({B, Lq, heads, d}).transpose(1, 2);
  auto kh = k.reshape({B, Lk, heads, d}).transpose(1, 2);
  auto vh = v.reshape({B, Lk, heads, d}).transpose(1, 2);
  auto attn = torch::softmax(torch::matmul(qh, kh.transpose(-1, -2)) * scale, -1);
  return torch::matmul(attn, vh).transpose(1, 2).reshape({B, Lq, heads * d});
}

bool packedAttentionUsable(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v) {
  if (!packedProductsAvailable()) return false;
  const auto type = q.scalar_type();
  if (type != torch::kFloat32 && type != torch::kBFloat16) return false;
  if (type == torch::kBFloat16 && bfloat16Capability().support == BFloat16Support::None) return false;
  for (const auto* t : {&q, &k, &v})
    if (t->dim() != 3 || t->scalar_type() != type || !t->device().is_cpu() || t->stride(2) != 1 ||
        (torch::GradMode::is_enabled() && t->requires_grad()))
      return false;
  return q.size(0) == k.size(0) && k.size(0) == v.size(0) && k.size(1) == v.size(1) && q.size(2) == k.size(2) && k.size(2) == v.size(2);
}

bool PackedLinear::current(const torch::Tensor& owner) const {
  // The same tensor (this object keeps it alive, so no other tensor can take its place at the
  // same address) with no in-place update since packing (views share the version counter).
  return impl_ && owner.defined() && owner.unsafeGetTensorImpl() == owner_.unsafeGetTensorImpl() && versionOf(owner) == version_;
}

bool PackedLinear::inputQualifies(const torch::Tensor& x) const {
  const auto t = x.scalar_type();
  return (t == torch::kFloat32 || (t == torch::kBFloat16 && precision_ == ProductPrecision::BFloat16)) && x.device().is_cpu();
}

bool PackedLinear::usable(const torch::Tensor& owner, const torch::Tensor& x) const {
  if (!current(owner)) return false;
  if (torch::GradMode::is_enabled() && (owner.requires_grad() || x.requires_grad())) return false;
  return inputQualifies(x) && x.dim() >= 1 && x.size(-1) == weight_.size(1);
}

torch::Tensor PackedLinear::reference(const torch::Tensor& x) const {
  return activate(torch::nn::functional::linear(x.to(weight_.scalar_type()), weight_, bias_), act_);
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

PackedLinear packLinear(const torch::nn::Linear& l, Activation act, Products products, ProductOutput output) {
  if (!l || products == Products::Libtorch) return {};
  return PackedLinear(l->weight, l->bias, act, productPrecision(products), {}, output);
}

torch::Tensor runLinear(const torch::nn::Linear& l, const PackedLinear& p, const torch::Tensor& x, Activation act) {
  if (p.usable(l->weight, x)) {
    assert(p.activation() == act);
    return p.run(x);
  }
  auto y = activate(l.ptr()->forward(x.to(l->weight.scalar_type())), act);
  return p.packed() ? y.to(p.outputType()) : y;
}

}  // namespace mocha::nn
