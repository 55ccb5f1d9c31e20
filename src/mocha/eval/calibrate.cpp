#include "mocha/eval/calibrate.h"

#include <algorithm>
#include <cmath>
#include <memory>
#include <nlohmann/json.hpp>
#include <set>

#include "mocha/core/error.h"
#include "mocha/core/motion_ops.h"
#include "mocha/data/progress.h"
#include "mocha/eval/evaluate.h"
#include "mocha/eval/metrics.h"

namespace mocha::eval {

namespace {

constexpr double kMinGain = 0.25, kMaxGain = 4.0;
// d log(amplitude) / d log(gain) assumed for the first step (measured on the shipped model:
// gain 0.5 takes `elderly` 1.56 -> 0.97, 1.7 takes `active` 0.71 -> 1.18), and the least slope a
// secant step may take (the spread rises with the gain).
constexpr double kFirstSlope = 0.7, kMinSlope = 0.2;

// Unmirrored training-split entries, one per clip, that `keep` accepts.
template <class Keep>
std::vector<int> trainingClips(const DatasetCache& cache, Keep keep) {
  std::vector<int> out;
  std::set<std::string> seen;
  for (int e = 0; e < int(cache.entries.size()); ++e) {
    const CacheEntry& en = cache.entries[e];
    if (en.mirrored || en.clip.split != Split::Train || en.frames.frames < cache.features.window || !keep(en)) continue;
    if (seen.insert(en.clip.path).second) out.push_back(e);
  }
  return out;
}

}  // namespace

std::vector<AmplitudeCalibration> calibrateAmplitude(const DatasetCache& cache, const ModelBundle& bundle,
                                                     const AmplitudeCalibrationOptions& opt) {
  if (opt.max_clips < 1) fail("calibrate: max_clips must be at least 1");
  if (opt.iterations < 1) fail("calibrate: iterations must be at least 1");
  if (!(opt.tolerance > 0)) fail("calibrate: the tolerance must be positive");
  if (cache.map.joints() != bundle.skeletonMap().joints())
    fail("calibrate: the dataset cache's skeleton has " + std::to_string(cache.map.joints()) + " joints, the model's " +
         std::to_string(bundle.skeletonMap().joints()));
  if (opt.methods.empty()) fail("calibrate: no method to fit a gain for (ncm, nn)");
  for (MatchMethod m : opt.methods)
    if (m == MatchMethod::Oracle) fail("calibrate: the oracle takes no calibration (ncm and nn do)");
  for (const auto& [m, s] : opt.style_strength) {
    if (m == MatchMethod::Oracle) fail("calibrate: the oracle takes no style strength (ncm and nn do)");
    if (!(s >= 0 && s <= 3)) fail(std::string("calibrate: the style strength for ") + matchMethodName(m) + " must be 0 to 3");
  }
  std::vector<std::string> characters = opt.characters;
  if (characters.empty())
    for (const Character& c : cache.characters)
      if (bundle.characters.count(c.name)) characters.push_back(c.name);
  if (characters.empty()) fail("calibrate: the model holds none of the dataset cache's characters");
  const int T = cache.features.window;
  // The amplitude gain leaves the legs as they are: so does its fit; the stride gain's sees only them.
  const std::vector<char> legs = cache.map.legJoints();
  std::vector<char> not_legs = legs;
  for (char& j : not_legs) j = !j;
  std::vector<int> sources = trainingClips(cache, [&](const CacheEntry& en) { return en.clip.style == opt.source_style; });
  if (sources.empty()) fail("calibrate: the dataset cache has no training-split clips of style '" + opt.source_style + "'");
  if (int(sources.size()) > opt.max_clips) {
    std::vector<int> kept;
    for (int i = 0; i < opt.max_clips; ++i) kept.push_back(sources[size_t(i) * sources.size() / size_t(opt.max_clips)]);
    sources = kept;
  }
  std::vector<Motion> source_motions;
  for (int e : sources) source_motions.push_back(motionFromClipFrames(cache.entries[e].frames, cache.map.skeleton));

  // One gain's secant search on log gain against log amplitude (the amplitude over the real's).
  struct Search {
    double g0 = 1.0, a0 = 1.0, slope = kFirstSlope, best_error = 0;
    double gain = 1.0, before = 0, after = 0;
    bool done = false;
    void start(double a) {
      a0 = before = after = a;
      best_error = std::abs(std::log(a));
    }
    double next(double tolerance) {  // the gain to try next; `done` when there is none
      if (std::abs(after - 1.0) <= tolerance) done = true;
      const double g1 = std::clamp(g0 * std::exp(-std::log(a0) / slope), kMinGain, kMaxGain);
      if (std::abs(std::log(g1 / g0)) < 1e-4) done = true;  // at a bound
      return done ? gain : g1;
    }
    void measured(double g1, double a1) {
      if (std::abs(std::log(a1)) < best_error) {
        best_error = std::abs(std::log(a1));
        gain = g1;
        after = a1;
      }
      slope = std::max(kMinSlope, (std::log(a1) - std::log(a0)) / std::log(g1 / g0));
      g0 = g1;
      a0 = a1;
    }
  };

  ProgressBar bar("calibrate", (long long)(characters.size() * opt.methods.size()) * opt.iterations * (long long)sources.size(), opt.progress);
  std::vector<AmplitudeCalibration> out;
  for (const std::string& name : characters) {
    if (!bundle.characters.count(name)) fail("calibrate: the model has no character '" + name + "'");
    // The character's liveliness: the mean spread of its own training clips, the legs' apart.
    double real = 0, real_legs = 0;
    int real_count = 0;
    for (int e : trainingClips(cache, [&](const CacheEntry& en) { return en.character == name; })) {
      const Motion m = motionFromClipFrames(cache.entries[e].frames, cache.map.skeleton);
      real += rotationSpread(m, T, opt.window_stride, &legs);
      real_legs += rotationSpread(m, T, opt.window_stride, &not_legs);
      ++real_count;
    }
    if (real_count == 0 || !(real > 0)) fail("calibrate: the dataset cache has no training-split clips of character '" + name + "'");
    if (opt.strides && !(real_legs > 0)) fail("calibrate: character '" + name + "': its training clips' legs do not move");
    real /= real_count;
    real_legs /= real_count;
    for (MatchMethod method : opt.methods) {
      const auto named = opt.style_strength.find(method);
      const double strength = named != opt.style_strength.end() ? named->second : calibratedStyleStrength(bundle.characters.at(name), method);
      // The output's amplitudes under the gains: their mean spreads over the sources, over the real's.
      auto amplitudes = [&](double gain, double stride) {
        CharacterizerOptions co;
        co.character = name;
        co.method = method;
        co.seed = opt.seed;
        co.smoothing = opt.smoothing;
        co.foot_ik = opt.foot_ik;
        co.stream_fps = cache.features.fps;
        co.amplitude_gain = gain;
        co.stride_gain = stride;
        co.style_strength = strength;
        Characterizer ch(bundle, co);
        double sum = 0, sum_legs = 0;
        for (const Motion& src : source_motions) {
          const Motion m = ch.run(src);
          sum += rotationSpread(m, T, opt.window_stride, &legs);
          if (opt.strides) sum_legs += rotationSpread(m, T, opt.window_stride, &not_legs);
          bar.add(1);
        }
        const double n = double(source_motions.size());
        return std::pair{sum / n / real, opt.strides ? sum_legs / n / real_legs : 1.0};
      };
      Search upper, lower;
      lower.done = !opt.strides;
      const auto [a0, l0] = amplitudes(1.0, 1.0);
      upper.start(a0);
      lower.start(l0);
      int characterizations = 1;
      while (characterizations < opt.iterations) {
        const double g1 = upper.done ? upper.gain : upper.next(opt.tolerance);
        const double s1 = lower.done ? lower.gain : lower.next(opt.tolerance);
        if (upper.done && lower.done) break;
        const auto [a1, l1] = amplitudes(g1, s1);
        ++characterizations;
        if (!upper.done) upper.measured(g1, a1);
        if (!lower.done) lower.measured(s1, l1);
      }
      AmplitudeCalibration fit;
      fit.character = name;
      fit.method = method;
      fit.style_strength = strength;
      fit.sources = int(sources.size());
      fit.gain = upper.gain;
      fit.before = upper.before;
      fit.after = upper.after;
      fit.stride_fitted = opt.strides;
      if (opt.strides) {
        fit.stride_gain = lower.gain;
        fit.stride_before = lower.before;
        fit.stride_after = lower.after;
      }
      fit.characterizations = characterizations;
      bar.add((long long)(opt.iterations - fit.characterizations) * (long long)sources.size());
      out.push_back(fit);
    }
  }
  bar.finish();
  return out;
}

void storeAmplitudeGains(ModelBundle& bundle, const std::vector<AmplitudeCalibration>& fits, const std::string& data) {
  using json = nlohmann::json;
  for (const AmplitudeCalibration& f : fits) {
    auto it = bundle.characters.find(f.character);
    if (it == bundle.characters.end()) fail("calibrate: the model has no character '" + f.character + "'");
    json j = json::parse(it->second, nullptr, false);
    if (j.is_discarded() || !j.is_object()) fail("calibrate: character '" + f.character + "': its metadata is not a JSON object");
    const char* method = matchMethodName(f.method);
    if (!j.contains("amplitude_gain") || !j["amplitude_gain"].is_object()) j["amplitude_gain"] = json::object();
    if (!j.contains("amplitude_calibration") || !j["amplitude_calibration"].is_object()) j["amplitude_calibration"] = json::object();
    if (!j.contains("style_strength") || !j["style_strength"].is_object()) j["style_strength"] = json::object();
    j["amplitude_gain"][method] = f.gain;
    j["style_strength"][method] = f.style_strength;
    json record = {{"data", data},
                   {"sources", f.sources},
                   {"amplitude_before", f.before},
                   {"amplitude_after", f.after},
                   {"characterizations", f.characterizations}};
    if (f.stride_fitted) {
      if (!j.contains("stride_gain") || !j["stride_gain"].is_object()) j["stride_gain"] = json::object();
      j["stride_gain"][method] = f.stride_gain;
      record["legs_before"] = f.stride_before;
      record["legs_after"] = f.stride_after;
    }
    j["amplitude_calibration"][method] = record;
    it->second = j.dump();
  }
}

}  // namespace mocha::eval
