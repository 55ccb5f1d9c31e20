// The stage-1 generator (paper 4.1 and 4.3; reference spec 5): body-patch embedding (STGCN) +
// transformer encoder E_b, context mapping f, characterizer decoder D_c (AdaIN + context
// cross-attention + feed-forward) and the De-STGCN output head.
//
// Shapes (C channels, T frames, J joints, P = 6 parts, N = T / temporal_patch * 6 tokens):
//   X (B, T, J, 15) normalised -> embed (B, N, C) -> + pos_emb -> encoder z (B, N, C)
//   decoder(z_src, z_cha) (B, N, C) -> head -> Y~ (B, T, J, 15) normalised.
// Tokens are time-major: token = t * 6 + part.
//
// libtorch C++ frontend idiom: XOptions (settings with documented defaults) + XImpl + TORCH_MODULE.
#pragma once

#include <torch/torch.h>

#include <string>

#include "mocha/format/model_bundle.h"
#include "mocha/nn/graph.h"
#include "mocha/nn/packed.h"

namespace mocha::nn {

// Where the paper and the reference code differ (reference spec 13.2).
enum class ContextMapping {
  InstanceNorm,  // reference code: parameter-free instance normalisation over the tokens
  MlpInstanceNorm,  // paper: two linear layers (LeakyReLU 0.2 between) followed by that norm
};
const char* contextMappingName(ContextMapping m);

struct GeneratorOptions {
  int channels = 256;              // C
  int window = 60;                 // T (frames)
  int temporal_patch = 4;          // frames per token; T must be a multiple
  int heads = 4;
  int depth = 2;                   // encoder and decoder layers
  int encoder_dim_head = 128;      // reference: C / 2 (inner 512)
  int decoder_dim_head = 256;      // reference: C (inner 1024)
  int mlp_dim = 512;               // feed-forward width (reference: 2 C)
  double dropout = 0.1;            // attention weights, attention output, feed-forward
  ContextMapping context = ContextMapping::InstanceNorm;
  bool adain = true;               // false: the "without AdaIN" ablation
  int joint_kernel = 5;            // temporal kernel of the joint-level STGCN blocks
  int body_kernel = 3;             // temporal kernel of the body-level STGCN blocks

  // Named configurations: "paper" (the sizes above) and "cpu" (small enough to train stage 1
  // on a 2-core CPU in about two hours). Throws mocha::Error for other names.
  static GeneratorOptions preset(const std::string& name);
  int tokens() const { return window / temporal_patch * 6; }
  void validate() const;  // throws mocha::Error naming the bad setting
  // JSON (core/json.h; stored in model bundles and classifiers); fromJson also validates.
  std::string toJson() const;
  static GeneratorOptions fromJson(const std::string& text, const std::string& source);
};

// Instance normalisation over the token axis (dim 1 of (B, N, C)): (x - mean) / (std + eps),
// with the unbiased std, as the reference's mean_variance_norm.
torch::Tensor tokenInstanceNorm(const torch::Tensor& x, double eps = 1e-5);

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

// Multi-head attention without LayerNorm: q = W_q q_in, k = W_k k_in, v = W_v v_in,
// softmax(q k^T / sqrt(d)) with dropout on the weights, output Linear + dropout. The caller
// passes the context-mapped inputs (the decoder: q_in = f(x), k_in = f(s), v_in = s).
class AttentionImpl : public torch::nn::Module {
 public:
  AttentionImpl(int dim, int heads, int dim_head, double dropout);
  torch::Tensor forward(const torch::Tensor& q_in, const torch::Tensor& k_in, const torch::Tensor& v_in);
  void pack(Products p);  // the projections through packed products (inference)
  torch::nn::Linear to_q{nullptr}, to_k{nullptr}, to_v{nullptr}, to_out{nullptr};
  int heads, dim_head;
  double dropout;

 private:
  PackedLinear q_, k_, v_, out_;
};
TORCH_MODULE(Attention);

// Linear -> GELU (erf) -> dropout -> Linear -> dropout.
class FeedForwardImpl : public torch::nn::Module {
 public:
  FeedForwardImpl(int dim, int hidden, double dropout);
  torch::Tensor forward(const torch::Tensor& x);
  void pack(Products p);  // GELU fused into the first product
  torch::nn::Linear fc1{nullptr}, fc2{nullptr};
  double dropout;

 private:
  PackedLinear fc1_, fc2_;
};
TORCH_MODULE(FeedForward);

// The context mapping f: the token instance norm, optionally after a two-layer MLP (paper).
class ContextMapImpl : public torch::nn::Module {
 public:
  ContextMapImpl(int dim, ContextMapping kind);
  torch::Tensor forward(const torch::Tensor& z);
  void pack(Products p);
  ContextMapping kind;
  torch::nn::Linear fc1{nullptr}, fc2{nullptr};

 private:
  PackedLinear fc1_, fc2_;
};
TORCH_MODULE(ContextMap);

// AdaIN driven by the character feature: g = token mean of s; [gamma, beta] = MLP(g);
// x <- (1 + gamma) IN(x) + beta.
class AdaInImpl : public torch::nn::Module {
 public:
  explicit AdaInImpl(int dim);
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& s);
  void pack(Products p);
  torch::nn::Linear fc1{nullptr}, fc2{nullptr};

 private:
  PackedLinear fc1_, fc2_;
};
TORCH_MODULE(AdaIn);

class EncoderLayerImpl : public torch::nn::Module {
 public:
  EncoderLayerImpl(const GeneratorOptions& o);
  torch::Tensor forward(const torch::Tensor& x);
  Attention attn{nullptr};
  FeedForward ff{nullptr};
};
TORCH_MODULE(EncoderLayer);

class DecoderLayerImpl : public torch::nn::Module {
 public:
  DecoderLayerImpl(const GeneratorOptions& o);
  // x: source tokens, s: character tokens, f_s: context mapping of s (computed once per call).
  // keep > 0: only the last `keep` tokens of the output (the normalisations still see all of x).
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& s, const torch::Tensor& f_s, ContextMap& f,
                        int64_t keep = 0);
  AdaIn adain{nullptr};
  Attention attn{nullptr};
  FeedForward ff{nullptr};
};
TORCH_MODULE(DecoderLayer);

// Body-patch embedding: (B, T, J, 15) -> (B, N, C), before the positional embedding: 1x1 conv
// to C / patch channels, joint STGCN block, mean over each part's joints, average over `patch`
// frames, body STGCN block.
//
// Computed in an equivalent order (test: EmbeddingEqualsItsDirectFormulation): the part mean
// commutes with the joint block's temporal conv (one kernel shared by every joint; the mean's
// weights sum to 1, so the bias passes through), and the average of `patch` consecutive outputs
// of a kt-tap conv is one (kt + patch - 1)-tap conv of stride `patch`. The temporal conv then runs
// on 6 parts at T / patch outputs instead of J joints at T (the cpu frame: 103 M -> 12 M
// multiply-adds). In eval mode only: training runs the written order (its backward pass measured
// faster). freeze() keeps the fused kernel; train() drops it.
//
// With packed products (freeze(Products::Packed...)), inference runs channels-last (B, T, J, C)
// through them: the input 1x1 conv; the joint graph conv fused with the part mean (node mixing by
// A_k P first, on 6 parts instead of J joints, then one product over the K slices' channels);
// the fused temporal conv as one product over its im2col windows; the body block the same way.
// The same function (test: EmbeddingEqualsItsDirectFormulation), the biases carried through.
class PatchEmbeddingImpl : public torch::nn::Module {
 public:
  PatchEmbeddingImpl(const GeneratorOptions& o, const SkeletonMap& map);
  torch::Tensor forward(const torch::Tensor& x);
  // The layers in their written order (the reference's): the check on forward().
  torch::Tensor forwardDirect(const torch::Tensor& x);
  void freeze(Products products = Products::Packed);
  void train(bool on = true) override;
  // Whether forward(x) takes the packed path (frozen with packed products, weights unchanged
  // since, autograd not recording, a CPU float32 x).
  bool packedUsable(const torch::Tensor& x) const;
  torch::nn::Conv2d input{nullptr};
  StgcnBlock joint_block{nullptr}, body_block{nullptr};
  torch::Tensor pool;
  int patch;

 private:
  std::pair<torch::Tensor, torch::Tensor> fusedTemporal();  // (C, C, kt + patch - 1, 1), (C)
  torch::Tensor fused_w_, fused_b_;  // see freeze()
  // The packed inference path (see above); all empty without it (freeze() sets every piece or none).
  struct Packed {
    PackedLinear input, joint, temporal;
    torch::Tensor joint_mix;    // (6 K, J): row (part, slice), column joint: (A_k P)[joint, part]
    torch::Tensor bias;         // (6, C): the joint conv's bias through the part mean and the temporal conv, plus its own
    PackedBodyBlock body;
  };
  Packed pk_;
  torch::Tensor forwardPacked(const torch::Tensor& x);
};
TORCH_MODULE(PatchEmbedding);

// De-STGCN: (B, N, C) -> (B, T, J, 15): body STGCN block, each token copied to its `patch` frames
// and its part to its joints, joint STGCN block, LeakyReLU, 1x1 conv to 15 channels.
//
// The joint block's LeakyReLU and graph conv act on each frame alone and a token's frames are
// copies, so they run once per token and are copied after (the same function, 1 / patch of the
// work). newestFrame() computes only what the runtime reads (test: NewestFrameEqualsTheFullHead).
struct HeadOutput {
  torch::Tensor newest;  // (B, J, 15): frame T - 1
  torch::Tensor track;   // (B, T, 15): one joint over the whole window, or undefined
};
class OutputHeadImpl : public torch::nn::Module {
 public:
  OutputHeadImpl(const GeneratorOptions& o, const SkeletonMap& map);
  torch::Tensor forward(const torch::Tensor& z);
  torch::Tensor forwardDirect(const torch::Tensor& z);  // the written order: the check on forward()
  // The newest frame and, with track_joint >= 0, that joint over the window (the root motion's
  // hip speed). z: all N tokens, or without a track only the last newestFrameTokenTimes() token
  // times (the temporal convs' receptive field of frame T - 1; the reflection at the window's end
  // stays inside it).
  HeadOutput newestFrame(const torch::Tensor& z, int track_joint = -1);
  int newestFrameTokenTimes() const;
  // Packs the body block and the joint block's graph conv for newestFrame() (channels-last, see
  // PackedBodyBlock; the joint conv on the 6 parts before the unpooling copies them to the joints).
  void freeze(Products products);
  bool packedUsable(const torch::Tensor& z) const;  // not in training, packed, weights unchanged, CPU float32
  StgcnBlock body_block{nullptr}, joint_block{nullptr};
  torch::nn::Conv2d output{nullptr};
  torch::Tensor unpool;
  int patch, channels, window;

 private:
  PackedBodyBlock body_;  // with joint_: both packed or both empty
  PackedLinear joint_;     // the joint graph conv's 1x1 conv C -> K c0 (with its bias), on parts
  torch::Tensor joint_mix_;  // (J, 6 K): row joint w, column (part p, slice k): (U A_k)[p, w]
};
TORCH_MODULE(OutputHead);

class GeneratorImpl : public torch::nn::Module {
 public:
  GeneratorImpl(const GeneratorOptions& options, const SkeletonMap& map);
  // z = encoder(embedding(X) + pos_emb).
  torch::Tensor encode(const torch::Tensor& x);
  // The context feature f(z).
  torch::Tensor context(const torch::Tensor& z);
  // Characterizer decoder on encoded source and character features; keep > 0: only the last
  // `keep` tokens of the last layer are computed and returned.
  torch::Tensor decode(const torch::Tensor& z_src, const torch::Tensor& z_cha, int64_t keep = 0);
  torch::Tensor head(const torch::Tensor& z) { return output_head->forward(z); }
  // The runtime's output: frame T - 1 of head(decode(z_src, z_cha)) and, with track_joint >= 0,
  // that joint over the window, computing only what they need (without a track the last decoder
  // layer computes only the tokens the newest frame reads).
  HeadOutput newestFrame(const torch::Tensor& z_src, const torch::Tensor& z_cha, int track_joint = -1);
  // G(src, cha) = head(decode(encode(src), encode(cha))).
  torch::Tensor forward(const torch::Tensor& x_src, const torch::Tensor& x_cha);
  // Inference: eval mode, the constants of the equivalent orders precomputed (PatchEmbedding)
  // and the transformer's dense layers packed for `products` (used under no-grad/inference mode).
  void freeze(Products products = Products::Packed);

  GeneratorOptions options;
  PatchEmbedding embedding{nullptr};
  torch::Tensor pos_emb;
  torch::nn::ModuleList encoder{nullptr}, decoder{nullptr};
  ContextMap context_map{nullptr};
  OutputHead output_head{nullptr};
};
TORCH_MODULE(Generator);

// Parameter counts per component (embedding, pos_emb, encoder, decoder, context, head, total).
struct ParameterCounts {
  long long embedding = 0, pos_emb = 0, encoder = 0, decoder = 0, context = 0, head = 0;
  long long total() const { return embedding + pos_emb + encoder + decoder + context + head; }
};
ParameterCounts countParameters(GeneratorImpl& g);
long long countParameters(torch::nn::Module& m);

}  // namespace mocha::nn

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

}  // namespace mocha::nn

namespace mocha::nn {

// A per-joint statistic ([joints][15] floats, as NormStats and FeatureStats store them) as a
// (joints, 15) tensor.
torch::Tensor jointStats(const std::vector<float>& values, int joints);

// Module::load with the check libtorch leaves out: every parameter and buffer keeps its shape
// (libtorch would silently take the archive's). Throws mocha::Error naming `what` and the tensor.
void loadModuleChecked(torch::nn::Module& m, torch::serialize::InputArchive& archive, const std::string& what);

// A module's parameters and buffers as a libtorch archive in memory, and back.
std::string moduleToBytes(torch::nn::Module& m);
void moduleFromBytes(torch::nn::Module& m, const std::string& bytes, const std::string& what);

// The bundle's stage-1 generator with its weights, in eval mode; `what` names the bundle in errors.
Generator loadGenerator(const ModelBundle& bundle, const std::string& what);

}  // namespace mocha::nn
