#include <ATen/Parallel.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <set>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/data/dataset_cache.h"
#include "mocha/eval/calibrate.h"
#include "mocha/format/model_bundle.h"
#include "mocha/format/network_motion.h"
#include "mocha/nn/bundle_storage.h"
#include "mocha/nn/cost.h"
#include "mocha/nn/generator.h"
#include "characterizer_flags.h"
#include "commands.h"
#include "options.h"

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

void pack(const std::string& in, const std::string& out, const std::string& precision) {
  nn::StoredPrecision p;
  if (precision == "float16") p = nn::StoredPrecision::Float16;
  else if (precision == "float32") p = nn::StoredPrecision::Float32;
  else fail("--precision must be float16 or float32, not '" + precision + "'");
  checkWritable(out);
  const ModelBundle b = readModelBundle(in);
  writeModelBundle(out, nn::withStoredPrecision(b, p, in));
  readModelBundle(out);  // what was written reads back
  std::printf("%s (%.1f MB) -> %s (%.1f MB): the generator and %zu character%s, parameters in %s\n", in.c_str(), std::filesystem::file_size(in) / 1e6, out.c_str(),
              std::filesystem::file_size(out) / 1e6, b.characters.size(), b.characters.size() == 1 ? "" : "s", precision.c_str());
}

void rebase(const std::string& in, const std::string& generator, const std::string& out) {
  checkWritable(out);
  const ModelBundle b = readModelBundle(in);
  writeModelBundle(out, nn::withGenerator(b, in, readModelBundle(generator), generator));
  readModelBundle(out);  // what was written reads back
  std::printf("%s: %s's %zu character%s on the generator of %s\n", out.c_str(), in.c_str(), b.characters.size(),
              b.characters.size() == 1 ? "" : "s", generator.c_str());
}

void merge(const std::string& in, const std::vector<std::string>& others, const std::vector<std::string>& names, const std::string& out) {
  checkWritable(out);
  ModelBundle b = readModelBundle(in);
  std::set<std::string> taken;
  for (const std::string& o : others) {
    const ModelBundle other = readModelBundle(o);
    std::vector<std::string> take;
    for (const auto& [name, meta] : other.characters)
      if (names.empty() || std::find(names.begin(), names.end(), name) != names.end()) take.push_back(name);
    if (take.empty()) fail(o + (names.empty() ? ": holds no character" : ": holds none of the --characters named"));
    b = withCharactersOf(b, other, take, o);
    std::string list;
    for (const std::string& n : take) list += " " + n;
    taken.insert(take.begin(), take.end());
    std::printf("from %s:%s\n", o.c_str(), list.c_str());
  }
  for (const std::string& n : names)
    if (!taken.count(n)) fail("--characters: '" + n + "' is in none of the --from bundles");
  writeModelBundle(out, b);
  readModelBundle(out);  // what was written reads back
  std::printf("%s: %zu character%s\n", out.c_str(), b.characters.size(), b.characters.size() == 1 ? "" : "s");
}

struct CalibrateArgs {
  std::string in, data, out;
  std::vector<std::string> methods = {"ncm", "nn"};
  std::vector<std::string> style_strength;  // METHOD=S
  int threads = 1;
  bool quiet = false, no_strides = false;
  eval::AmplitudeCalibrationOptions lib;  // bound to flags directly (their defaults are the library's)
};

void calibrate(const CalibrateArgs& a) {
  at::set_num_threads(std::max(1, a.threads));
  refuseOverwritingInput(a.out, "-o", a.data);
  checkWritable(a.out);
  eval::AmplitudeCalibrationOptions o = a.lib;
  o.methods.clear();
  for (const std::string& m : a.methods) {
    MatchMethod method;
    if (!parseMatchMethod(m, method) || method == MatchMethod::Oracle) fail("--methods must be ncm and/or nn (comma-separated), not '" + m + "'");
    o.methods.push_back(method);
  }
  for (const std::string& item : a.style_strength) {
    const size_t eq = item.find('=');
    MatchMethod method;
    if (eq == std::string::npos || !parseMatchMethod(item.substr(0, eq), method) || method == MatchMethod::Oracle)
      fail("--style-strength takes METHOD=S with METHOD ncm or nn (comma-separated), not '" + item + "'");
    o.style_strength[method] = parseStyleStrength(item.substr(eq + 1));
    if (o.style_strength[method] == kStyleStrengthAuto) fail("--style-strength: '" + item + "' needs a factor from 0 to 3");
  }
  o.progress = !a.quiet;
  if (a.no_strides) o.strides = false;
  ModelBundle b = readModelBundle(a.in);
  const DatasetCache cache = readDatasetCache(a.data);
  const double floor = trainingFloor(cache);  // before the long part: a cache without toes fails now
  const auto fits = eval::calibrateAmplitude(cache, b, o);
  eval::storeAmplitudeGains(b, fits, a.data);
  setModelFloor(b, floor);
  writeModelBundle(a.out, b);
  readModelBundle(a.out);  // what was written reads back
  std::printf("%-12s %-6s %9s %8s %12s %12s", "character", "method", "strength", "gain", "amplitude", "calibrated");
  if (o.strides) std::printf(" %8s %12s %12s", "stride", "legs", "calibrated");
  std::printf("\n");
  for (const auto& f : fits) {
    std::printf("%-12s %-6s %9.2f %8.3f %12.2f %12.2f", f.character.c_str(), matchMethodName(f.method), f.style_strength, f.gain, f.before,
                f.after);
    if (f.stride_fitted) std::printf(" %8.3f %12.2f %12.2f", f.stride_gain, f.stride_before, f.stride_after);
    std::printf("\n");
  }
  const size_t characters = fits.size() / o.methods.size();  // one fit per character and method
  std::printf("%s: amplitude%s gains for %zu character%s (fitted on %d training-split '%s' clips of %s); the data's floor %.3f m (foot IK's "
              "lowest toe, where retargeted inputs' toes go)\n",
              a.out.c_str(), o.strides ? " and stride" : "", characters, characters == 1 ? "" : "s", fits.empty() ? 0 : fits[0].sources, o.source_style.c_str(), a.data.c_str(),
              floor);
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

  struct PackArgs {
    std::string in, out, precision = "float16";
  };
  auto pa = std::make_shared<PackArgs>();
  auto* p = model->add_subcommand("pack", "Rewrite a model bundle with its networks' parameters in another number format (float16: a smaller file to ship)");
  p->add_option("model", pa->in, "Model bundle to read")->required();
  p->add_option("-o,--out", pa->out, "Model bundle to write (atomically; may be the same file)")->required();
  p->add_option("--precision", pa->precision, "Parameters' format: float16 (about 3 significant digits) or float32")->capture_default_str();
  p->callback([pa] { pack(pa->in, pa->out, pa->precision); });

  struct RebaseArgs {
    std::string in, generator, out;
  };
  auto ra = std::make_shared<RebaseArgs>();
  auto* r = model->add_subcommand("rebase",
                                  "Put a bundle's characters on another generator that shares its encoder (from `mocha train stage1 "
                                  "--init BUNDLE --freeze-encoder`): a new decoder without training stage 2 again");
  r->add_option("model", ra->in, "Model bundle whose characters to keep")->required();
  r->add_option("--generator", ra->generator, "Stage-1 model (or bundle) whose generator to use")->required();
  r->add_option("-o,--out", ra->out, "Model bundle to write (atomically; may be the same file)")->required();
  r->callback([ra] { rebase(ra->in, ra->generator, ra->out); });

  struct MergeArgs {
    std::string in, out;
    std::vector<std::string> from, characters;
  };
  auto ma = std::make_shared<MergeArgs>();
  auto* m = model->add_subcommand("merge",
                                  "Put characters trained in other runs on the same stage-1 networks (`mocha train stage2 --model M`) into "
                                  "one bundle: each of --from's characters is added, or replaces the model's of that name");
  m->add_option("model", ma->in, "Model bundle to start from")->required();
  m->add_option("--from", ma->from, "Bundles whose characters to take, in order (a later one's replaces an earlier one's)")->required();
  m->add_option("--characters", ma->characters, "Only these characters of the --from bundles, comma-separated")->delimiter(',');
  m->add_option("-o,--out", ma->out, "Model bundle to write (atomically; may be the same file)")->required();
  m->callback([ma] { merge(ma->in, ma->from, ma->characters, ma->out); });

  auto ca = std::make_shared<CalibrateArgs>();
  auto* c = model->add_subcommand("calibrate",
                                  "Fit each character's amplitude and stride gains on the training split: the gains under which the "
                                  "characterizer's output, upper body and legs apart, moves as much as the character's real motion "
                                  "('mocha characterize --amplitude auto --stride-gain auto' apply them)");
  c->add_option("model", ca->in, "Model bundle whose characters to calibrate")->required();
  c->add_option("--data", ca->data, "Dataset cache (its training split gives the sources and the characters' real motion; the rate the gains are fitted at)")->required();
  c->add_option("-o,--out", ca->out, "Model bundle to write (atomically; may be the same file)")->required();
  c->add_option("--characters", ca->lib.characters, "Characters, comma-separated (default: every character of the model that the cache knows)")->delimiter(',');
  c->add_option("--methods", ca->methods, "Methods to fit a gain for, comma-separated: ncm, nn")->delimiter(',')->capture_default_str();
  c->add_option("--style-strength", ca->style_strength,
                "The style strength each method's gain is fitted at, recorded as the characters' default ('characterize "
                "--style-strength auto'): METHOD=S, comma-separated, e.g. ncm=1.3 (default: what the model records, 1 where none)")
      ->delimiter(',');
  c->add_option("--source-style", ca->lib.source_style, "Style of the training-split source clips")->capture_default_str();
  c->add_option("--max-clips", ca->lib.max_clips, "Source clips at most")->capture_default_str()->check(WholeIn(1, 1000000));
  c->add_option("--iterations", ca->lib.iterations, "Characterizations per character and method, at most")->capture_default_str()->check(WholeIn(1, 20));
  c->add_option("--tolerance", ca->lib.tolerance, "Stop when the amplitude is within this of 1")->capture_default_str()->check(RealIn(0.001, 1));
  c->add_option("--threads", ca->threads, "CPU threads")->capture_default_str()->check(WholeIn(1, 256));
  c->add_flag("--no-strides", ca->no_strides, "Fit the amplitude gains alone, leaving the legs' stride gains as the model has them");
  c->add_flag("-q,--quiet", ca->quiet, "No progress bar");
  c->callback([ca] { calibrate(*ca); });
}

}  // namespace mocha::cli
