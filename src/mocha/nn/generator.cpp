#include "mocha/nn/generator.h"

#include "mocha/core/error.h"
#include "mocha/nn/serialize.h"

namespace mocha::nn {

GeneratorImpl::GeneratorImpl(const GeneratorOptions& o, const SkeletonMap& map) : options(o) {
  o.validate();
  embedding = register_module("embedding", PatchEmbedding(o, map));
  pos_emb = register_parameter("pos_emb", torch::randn({1, o.tokens(), o.channels}));
  encoder = register_module("encoder", torch::nn::ModuleList());
  decoder = register_module("decoder", torch::nn::ModuleList());
  for (int i = 0; i < o.depth; ++i) {
    encoder->push_back(EncoderLayer(o));
    decoder->push_back(DecoderLayer(o));
  }
  context_map = register_module("context_map", ContextMap(o.channels, o.context));
  output_head = register_module("output_head", OutputHead(o, map));
}

torch::Tensor GeneratorImpl::encode(const torch::Tensor& x) {
  auto z = embedding->forward(x) + pos_emb;
  for (const auto& layer : *encoder) z = layer->as<EncoderLayer>()->forward(z);
  return z;
}

torch::Tensor GeneratorImpl::context(const torch::Tensor& z) { return context_map->forward(z); }

torch::Tensor GeneratorImpl::decode(const torch::Tensor& z_src, const torch::Tensor& z_cha, int64_t keep) {
  auto f_cha = context_map->forward(z_cha);
  auto x = z_src;
  for (size_t i = 0; i < decoder->size(); ++i)
    x = decoder[i]->as<DecoderLayer>()->forward(x, z_cha, f_cha, context_map, i + 1 == decoder->size() ? keep : 0);
  return x;
}

HeadOutput GeneratorImpl::newestFrame(const torch::Tensor& z_src, const torch::Tensor& z_cha, int track_joint) {
  const int64_t keep = track_joint >= 0 ? 0 : int64_t(output_head->newestFrameTokenTimes()) * kBodyParts;
  return output_head->newestFrame(decode(z_src, z_cha, keep), track_joint);
}

void GeneratorImpl::freeze(Products products) {
  eval();
  embedding->freeze(products);
  output_head->freeze(products);
  for (size_t i = 0; i < encoder->size(); ++i) {
    auto layer = encoder[i]->as<EncoderLayer>();
    layer->attn->pack(products);
    layer->ff->pack(products);
  }
  for (size_t i = 0; i < decoder->size(); ++i) {
    auto layer = decoder[i]->as<DecoderLayer>();
    if (layer->adain) layer->adain->pack(products);
    layer->attn->pack(products);
    layer->ff->pack(products);
  }
  context_map->pack(products);
}

torch::Tensor GeneratorImpl::forward(const torch::Tensor& x_src, const torch::Tensor& x_cha) {
  return head(decode(encode(x_src), encode(x_cha)));
}

ParameterCounts countParameters(GeneratorImpl& g) {
  ParameterCounts c;
  c.embedding = countParameters(*g.embedding);
  c.pos_emb = g.pos_emb.numel();
  c.encoder = countParameters(*g.encoder);
  c.decoder = countParameters(*g.decoder);
  c.context = countParameters(*g.context_map);
  c.head = countParameters(*g.output_head);
  return c;
}

bool feedsTheMatchers(const std::string& n) {
  return n.rfind("embedding.", 0) == 0 || n == "pos_emb" || n.rfind("encoder.", 0) == 0 || n.rfind("context_map.", 0) == 0;
}

Generator loadGenerator(const ModelBundle& b, const std::string& what) {
  Generator g(GeneratorOptions::fromJson(b.generator_json, what), b.skeletonMap());
  auto it = b.sections.find("generator");
  if (it == b.sections.end()) fail(what + ": no generator weights");
  moduleFromBytes(*g, it->second, what + " (generator)");
  g->freeze();
  return g;
}

}  // namespace mocha::nn
