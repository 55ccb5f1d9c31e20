#include "characterizer_flags.h"

#include <cstdio>
#include <filesystem>
#include <stdexcept>

#include "mocha/core/error.h"
#include "options.h"

#ifndef MOCHA_MODELS_DIR
#define MOCHA_MODELS_DIR "models"
#endif

namespace mocha::cli {

namespace {
// A number's text as a double in [lo, hi]; false for anything else (NaN, overflow, trailing text).
bool parseReal(const std::string& v, double lo, double hi, double& out) {
  size_t used = 0;
  try {
    out = std::stod(v, &used);
  } catch (const std::exception&) {
    return false;
  }
  return used == v.size() && out >= lo && out <= hi;
}

// --amplitude and --stride-gain: "auto" -> 0 (the model's calibration), "off" -> 1, or 0.25 to 4.
double parseGainFlag(const char* flag, const std::string& v) {
  if (v == "auto") return 0;
  if (v == "off") return 1;
  double g = 0;
  if (!parseReal(v, 0.25, 4, g)) fail(std::string(flag) + " must be 'auto', 'off' or a gain from 0.25 to 4, not '" + v + "'");
  return g;
}
}  // namespace

double parseAmplitudeGain(const std::string& v) { return parseGainFlag("--amplitude", v); }
double parseStrideGain(const std::string& v) { return parseGainFlag("--stride-gain", v); }

double parseStyleStrength(const std::string& v) {
  if (v == "auto") return kStyleStrengthAuto;
  double s = 0;
  if (!parseReal(v, 0, 3, s)) fail("--style-strength must be 'auto' or a factor from 0 to 3, not '" + v + "'");
  return s;
}

void addCharacterizerFlags(CLI::App* c, CharacterizerFlags& f) {
  c->add_option("--method", f.method, "ncm (Neural Context Matcher) or nn (nearest-neighbour baseline)")->capture_default_str();
  c->add_option("--seed", f.seed, "Seed of the matcher's sampling")->capture_default_str()->check(Seed());
  c->add_flag("--deterministic", f.deterministic, "Decode the prior's mean instead of sampling");
  c->add_option("--root", f.root, kRootFlagHelp)->capture_default_str();
  c->add_flag("--foot-ik,!--no-foot-ik", f.foot_ik, "Lock the feet while they are in contact (two-bone leg IK; on unless --no-foot-ik)");
  c->add_option("--foot-contacts", f.foot_contacts, "Which feet foot IK locks: output (the output's own toes low and slow), source (the source's toes slow) or either")
      ->capture_default_str();
  c->add_option("--smooth", f.smoothing.halflife, "Output smoothing half-life in seconds (0 = the network output as it is)")->capture_default_str()->check(RealIn(0, 2));
  c->add_option("--amplitude", f.amplitude,
                "Scale the output's movement about its running mean pose: auto (the character's gain calibrated in the model, "
                "'mocha model calibrate'; none: 1), off, or a gain from 0.25 to 4")
      ->capture_default_str();
  c->add_option("--stride-gain", f.stride_gain, kStrideGainFlagHelp)->capture_default_str();
  c->add_option("--style-strength", f.style_strength,
                "Exaggerate the target's style: the characterizer decodes the source's feature moved toward the character's by this "
                "factor (1: as the matcher gives it; above 1: more of the difference from the neutral source), 0 to 3; auto: the "
                "character's own for the method, as 'mocha model calibrate --style-strength' recorded it (1 where none; the shipped "
                "model: 1.3 for ncm, 1 for nn)")
      ->capture_default_str();
  c->add_option("--precision", f.precision, "Network number format: fp32 (exact), bf16-products (bfloat16 matrix products, float32 elsewhere) or bf16 (all bfloat16; both faster on CPUs with AMX / AVX512-BF16)")
      ->capture_default_str();
  c->add_option("--network-rate", f.network_rate, "For an input faster than the model: run the networks at every frame (stream) or at the model's rate, the frames between extrapolated from the network's velocities (model: half the compute at 60 Hz into a 30 fps model)")
      ->capture_default_str();
}

RootScaling parseRootFlag(const std::string& v) {
  RootScaling r;
  if (!parseRootScaling(v, r)) fail("--root must be 'feet', 'ratio' (paper), 'clamped' (reference) or 'none', not '" + v + "'");
  return r;
}

FootContacts parseFootContactsFlag(const std::string& v) {
  FootContacts c;
  if (!parseFootContacts(v, c)) fail("--foot-contacts must be 'output', 'source' or 'either', not '" + v + "'");
  return c;
}

CharacterizerOptions characterizerOptions(const CharacterizerFlags& f, const std::string& character) {
  CharacterizerOptions o;
  o.character = character;
  if (!parseMatchMethod(f.method, o.method) || o.method == MatchMethod::Oracle)
    fail("--method must be 'ncm' (Neural Context Matcher) or 'nn' (nearest-neighbour baseline), not '" + f.method + "'");
  o.root = parseRootFlag(f.root);
  o.seed = f.seed;
  o.deterministic = f.deterministic;
  o.foot_ik = f.foot_ik;
  o.foot.contacts = parseFootContactsFlag(f.foot_contacts);
  o.amplitude_gain = parseAmplitudeGain(f.amplitude);
  o.stride_gain = parseStrideGain(f.stride_gain);
  o.smoothing = f.smoothing;
  o.style_strength = parseStyleStrength(f.style_strength);
  if (f.network_rate != "stream" && f.network_rate != "model") fail("--network-rate must be 'stream' or 'model', not '" + f.network_rate + "'");
  o.networks_at_model_rate = f.network_rate == "model";
  if (!parsePrecision(f.precision, o.precision))
    fail("--precision must be 'fp32', 'bf16-products' or 'bf16', not '" + f.precision + "'");
  if (const std::string note = precisionNote(o.precision); !note.empty()) std::fprintf(stderr, "mocha: note: --precision %s\n", note.c_str());
  return o;
}

std::string defaultModel() {
  const char* shipped = "mocha-cpu.mocha";
  for (const std::string& dir : {std::string(MOCHA_MODELS_DIR), std::string("models")}) {
    const std::string p = dir + "/" + shipped;
    if (std::filesystem::exists(p)) return p;
  }
  fail(std::string("no model given and the shipped model (models/") + shipped + ") was not found; pass --model FILE");
}

}  // namespace mocha::cli
