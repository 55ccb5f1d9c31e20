#include <cstdio>
#include <memory>

#include "mocha/core/error.h"
#include "mocha/nn/cost.h"
#include "mocha/nn/generator.h"
#include "commands.h"

namespace mocha::cli {

namespace {

void summary(const std::string& config, const std::string& skeleton, const std::string& context, bool no_adain) {
  nn::GeneratorOptions o = nn::GeneratorOptions::preset(config);
  if (context == "paper") o.context = nn::ContextMapping::MlpInstanceNorm;
  else if (context != "code") fail("--context must be 'code' (instance norm, the reference) or 'paper' (MLP + instance norm)");
  o.adain = !no_adain;
  const SkeletonProfile profile = findProfile(skeleton);
  const SkeletonMap map = mapSkeleton(profile, sketchSkeleton(profile), "profile " + profile.name);
  nn::Generator g(o, map);
  const nn::ParameterCounts c = nn::countParameters(*g);
  const nn::FrameCost f = nn::runtimeFrameCost(o, map.joints());
  std::printf("configuration %s, skeleton %s (%d joints), C = %d, T = %d, %d tokens, %d heads, depth %d, context %s%s\n",
              config.c_str(), profile.name.c_str(), map.joints(), o.channels, o.window, o.tokens(), o.heads, o.depth,
              nn::contextMappingName(o.context), o.adain ? "" : ", no AdaIN");
  std::printf("%-26s %12s %16s\n", "component", "parameters", "MACs per frame");
  auto row = [](const char* n, long long p, long long m) { std::printf("%-26s %12lld %16lld\n", n, p, m); };
  row("body-patch embedding", c.embedding, f.embedding);
  row("positional embedding", c.pos_emb, 0);
  row("encoder E_b", c.encoder, f.encoder);
  row("context mapping f", c.context, f.context);
  row("characterizer decoder D_c", c.decoder, f.decoder);
  row("output head (De-STGCN)", c.head, f.head);
  row("total", c.total(), f.total());
  std::printf("one runtime frame: %.3f GFLOP (without the context matcher)\n", 2.0 * f.total() / 1e9);
}

}  // namespace

void addModelCommands(CLI::App& app) {
  auto* model = app.add_subcommand("model", "Network configurations");
  model->require_subcommand(1);
  struct Args {
    std::string config = "paper", skeleton = "mocha24", context = "code";
    bool no_adain = false;
  };
  auto a = std::make_shared<Args>();
  auto* s = model->add_subcommand("summary", "Parameter counts per component and multiply-adds of one runtime frame");
  s->add_option("--config", a->config, "Configuration: paper or cpu")->capture_default_str();
  s->add_option("--skeleton", a->skeleton, "Skeleton profile (built-in name or JSON file)")->capture_default_str();
  s->add_option("--context", a->context, "Context mapping: code (instance norm) or paper (MLP + instance norm)")->capture_default_str();
  s->add_flag("--no-adain", a->no_adain, "The 'without AdaIN' ablation");
  s->callback([a] { summary(a->config, a->skeleton, a->context, a->no_adain); });
}

}  // namespace mocha::cli
