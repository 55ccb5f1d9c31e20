#include "mocha/nn/generator_options.h"

#include <nlohmann/json.hpp>

#include "mocha/core/error.h"
#include "mocha/core/json.h"

namespace mocha::nn {

const char* contextMappingName(ContextMapping m) { return m == ContextMapping::InstanceNorm ? "instance-norm" : "mlp-instance-norm"; }

GeneratorOptions GeneratorOptions::preset(const std::string& name) {
  GeneratorOptions o;
  if (name == "paper") return o;
  if (name == "cpu") {
    o.channels = 128;
    o.encoder_dim_head = 64;
    o.decoder_dim_head = 128;
    o.mlp_dim = 256;
    return o;
  }
  fail("unknown model configuration '" + name + "' (expected 'paper' or 'cpu')");
}

void GeneratorOptions::validate() const {
  auto need = [](bool ok, const std::string& what) {
    if (!ok) fail("model configuration: " + what);
  };
  need(channels >= 8 && channels % temporal_patch == 0, "channels must be >= 8 and a multiple of temporal_patch");
  need(temporal_patch >= 1 && window % temporal_patch == 0, "window must be a multiple of temporal_patch");
  need(window / temporal_patch >= 2, "window must hold at least two temporal patches");
  need(heads >= 1 && depth >= 1 && encoder_dim_head >= 1 && decoder_dim_head >= 1 && mlp_dim >= 1, "sizes must be positive");
  need(dropout >= 0 && dropout < 1, "dropout must be in [0, 1)");
  need(joint_kernel % 2 == 1 && body_kernel % 2 == 1, "temporal kernels must be odd");
  // Reflection padding needs fewer padded frames than the sequence has.
  need(joint_kernel / 2 < window && body_kernel / 2 < window / temporal_patch, "a temporal kernel must be shorter than twice what it pads (window frames, window / temporal_patch tokens)");
}

std::string GeneratorOptions::toJson() const {
  const nlohmann::json j = {{"channels", channels},
                            {"window", window},
                            {"temporal_patch", temporal_patch},
                            {"heads", heads},
                            {"depth", depth},
                            {"encoder_dim_head", encoder_dim_head},
                            {"decoder_dim_head", decoder_dim_head},
                            {"mlp_dim", mlp_dim},
                            {"dropout", dropout},
                            {"context", contextMappingName(context)},
                            {"adain", adain},
                            {"joint_kernel", joint_kernel},
                            {"body_kernel", body_kernel}};
  return j.dump();
}

GeneratorOptions GeneratorOptions::fromJson(const std::string& text, const std::string& source) {
  const nlohmann::json j = parseJson(text, source);
  GeneratorOptions o = readJsonFields(source, "generator configuration", [&] {
    GeneratorOptions o;
    o.channels = j.at("channels");
    o.window = j.at("window");
    o.temporal_patch = j.at("temporal_patch");
    o.heads = j.at("heads");
    o.depth = j.at("depth");
    o.encoder_dim_head = j.at("encoder_dim_head");
    o.decoder_dim_head = j.at("decoder_dim_head");
    o.mlp_dim = j.at("mlp_dim");
    o.dropout = j.at("dropout");
    const std::string c = j.at("context");
    if (c == "instance-norm") o.context = ContextMapping::InstanceNorm;
    else if (c == "mlp-instance-norm") o.context = ContextMapping::MlpInstanceNorm;
    else fail(source + ": unknown context mapping '" + c + "'");
    o.adain = j.at("adain");
    o.joint_kernel = j.at("joint_kernel");
    o.body_kernel = j.at("body_kernel");
    return o;
  });
  validateRead(o, source);
  return o;
}

}  // namespace mocha::nn
