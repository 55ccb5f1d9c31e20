#include "mocha/nn/reference_names.h"

#include <utility>
#include <vector>

namespace mocha::nn {

namespace {
bool consume(std::string& s, const std::string& prefix) {
  if (s.rfind(prefix, 0) != 0) return false;
  s.erase(0, prefix.size());
  return true;
}

// "layers.L.<rest>" -> ("L", rest)
bool layerIndex(std::string& s, std::string& layer) {
  if (!consume(s, "layers.")) return false;
  const size_t dot = s.find('.');
  if (dot == std::string::npos) return false;
  layer = s.substr(0, dot);
  s.erase(0, dot + 1);
  return true;
}

std::string attentionOrFeedForward(std::string s) {
  const std::vector<std::pair<std::string, std::string>> rules = {
      {"1.to_q.1.", "attn.to_q."}, {"1.to_k.1.", "attn.to_k."}, {"1.to_v.", "attn.to_v."}, {"1.to_out.0.", "attn.to_out."},
      {"2.net.0.", "ff.fc1."},     {"2.net.3.", "ff.fc2."},     {"0.style.2.", "adain.fc1."}, {"0.style.4.", "adain.fc2."}};
  for (const auto& [from, to] : rules)
    if (consume(s, from)) return to + s;
  return "";
}

std::string stgcn(std::string s) {
  // "A_j" / "A_b" -> the graph buffer; "blk.gcn.conv.*" / "blk.tcn.*" -> the block's layers.
  if (s == "A_j" || s == "A_b") return "gcn.A";
  if (consume(s, "blk.")) return s;
  return "";
}
}  // namespace

std::string referenceToMochaName(const std::string& name) {
  std::string s = name;
  if (consume(s, "projector.")) {
    if (consume(s, "mlp.0.")) return "fc1." + s;
    if (consume(s, "mlp.2.")) return "fc2." + s;
    return "";
  }
  if (consume(s, "cvae.")) {
    // The context matcher: prior_net.{tokens, encoder.layers.L}, encoder (posterior).{tokens,
    // encoder.layers.L}, decoder.decoder.layers.L; layer parameter names are PyTorch's, as ours.
    for (const auto& [from, to] : std::vector<std::pair<std::string, std::string>>{{"prior_net.", "prior_net."}, {"encoder.", "posterior_net."}}) {
      if (!consume(s, from)) continue;
      if (s == "mu_token" || s == "logvar_token") return to + s;
      if (!consume(s, "encoder.")) return "";
      std::string layer;
      if (!layerIndex(s, layer)) return "";
      return to + "layers." + layer + "." + s;
    }
    if (consume(s, "decoder.decoder.")) {
      std::string layer;
      if (!layerIndex(s, layer)) return "";
      return "decoder." + layer + "." + s;
    }
    return "";
  }
  if (!consume(s, "generator.")) return "";
  if (s == "pos_emb") return s;
  std::string layer;
  if (consume(s, "mot_embedding.")) {
    if (consume(s, "1.")) return "embedding.input." + s;
    if (consume(s, "2.")) { auto r = stgcn(s); return r.empty() ? "" : "embedding.joint_block." + r; }
    if (s == "3.weight") return "embedding.pool";
    if (consume(s, "5.")) { auto r = stgcn(s); return r.empty() ? "" : "embedding.body_block." + r; }
    return "";
  }
  if (consume(s, "to_mot.")) {
    if (consume(s, "1.")) { auto r = stgcn(s); return r.empty() ? "" : "output_head.body_block." + r; }
    if (s == "3.weight") return "output_head.unpool";
    if (consume(s, "4.")) { auto r = stgcn(s); return r.empty() ? "" : "output_head.joint_block." + r; }
    if (consume(s, "6.")) return "output_head.output." + s;
    return "";
  }
  for (const char* part : {"encoder.", "decoder."}) {
    if (consume(s, part)) {
      if (!layerIndex(s, layer)) return "";
      auto r = attentionOrFeedForward(s);
      return r.empty() ? "" : std::string(part) + layer + "." + r;
    }
  }
  return "";
}

}  // namespace mocha::nn
