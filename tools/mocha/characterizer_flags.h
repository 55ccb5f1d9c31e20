// The characterizer's flags, shared by `mocha characterize` and `mocha live`: bound to
// CharacterizerOptions, whose defaults they show (one place for each default).
#pragma once

#include <string>

#include <CLI/CLI.hpp>

#include "mocha/runtime/characterizer.h"

namespace mocha::cli {

struct CharacterizerFlags {
  // Enum flags by name, their defaults the library's.
  std::string method = matchMethodName(CharacterizerOptions{}.method), root = rootScalingName(CharacterizerOptions{}.root),
              precision = precisionName(CharacterizerOptions{}.precision);
  std::string network_rate = CharacterizerOptions{}.networks_at_model_rate ? "model" : "stream";
  uint64_t seed = CharacterizerOptions{}.seed;
  bool foot_ik = CharacterizerOptions{}.foot_ik, deterministic = CharacterizerOptions{}.deterministic;
  PoseFilterOptions smoothing;
  std::string style_strength = "auto", amplitude = "auto", stride_gain = "auto", foot_contacts = footContactsName(FootIkOptions{}.contacts);
};

// --method --seed --deterministic --root --foot-ik --foot-contacts --smooth --amplitude --stride-gain --style-strength --precision
// --network-rate
void addCharacterizerFlags(CLI::App* command, CharacterizerFlags& flags);
// The options they give for `character`; fails naming the flag whose value is not known.
CharacterizerOptions characterizerOptions(const CharacterizerFlags& flags, const std::string& character);
// --amplitude: "auto" -> 0 (the model's calibration), "off" -> 1, or a gain from 0.25 to 4.
double parseAmplitudeGain(const std::string& value);
// --style-strength: "auto" -> kStyleStrengthAuto (the character's own, recorded in the model), or 0 to 3.
double parseStyleStrength(const std::string& value);
// --foot-contacts: "output", "source" or "either".
FootContacts parseFootContactsFlag(const std::string& value);
RootScaling parseRootFlag(const std::string& value);  // --root
inline constexpr const char* kRootFlagHelp =
    "Root motion: feet (the output's planted foot carries the body; as ratio in the air), ratio (paper), clamped (reference) or none";
// --stride-gain (CharacterizerOptions::stride_gain): "auto" -> 0 (the model's calibration), "off"
// -> 1, or a gain from 0.25 to 4; fails naming the flag.
double parseStrideGain(const std::string& value);
inline constexpr const char* kStrideGainFlagHelp =
    "Scale the legs' movement about their running mean pose (the stride the planted feet carry the body with): auto (the "
    "character's gain calibrated in the model, 'mocha model calibrate'; none: 1), off, or a gain from 0.25 to 4";
// The shipped model (models/mocha-cpu.mocha, installed or in the checkout); fails when missing.
std::string defaultModel();

}  // namespace mocha::cli
