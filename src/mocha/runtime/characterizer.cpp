#include "mocha/runtime/characterizer.h"

#include <torch/torch.h>

#include <ATen/CPUGeneratorImpl.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <deque>
#include <map>
#include <thread>
#include <nlohmann/json.hpp>

#include "mocha/core/error.h"
#include "mocha/core/features.h"
#include "mocha/core/file.h"
#include "mocha/core/foot_ik.h"
#include "mocha/core/pose_filter.h"
#include "mocha/format/network_motion.h"
#include "mocha/nn/character_model.h"
#include "mocha/nn/generator.h"
#include "mocha/nn/serialize.h"
#include "mocha/nn/packed.h"

namespace mocha {

using torch::indexing::Slice;

const char* precisionName(Precision p) {
  switch (p) {
    case Precision::Float32: return "fp32";
    case Precision::BFloat16Products: return "bf16-products";
    case Precision::BFloat16: return "bf16";
  }
  return "?";
}

namespace {
// The value of `all` whose name() is `name`.
template <typename E, size_t N>
bool parseByName(const std::string& name, const E (&all)[N], const char* (*nameOf)(E), E& out) {
  for (E e : all)
    if (name == nameOf(e)) {
      out = e;
      return true;
    }
  return false;
}
}  // namespace

bool parsePrecision(const std::string& name, Precision& out) {
  static const Precision all[] = {Precision::Float32, Precision::BFloat16Products, Precision::BFloat16};
  return parseByName(name, all, precisionName, out);
}

const char* matchMethodName(MatchMethod m) {
  switch (m) {
    case MatchMethod::Ncm: return "ncm";
    case MatchMethod::NearestNeighbour: return "nn";
    case MatchMethod::Oracle: return "oracle";
  }
  return "?";
}

bool parseMatchMethod(const std::string& name, MatchMethod& out) {
  static const MatchMethod all[] = {MatchMethod::Ncm, MatchMethod::NearestNeighbour, MatchMethod::Oracle};
  return parseByName(name, all, matchMethodName, out);
}

const char* rootScalingName(RootScaling r) {
  switch (r) {
    case RootScaling::Ratio: return "ratio";
    case RootScaling::ClampedRatio: return "clamped";
    case RootScaling::None: return "none";
    case RootScaling::Feet: return "feet";
  }
  return "?";
}

bool parseRootScaling(const std::string& name, RootScaling& out) {
  static const RootScaling all[] = {RootScaling::Ratio, RootScaling::ClampedRatio, RootScaling::None, RootScaling::Feet};
  return parseByName(name, all, rootScalingName, out);
}

namespace {

// Both bfloat16 precisions need oneDNN's bfloat16 products (the whole-network form for its
// attention): refuse them by name where this CPU has none.
void requirePrecision(Precision p) {
  if (p == Precision::Float32) return;
  const nn::BFloat16Capability& cap = nn::bfloat16Capability();
  if (cap.support == nn::BFloat16Support::None)
    fail(std::string("precision ") + precisionName(p) + ": this CPU cannot run bfloat16 matrix products (oneDNN's instruction set here: " +
         cap.isa + "; they need AVX-512, and are faster than fp32 only with AVX512-BF16 or AMX); use fp32");
}

}  // namespace

std::string precisionNote(Precision p) {
  if (p == Precision::Float32) return "";
  const nn::BFloat16Capability& cap = nn::bfloat16Capability();
  if (cap.support != nn::BFloat16Support::Emulated) return "";
  return std::string(precisionName(p)) + ": this CPU has no bfloat16 units (oneDNN's instruction set here: " + cap.isa +
         "), so its bfloat16 products are emulated and slower than fp32";
}

void setRuntimeThreads(int n) { at::set_num_threads(n > 0 ? n : int(std::max(1u, std::thread::hardware_concurrency()))); }

std::vector<CharacterInfo> listCharacters(const ModelBundle& bundle) {
  std::vector<CharacterInfo> out;
  for (const auto& [name, meta] : bundle.characters) {
    CharacterInfo c;
    c.name = name;
    try {
      auto j = nlohmann::json::parse(meta);
      c.description = j.value("description", "");
      c.skeleton = Skeleton::fromJson(j.at("skeleton").dump(), "character '" + name + "' (skeleton)");
      c.metadata_json = meta;
      if (j.contains("clips")) {
        const auto& cl = j["clips"];
        c.source_clips = cl.value("dataset", "") + " / " + cl.value("style", "");
        if (cl.contains("contents") && !cl["contents"].empty()) c.source_clips += " (" + std::to_string(cl["contents"].size()) + " contents)";
      }
      if (j.contains("proportions")) {
        const auto& p = j["proportions"];
        auto factor = [](double f) { return " x" + std::to_string(f).substr(0, 4); };
        const double g = p.value("global", 1.0);
        if (g != 1.0) c.proportions = "global" + factor(g);
        if (p.contains("joints"))
          for (const auto& [joint, f] : p["joints"].items()) c.proportions += (c.proportions.empty() ? "" : ", ") + joint + factor(f.get<double>());
      }
    } catch (const nlohmann::json::exception& e) {
      fail("character '" + name + "': bad metadata (" + e.what() + ")");
    }
    out.push_back(std::move(c));
  }
  return out;
}

struct Characterizer::Impl {
  CharacterizerOptions opt;
  FeatureOptions features;
  SkeletonMap map;
  nn::Generator generator{nullptr};
  nn::CharacterModel character;
  torch::Tensor x_mean, x_std, y_mean, y_std;  // (J, 15)
  torch::Tensor search_keys;                   // (K, N * C)
  torch::Tensor search_norms;                  // (K): their squared norms
  at::Generator gen;
  int T = 60, J = 0;
  double stream_fps = 60;  // poses arrive at this rate
  double spacing = 1;      // stream frames per model frame (stream_fps / the model's fps)
  std::unique_ptr<CausalReferenceFrame> reference;
  std::unique_ptr<FootIk> foot_ik;
  std::unique_ptr<PlantedRoot> planted_root;  // RootScaling::Feet
  std::vector<int> toe_chains[2];             // each toe's chain from the hips' child down to the toe (poseToe)
  std::unique_ptr<PoseFilter> smoother;
  double amplitude_gain = 1.0;  // CharacterizerOptions::amplitude_gain, or the bundle's calibration
  double stride_gain = 1.0;     // CharacterizerOptions::stride_gain, or the bundle's calibration
  std::unique_ptr<AmplitudeGain> amplitude, stride;  // the gain on all but the legs, and on the legs

  // Stream state.
  struct Frame {
    std::vector<Vec3f> pos;  // bones = J + 1 (bone 0 the reference frame, bone 1 the hips relative to it)
    std::vector<Quatf> rot;
  };
  std::deque<Frame> stream;   // the stream's newest frames (the window's span), newest last
  ClipFrames clip;            // the window's frames at the model's rate, ending at the newest pose
  WindowFeatures window;
  torch::Tensor z_cha;        // (1, N, C) the character feature of the newest model frame
  int64_t ticks = 0;          // model frames the character feature has advanced since reset()
  bool started = false;
  Vec3 out_root_pos, last_src_root_pos, source_step;
  std::deque<std::array<Vec3, 2>> toe_track;
  double flight_lift = 0, source_ground = 1e9, airborne = 0;  // followFlight: the lift, the source's floor, its time in the air
  double both_stood = 1e9;  // followFlight: how long ago both the source's toes stood (s)
  bool jumping = false;     // followFlight: in a flight that left from both feet, until a toe stands
  double legs_ratio = 1;                                       // the character's legs over the model's
  double toe_floor = kDefaultFootHeight;  // the lowest a toe goes on the character's legs (FootIkOptions::foot_height)
  double flight_keep = 0;                 // the flight lift's easing per stream frame (setRate)
  Quat out_root_rot;
  std::vector<Vec3> gpos;
  std::vector<Quat> grot;
  std::vector<Vec3> velocities;  // the newest frame's angular velocities (smoothing)
  Motion fk_scratch;
  ClipFrames oracle_clip;       // MatchMethod::Oracle: the character's motion
  WindowFeatures oracle_window;
  int64_t pushed = 0;           // frames since reset()
  uint64_t model_key = 0;       // the stage-1 weights and their number format (pushBatch)
  uint64_t character_key = 0;   // the matcher's weights, with model_key and `deterministic`
  // networks_at_model_rate: the last network output (J x 15, denormalised), its root ratio, the
  // model frame it was for and the pushes since.
  std::vector<float> last_newest;
  double last_ratio = 1.0;
  int64_t network_frames = -1, since_network = 0;

  Impl(const ModelBundle& b, const CharacterizerOptions& o) : opt(o) {
    requirePrecision(o.precision);
    auto it = b.characters.find(o.character);
    // The oracle needs no matcher: with a model that has no such character (a stage-1 model), the
    // oracle motion's skeleton is the output's.
    const bool oracle_only = o.method == MatchMethod::Oracle && it == b.characters.end();
    if (it == b.characters.end() && !oracle_only) {
      std::string names;
      for (const auto& [n, m] : b.characters) names += (names.empty() ? "" : ", ") + n;
      fail("unknown character '" + o.character + "'; this model has " + (names.empty() ? "no characters (train one with 'mocha train stage2')" : names));
    }
    features = b.features;
    map = b.skeletonMap();
    T = features.window;
    J = map.joints();
    generator = nn::loadGenerator(b, "model");
    const std::string& weights = b.sections.at("generator");  // loadGenerator has checked it is there
    model_key = fnv1a(weights.data(), weights.size(), uint64_t(o.precision) * 3 + (o.packed_products ? 1 : 0) + 1);
    const nn::GeneratorOptions& gopt = generator->options;
    if (opt.method == MatchMethod::Oracle) {
      if (!opt.oracle || opt.oracle->joints() != J || opt.oracle->frames < 1)
        fail("characterize: the oracle method needs a motion of " + std::to_string(J) + " joints (CharacterizerOptions::oracle)");
      oracle_clip = buildClipFrames(*opt.oracle, map, features);
    }
    if (oracle_only) {
      character.name = o.character;
      character.skeleton = opt.oracle->skeleton;
    } else {
      const std::string& section = b.sections.at("character/" + o.character);
      character = nn::CharacterModel::fromBundle(o.character, it->second, section, "model");
      character_key = fnv1a(section.data(), section.size(), model_key + (o.deterministic ? 1 : 2));
      if (character.ncm_options.channels != gopt.channels || character.ncm_options.tokens != gopt.tokens())
        fail("model: character '" + o.character + "' was trained for another network size");
      if (character.skeleton.size() != J) fail("model: character '" + o.character + "' has a skeleton of another size");
    }
    if (o.style_strength == kStyleStrengthAuto) {
      opt.style_strength = oracle_only || o.method == MatchMethod::Oracle ? 1.0 : calibratedStyleStrength(it->second, o.method);
    } else if (!(o.style_strength >= 0 && o.style_strength <= 3)) {
      fail("characterize: style strength " + std::to_string(o.style_strength) + " is out of range (0 to 3, or auto)");
    }
    {
      const double model_legs = legLength(b.skeleton, map), legs = legLength(character.skeleton, map);
      legs_ratio = model_legs > 1e-9 && legs > 1e-9 ? legs / model_legs : 1.0;
    }
    // The lowest a toe goes: the model's floor (its toe joint on a flat foot) on the character's legs.
    if (std::isnan(opt.foot.foot_height)) {
      const double floor = modelFloor(b);
      if (std::isfinite(floor)) opt.foot.foot_height = floor * legs_ratio;
    }
    if (!(std::isfinite(o.flight_height) && o.flight_height <= 1)) fail("characterize: flight height must be at most 1 m (negative: off)");
    if (!(o.flight_time >= 0 && o.flight_time <= 2)) fail("characterize: flight time must be 0 to 2 s");
    if (!(o.flight_halflife >= 0 && o.flight_halflife <= 1)) fail("characterize: flight half-life must be 0 to 1 s");
    if (!(std::isfinite(o.flight_takeoff) && o.flight_takeoff <= 2)) fail("characterize: flight take-off must be at most 2 s (negative: off)");
    if (o.amplitude_gain != 0) {
      amplitude_gain = o.amplitude_gain;
    } else if (!oracle_only && o.method != MatchMethod::Oracle) {
      amplitude_gain = calibratedAmplitudeGain(it->second, o.method);
    }
    if (o.stride_gain != 0) {
      if (!(o.stride_gain >= 0.25 && o.stride_gain <= 4))
        fail("characterize: stride gain " + std::to_string(o.stride_gain) + " is out of range (0.25 to 4; 1: off; 0: the model's calibration)");
      stride_gain = o.stride_gain;
    } else if (!oracle_only && o.method != MatchMethod::Oracle && o.root == RootScaling::Feet) {
      // Only where the planted feet carry the root: under the source's root a longer stride slides.
      stride_gain = calibratedStrideGain(it->second, o.method);
    }
    x_mean = nn::jointStats(b.stats.x_mean, J);
    x_std = nn::jointStats(b.stats.x_std, J);
    y_mean = nn::jointStats(b.stats.y_mean, J);
    y_std = nn::jointStats(b.stats.y_std, J);
    if (!oracle_only) {
      torch::NoGradGuard ng;
      if (!opt.database.empty()) {
        character.database_z = encodeDatabase();
        character.database_action = torch::full({character.database_z.size(0)}, -1, torch::kInt64);
      }
      search_keys = character.norm.normSearch(generator->context(character.database_z)).reshape({character.database_z.size(0), -1});
      search_norms = nn::squaredRowNorms(search_keys);
    }
    if (opt.precision == Precision::BFloat16) {
      // Converted after loading; frozen constants recomputed in the new format (bfloat16 weights
      // are not packed: libtorch's bfloat16 products).
      generator->to(torch::kBFloat16);
      generator->freeze();
      if (character.ncm) {
        character.ncm->to(torch::kBFloat16);
        character.ncm->freeze();
      }
    } else if (opt.precision == Precision::BFloat16Products || !opt.packed_products) {
      // Loaded with packed float32 products; packed again for bfloat16, or dropped.
      const auto products = !opt.packed_products ? nn::Products::Libtorch : nn::Products::PackedBFloat16;
      generator->freeze(products);
      if (character.ncm) character.ncm->freeze(products);
    }
    setRate(o.stream_fps);
    for (int s = 0; s < 2; ++s) {
      for (int j = s == 0 ? map.left_toe : map.right_toe; j > 0; j = map.skeleton.parents[j]) toe_chains[s].push_back(j);
      std::reverse(toe_chains[s].begin(), toe_chains[s].end());
    }
    fk_scratch.skeleton = map.skeleton;
    fk_scratch.resize(1);
    clip.bones = J + 1;
    clip.fps = features.fps;
    clip.parents.resize(J + 1);
    clip.parents[0] = -1;
    for (int j = 0; j < J; ++j) clip.parents[j + 1] = map.skeleton.parents[j] + 1;
  }

  // The stream's rate (0: the model's) and what depends on it; then reset().
  void setRate(double fps) {
    if (fps != 0 && !(fps >= 1 && fps <= 1000))
      fail("characterize: stream rate " + std::to_string(fps) + " Hz is out of range (1 to 1000 Hz, or 0 for the model's " +
           std::to_string(features.fps) + ")");
    opt.stream_fps = fps;
    stream_fps = fps > 0 ? fps : features.fps;
    spacing = stream_fps / features.fps;
    reference = std::make_unique<CausalReferenceFrame>(map, features.reference, stream_fps);
    foot_ik.reset();
    if (opt.foot_ik) foot_ik = std::make_unique<FootIk>(map, opt.foot, stream_fps);
    planted_root.reset();
    toe_floor = std::isfinite(opt.foot.foot_height) ? opt.foot.foot_height : kDefaultFootHeight;
    flight_keep = std::exp(-std::log(2.0) / (std::max(opt.flight_halflife, 1e-6) * stream_fps));
    if (opt.root == RootScaling::Feet) {
      PlantedRootOptions po = opt.planted;
      po.floor = toe_floor;
      planted_root = std::make_unique<PlantedRoot>(po, stream_fps);
    }
    smoother = std::make_unique<PoseFilter>(opt.smoothing, stream_fps);
    AmplitudeGainOptions ao;
    ao.gain = amplitude_gain;
    amplitude = std::make_unique<AmplitudeGain>(ao, stream_fps, map.legJoints());
    std::vector<char> not_legs = map.legJoints();  // CharacterizerOptions::stride_gain: the legs only
    for (char& j : not_legs) j = !j;
    AmplitudeGainOptions so;
    so.gain = stride_gain;
    stride = std::make_unique<AmplitudeGain>(so, stream_fps, not_legs);
    reset();
  }

  // CharacterizerOptions::database's windows, encoded: (K, N, C).
  torch::Tensor encodeDatabase() {
    if (opt.database_stride < 1) fail("characterize: database_stride must be at least 1");
    std::vector<torch::Tensor> parts;
    std::vector<float> batch;
    int64_t in_batch = 0;
    const size_t per_window = size_t(T) * J * kJointChannels;
    auto flush = [&] {
      if (!in_batch) return;
      auto x = torch::from_blob(batch.data(), {in_batch, T, J, kJointChannels}, torch::kFloat32);
      parts.push_back(generator->encode((x - x_mean) / x_std).clone());
      batch.clear();
      in_batch = 0;
    };
    WindowFeatures w;
    for (size_t i = 0; i < opt.database.size(); ++i) {
      const Motion& m = *opt.database[i];
      if (m.joints() != J || m.frames < 1) fail("characterize: database motion " + std::to_string(i) + " does not have " + std::to_string(J) + " joints");
      if (std::abs(m.fps() - features.fps) > 1e-4 * features.fps)
        fail("characterize: database motion " + std::to_string(i) + " is at " + std::to_string(m.fps()) + " fps, the model's rate is " +
             std::to_string(features.fps));
      const ClipFrames c = buildClipFrames(m, map, features);
      // Windows ending every `stride` frames; a motion shorter than T gives one, padded.
      for (int end = std::min(T, m.frames) - 1; end < m.frames; end += opt.database_stride) {
        computeWindow(c, end, T, w);
        batch.insert(batch.end(), w.X.begin(), w.X.begin() + std::ptrdiff_t(per_window));
        if (++in_batch == 256) flush();
      }
    }
    flush();
    return torch::cat(parts);
  }

  void reset() {
    stream.clear();
    toe_track.clear();
    flight_lift = 0;
    source_ground = 1e9;
    airborne = 0;
    both_stood = 1e9;
    jumping = false;
    reference->reset();
    if (foot_ik) foot_ik->reset();
    if (planted_root) planted_root->reset();
    smoother->reset();
    amplitude->reset();
    stride->reset();
    started = false;
    pushed = 0;
    ticks = 0;
    network_frames = -1;
    since_network = 0;
    z_cha = torch::Tensor();
    gen = at::make_generator<at::CPUGeneratorImpl>(opt.seed);
  }

  // One source pose in, its characterized pose out (the steps of the header's comment), as the
  // phases a batch of streams shares (pushBatch): prepare, the networks, finish.
  Pose push(const Pose& src) {
    const Prepared pr = prepare(src);
    if (!pr.networks) return extrapolate(pr);
    c10::InferenceMode inference;  // no autograd bookkeeping at all
    auto z_src = generator->encode(net(normalizedWindow()));
    advanceCharacterFeature(generator->context(z_src), pr.model_frames);  // 3.
    // 4. Characterize. Only the newest frame of the output window is kept, and only it is
    // computed, with the hips over the window when the root motion is scaled by their speed.
    const nn::HeadOutput head = generator->newestFrame(z_src, net(decoded(z_src)), trackJoint());
    return finish(head, 0, pr);
  }

  struct Prepared {
    Vec3 rp;
    Quat rq;
    int64_t model_frames = 0;
    bool networks = true;  // false: a pose between model frames, extrapolated (networks_at_model_rate)
  };

  // 1.-2. The pose onto the stream, the window's features (where the networks run).
  Prepared prepare(const Pose& src) {
    checkSource(src);
    Prepared pr;
    appendToStream(src, pr.rp, pr.rq);                                                   // 1.
    pr.model_frames = int64_t(std::floor(double(pushed) / spacing + 1e-9)) + 1;  // model instants since the first pose
    pr.networks = !(opt.networks_at_model_rate && started && pr.model_frames == network_frames);
    if (pr.networks) buildWindow(pr.model_frames);                                       // 2.
    return pr;
  }

  // A pose between model frames (networks_at_model_rate): the last network pose, each joint
  // turned on by its own angular velocity for the time since, the hips where the network put
  // them relative to the root, the root moved by the source's displacement at the last ratio.
  Pose extrapolate(const Prepared& pr) {
    ++since_network;
    const double dt = double(since_network) / stream_fps;
    const float* newest = last_newest.data();
    Pose out = decodePose(newest);
    for (int j = 1; j < J; ++j) {
      const float* w = newest + size_t(j) * kJointChannels + 12;
      out.rotations[j] = normalize(fromRotationVector(Vec3{w[0], w[1], w[2]} * dt) * out.rotations[j]);
    }
    placeRoot(out, newest, last_ratio, pr.rp, pr.rq);
    finishPose(out, newest);
    ++pushed;
    return out;
  }

  torch::Tensor normalizedWindow() const {
    auto x = torch::from_blob(const_cast<float*>(window.X.data()), {1, T, J, kJointChannels}, torch::kFloat32);
    return (x - x_mean) / x_std;
  }

  int trackJoint() const { return opt.root != RootScaling::None ? 0 : -1; }
  void validate(const Pose& src) const { checkSource(src); }

  // 4.-6. Row `row` of the networks' output: the pose, its root, smoothing and foot IK.
  Pose finish(const nn::HeadOutput& head, int64_t row, const Prepared& pr) {
    auto y = (head.newest[row].to(torch::kFloat32) * y_std + y_mean).contiguous();  // (J, 15)
    const float* newest = y.data_ptr<float>();
    Pose out = decodePose(newest);
    last_ratio = rootRatio(head, row, pr.model_frames);
    placeRoot(out, newest, last_ratio, pr.rp, pr.rq);                              // 5.
    finishPose(out, newest);                                                       // 5.-6.
    if (opt.networks_at_model_rate) {
      last_newest.assign(newest, newest + size_t(J) * kJointChannels);
      network_frames = pr.model_frames;
      since_network = 0;
    }
    started = true;
    ++pushed;
    return out;
  }

  // The character feature the characterizer decodes (CharacterizerOptions::style_strength).
  torch::Tensor decoded(const torch::Tensor& z_src) const {
    if (opt.style_strength == 1) return z_cha;
    const torch::Tensor s = z_src.to(torch::kFloat32);
    return s + opt.style_strength * (z_cha - s);
  }

  // Torch tensors in the networks' number format.
  torch::Tensor net(const torch::Tensor& t) const { return opt.precision == Precision::BFloat16 ? t.to(torch::kBFloat16) : t; }

  // Whether this push's character feature is one step of the matcher (the usual case: at or
  // above the model's rate, after the first frame), which a batch can share.
  bool oneMatcherStep(int64_t model_frames) const {
    return opt.method == MatchMethod::Ncm && ticks + 1 == model_frames && !(ticks == 0 && character.ncm_options.autoregressive);
  }
  // The matcher's condition for the context `cnt` (1, N, C).
  torch::Tensor matcherCondition(const torch::Tensor& cnt) const {
    auto c = character.norm.normSource(cnt.to(torch::kFloat32));
    if (character.ncm_options.autoregressive) c = torch::cat({c, character.norm.normZ(z_cha)}, 1);  // conditioned on the previous model frame's
    return c;
  }

  // 3. The character feature, advanced once per model frame that has begun since the last push
  // (at the model's rate: once per push; from a faster stream, not at every push).
  void advanceCharacterFeature(const torch::Tensor& cnt, int64_t model_frames) {
    const bool ar = character.ncm_options.autoregressive;
    for (; ticks < model_frames; ++ticks) {
      if (opt.method == MatchMethod::Oracle) {
        computeWindow(oracle_clip, int(ticks % oracle_clip.frames), T, oracle_window);
        auto xo = torch::from_blob(oracle_window.X.data(), {1, T, J, kJointChannels}, torch::kFloat32);
        z_cha = generator->encode(net((xo - x_mean) / x_std)).to(torch::kFloat32);
      } else if (opt.method == MatchMethod::NearestNeighbour || (ticks == 0 && ar)) {
        const int64_t k = nn::nearestRows(search_keys, search_norms, character.norm.normSearch(cnt).reshape({1, -1}))[0].item<int64_t>();
        z_cha = character.database_z.index({Slice(k, k + 1)});
      } else {
        z_cha = character.norm.denormZ(character.ncm->sample(net(matcherCondition(cnt)), opt.deterministic, &gen).to(torch::kFloat32));
      }
    }
  }

 private:
  void checkSource(const Pose& src) const {
    if (int(src.rotations.size()) != J || int(src.positions.size()) != J)
      fail("characterize: a pose needs " + std::to_string(J) + " joints, got " + std::to_string(src.rotations.size()) + " rotations and " +
           std::to_string(src.positions.size()) + " positions");
    for (int j = 0; j < J; ++j) {
      const Quat& q = src.rotations[j];
      const Vec3& p = src.positions[j];
      if (!std::isfinite(q.w + q.x + q.y + q.z + p.x + p.y + p.z) || dot(q, q) < 1e-12)
        fail("characterize: joint " + map.skeleton.names[j] + " has a non-finite or zero value");
    }
  }

  // 1. The global pose and the reference frame (rp, rq); the frame in the clip layout (bone 0 the
  // reference frame, bone 1 the hips relative to it) onto the stream.
  void appendToStream(const Pose& src, Vec3& rp, Quat& rq) {
    for (int j = 0; j < J; ++j) {
      fk_scratch.rotation(0, j) = normalize(src.rotations[j]);
      fk_scratch.position(0, j) = src.positions[j];
    }
    forwardKinematics(fk_scratch, 0, gpos, grot);
    reference->push(gpos, rp, rq);
    Frame fr;
    fr.pos.resize(J + 1);
    fr.rot.resize(J + 1);
    const Quat inv = rq.conjugate();
    fr.pos[0] = Vec3f(rp);
    fr.rot[0] = Quatf(rq);
    fr.pos[1] = Vec3f(inv.rotate(fk_scratch.position(0, 0) - rp));
    fr.rot[1] = Quatf(normalize(inv * fk_scratch.rotation(0, 0)));
    for (int j = 1; j < J; ++j) {
      fr.pos[j + 1] = Vec3f(fk_scratch.position(0, j));
      fr.rot[j + 1] = Quatf(fk_scratch.rotation(0, j));
    }
    stream.push_back(std::move(fr));
    // The window reaches T + 2 model frames back (T + 3 frames: velocities need one more).
    while (double(stream.size()) > std::ceil((T + 2) * spacing) + 2) stream.pop_front();
    toe_track.push_back({gpos[size_t(map.left_toe)], gpos[size_t(map.right_toe)]});  // sourceToeSpeed
    while (toe_track.size() > stream.size()) toe_track.pop_front();
  }

  // 2. Window features of the newest frames at the model's rate (a short clip ending at the
  // newest pose), back to the stream's first pose.
  void buildWindow(int64_t model_frames) {
    const int64_t n = pushed, first = n + 1 - int64_t(stream.size());  // stream.front() is frame `first`
    clip.frames = int(std::min<int64_t>(T + 3, model_frames));
    clip.pos.resize(size_t(clip.frames) * clip.bones);
    clip.rot.resize(size_t(clip.frames) * clip.bones);
    for (int f = 0; f < clip.frames; ++f) {
      // Model frame f is (clip.frames - 1 - f) model frames before the newest pose: stream frame u.
      const double u = double(n) - double(clip.frames - 1 - f) * spacing;
      const int64_t lo = std::clamp<int64_t>(int64_t(std::floor(u + 1e-9)), first, n);
      const double w = lo < n ? u - double(lo) : 0.0;
      const Frame& a = stream[size_t(lo - first)];
      if (w < 1e-6) {
        for (int b = 0; b < clip.bones; ++b) {
          clip.pos[clip.at(f, b)] = a.pos[b];
          clip.rot[clip.at(f, b)] = a.rot[b];
        }
      } else {
        const Frame& c = stream[size_t(lo + 1 - first)];
        for (int b = 0; b < clip.bones; ++b) {
          clip.pos[clip.at(f, b)] = lerp(a.pos[b], c.pos[b], float(w));
          clip.rot[clip.at(f, b)] = Quatf(slerp(Quat(a.rot[b]), Quat(c.rot[b]), w));
        }
      }
    }
    if (clip.frames >= 2) {
      computeClipVelocities(clip);
    } else {
      clip.vel.assign(size_t(clip.bones), {});
      clip.ang.assign(size_t(clip.bones), {});
    }
    clip.contacts.assign(size_t(clip.frames) * 2, 0);
    computeWindow(clip, clip.frames - 1, T, window);
  }

  // 4. The newest output frame's rotations (6D) on the character's skeleton.
  Pose decodePose(const float* newest) const {
    Pose out;
    out.rotations.resize(J);
    out.positions = character.skeleton.offsets;
    for (int j = 0; j < J; ++j) {
      const float* v = newest + size_t(j) * kJointChannels;
      double six[6];
      for (int i = 0; i < 6; ++i) six[i] = v[3 + i];
      out.rotations[j] = quatFromMatrix(matrixFrom6D(six));
    }
    return out;
  }

  // 5. The root's displacement scale: the output hips' mean speed over the source's, over the
  // window's frames the stream has given.
  double rootRatio(const nn::HeadOutput& head, int64_t row, int64_t model_frames) const {
    if (opt.root == RootScaling::None) return 1.0;
    double out_speed = 0, src_speed = 0, ratio = 1.0;
    auto hips = (head.track[row].to(torch::kFloat32) * y_std[0] + y_mean[0]).contiguous();  // (T, 15)
    const float* yp = hips.data_ptr<float>();
    // While the stream is shorter than a window, the rest is the first pose held, where the source
    // stands still and the network's hips do not: a ratio over the whole window sent the first
    // second's root several times too far.
    const int given = int(std::min<int64_t>(T, model_frames));
    for (int t = T - given; t < T; ++t) {
      const float* a = yp + size_t(t) * kJointChannels + 9;
      const float* s = window.Y.data() + size_t(t) * J * kJointChannels + 9;
      out_speed += std::sqrt(double(a[0]) * a[0] + double(a[1]) * a[1] + double(a[2]) * a[2]);
      src_speed += std::sqrt(double(s[0]) * s[0] + double(s[1]) * s[1] + double(s[2]) * s[2]);
    }
    out_speed /= given;
    src_speed /= given;
    if (src_speed >= opt.min_hip_speed) ratio = out_speed / src_speed;
    if (opt.root == RootScaling::ClampedRatio && (ratio > 3.0 || ratio < 0.33)) ratio = 1.0;
    return ratio;
  }

  // 5. Root motion: the source's displacement scaled by `ratio`, the source's rotation; the hips
  // placed from the network's local hips. RootScaling::Feet moves the root again once the pose is
  // smoothed (carryOnFeet).
  void placeRoot(Pose& out, const float* newest, double ratio, const Vec3& rp, const Quat& rq) {
    source_step = started ? (rp - last_src_root_pos) * ratio : Vec3{};
    out_root_rot = rq;
    last_src_root_pos = rp;
    const Vec3 hips = out_root_rot.rotate(Vec3{newest[0], newest[1], newest[2]});
    out.rotations[0] = normalize(out_root_rot * out.rotations[0]);
    if (!started) out_root_pos = rp;  // (reset() has reset planted_root too)
    else out_root_pos = out_root_pos + source_step;
    out.positions[0] = out_root_pos + hips;
  }

  // Toe `side` of `out` (its hips at `hips`): down its chain from the hips' child.
  Vec3 poseToe(const Pose& out, int side, Vec3 hips) const {
    Quat q = out.rotations[0];
    for (int j : toe_chains[side]) {
      hips = hips + q.rotate(out.positions[size_t(j)]);
      q = q * out.rotations[size_t(j)];
    }
    return hips;
  }

  // 5. RootScaling::Feet: the root moves so that the planted foot stays (PlantedRoot), from the
  // toes of the pose as it is shown (smoothed, with the amplitude gain), relative to the root: the
  // raw newest frames of consecutive windows put a toe centimetres apart (at 120 Hz, up to 10 cm),
  // which read as a foot sliding and carried the body in jumps.
  void carryOnFeet(Pose& out) {
    if (!planted_root) return;
    const Vec3 toes[2] = {poseToe(out, 0, out.positions[0] - out_root_pos), poseToe(out, 1, out.positions[0] - out_root_pos)};
    const Vec3 from = out_root_pos - source_step;  // where the root was
    const Vec3 moved = planted_root->step(toes, from, source_step, sourceToeSpeed());
    if (!started) return;
    const Vec3 shift = moved - source_step;
    out_root_pos = out_root_pos + shift;
    out.positions[0] = out.positions[0] + shift;
  }

  // 6. Smoothing with the network's own velocities of this frame: the joints' local angular
  // ones, the hips' in the reference frame (rotated into the world); the amplitude gain; the root
  // on the planted feet of that pose (5.), before its hips are smoothed; foot IK.
  void finishPose(Pose& out, const float* newest) {
    if (smoother->enabled()) {
      velocities.resize(size_t(J));
      for (int j = 0; j < J; ++j) {
        const float* v = newest + size_t(j) * kJointChannels + 12;
        velocities[j] = Vec3{v[0], v[1], v[2]};
      }
      velocities[0] = out_root_rot.rotate(velocities[0]);
      smoother->applyRotations(out.rotations, velocities);
    }
    amplitude->apply(out.rotations);
    stride->apply(out.rotations);
    carryOnFeet(out);
    if (opt.flight_height >= 0) followFlight(out);
    smoother->applyHips(out.positions[0], out_root_rot.rotate(Vec3{newest[9], newest[10], newest[11]}));
    if (foot_ik) lockFeet(out);
  }

  // 5b. CharacterizerOptions::flight_height: the source in a sustained flight (a jump) lifts the
  // body so that the output's lower toe is as high as the source's, on the character's legs.
  void followFlight(Pose& out) {
    if (toe_track.empty()) return;
    const double src_lower = std::min(toe_track.back()[0].y, toe_track.back()[1].y);
    source_ground = std::min(source_ground, src_lower);  // the lowest the source's toes have been
    const double src_air = src_lower - source_ground;
    const bool stood[2] = {sourceToeSpeed(0) < features.contact_speed, sourceToeSpeed(1) < features.contact_speed};
    const bool air = src_air > opt.flight_height;
    // The flight begins, both toes moving (a heel raised in a crouch lifts a toe joint too).
    if (air && airborne == 0) jumping = opt.flight_takeoff >= 0 && both_stood <= opt.flight_takeoff && !stood[0] && !stood[1];
    if (!air && (stood[0] || stood[1])) jumping = false;
    both_stood = stood[0] && stood[1] ? 0.0 : both_stood + 1.0 / stream_fps;
    airborne = air ? airborne + 1.0 / stream_fps : 0.0;
    const double lowest = std::min(poseToe(out, 0, out.positions[0]).y, poseToe(out, 1, out.positions[0]).y) - toe_floor;
    double want = 0;
    if (jumping) want = std::max(0.0, src_air * legs_ratio - lowest);
    else if (airborne >= opt.flight_time) want = std::max(0.0, (src_air - opt.flight_height) * legs_ratio - lowest);
    flight_lift = started ? flight_lift * flight_keep + want * (1 - flight_keep) : 0.0;
    out.positions[0].y += flight_lift;
  }

  // The source's toe's speed at the newest pose (m/s): its world path over the last model frame
  // (a backward difference over the stream's poses; 0 before there are two). Not the window's
  // velocity channel, which at the newest frame is extrapolated: on a 120 Hz mocap run a planted
  // toe read 0.3-0.5 m/s there, against 0.02-0.2 m/s on its path, so neither foot IK's source
  // contacts nor the planted root's gate saw the source stand.
  double sourceToeSpeed(int side) const {
    const int k = std::min(std::max(1, int(std::lround(spacing))), int(toe_track.size()) - 1);
    if (k < 1) return 0.0;
    const Vec3 d = toe_track.back()[size_t(side)] - toe_track[toe_track.size() - 1 - size_t(k)][size_t(side)];
    return length(d) * stream_fps / double(k);
  }
  double sourceToeSpeed() const { return std::min(sourceToeSpeed(0), sourceToeSpeed(1)); }

  // 6. Foot IK (core/foot_ik.h): the source's contacts are its toes' speed at the newest frame
  // (no look-ahead filter); FootIk adds the output's own where FootIkOptions::contacts says.
  void lockFeet(Pose& out) {
    const bool contacts[2] = {sourceToeSpeed(0) < features.contact_speed, sourceToeSpeed(1) < features.contact_speed};
    foot_ik->apply(out.rotations, out.positions, contacts);
  }
};

namespace {
// A character's per-method calibration: j[key][method] between lo and hi, 1 where not recorded.
double calibratedValue(const std::string& character_json, const char* key, MatchMethod method, double lo, double hi, const char* what,
                       const char* range) {
  const nlohmann::json j = nlohmann::json::parse(character_json, nullptr, false);
  if (j.is_discarded() || !j.is_object() || !j.contains(key)) return 1.0;
  const nlohmann::json& g = j[key];
  const char* name = matchMethodName(method);
  if (!g.is_object() || !g.contains(name) || !g[name].is_number()) return 1.0;
  const double v = g[name].get<double>();
  if (!(v >= lo && v <= hi))
    fail(std::string("model: the calibrated ") + what + " for " + name + " is out of range (" + range + ")");
  return v;
}
}  // namespace

double calibratedAmplitudeGain(const std::string& character_json, MatchMethod method) {
  return calibratedValue(character_json, "amplitude_gain", method, 0.25, 4, "amplitude gain", "0.25 to 4");
}

double calibratedStrideGain(const std::string& character_json, MatchMethod method) {
  return calibratedValue(character_json, "stride_gain", method, 0.25, 4, "stride gain", "0.25 to 4");
}

double calibratedStyleStrength(const std::string& character_json, MatchMethod method) {
  return calibratedValue(character_json, "style_strength", method, 0, 3, "style strength", "0 to 3");
}

Characterizer::Characterizer(const ModelBundle& bundle, const CharacterizerOptions& options) {
  try {
    impl_ = std::make_unique<Impl>(bundle, options);
  } catch (const c10::Error& e) {
    fail("model: " + std::string(e.what_without_backtrace()).substr(0, 300));
  }
}
Characterizer::~Characterizer() = default;
Characterizer::Characterizer(Characterizer&&) noexcept = default;
Characterizer& Characterizer::operator=(Characterizer&&) noexcept = default;

const Skeleton& Characterizer::inputSkeleton() const { return impl_->map.skeleton; }
const Skeleton& Characterizer::outputSkeleton() const { return impl_->character.skeleton; }
double Characterizer::fps() const { return impl_->features.fps; }
double Characterizer::amplitudeGain() const { return impl_->amplitude_gain; }
double Characterizer::strideGain() const { return impl_->stride_gain; }
double Characterizer::streamFps() const { return impl_->stream_fps; }
int Characterizer::window() const { return impl_->T; }
void Characterizer::reset() { impl_->reset(); }
void Characterizer::setStreamFps(double fps) { impl_->setRate(fps); }

Pose Characterizer::push(const Pose& source) {
  try {
    return impl_->push(source);
  } catch (const c10::Error& e) {
    fail("characterize: " + std::string(e.what_without_backtrace()).substr(0, 300));
  }
}

bool Characterizer::batchesWith(const Characterizer& other) const {
  return impl_->model_key == other.impl_->model_key && impl_->J == other.impl_->J && impl_->T == other.impl_->T;
}

std::vector<Pose> Characterizer::pushBatch(const std::vector<Characterizer*>& cs, const std::vector<Pose>& sources) {
  if (cs.size() != sources.size()) fail("characterize: a batch of " + std::to_string(cs.size()) + " characterizers and " + std::to_string(sources.size()) + " poses");
  if (cs.empty()) return {};
  for (Characterizer* c : cs)
    if (!c || !c->batchesWith(*cs[0])) fail("characterize: a batch needs characterizers of one model with one precision (batchesWith)");
  for (size_t i = 0; i < cs.size(); ++i)
    for (size_t k = 0; k < i; ++k)
      if (cs[i] == cs[k]) fail("characterize: one characterizer twice in a batch");
  if (cs.size() == 1) return {cs[0]->push(sources[0])};
  try {
    using Prepared = Impl::Prepared;
    std::vector<Prepared> pr;
    std::vector<Pose> out(cs.size());
    std::vector<size_t> run;  // the streams whose networks run (the others extrapolate)
    std::vector<torch::Tensor> xs;
    for (size_t i = 0; i < cs.size(); ++i) cs[i]->impl_->validate(sources[i]);  // before any stream moves
    for (size_t i = 0; i < cs.size(); ++i) {
      pr.push_back(cs[i]->impl_->prepare(sources[i]));
      if (pr[i].networks) {
        run.push_back(i);
        xs.push_back(cs[i]->impl_->normalizedWindow());
      } else {
        out[i] = cs[i]->impl_->extrapolate(pr[i]);
      }
    }
    if (run.empty()) return out;
    Impl& lead = *cs[run[0]]->impl_;  // its networks are everyone's (the same weights)
    c10::InferenceMode inference;
    auto z_src = lead.generator->encode(lead.net(torch::cat(xs)));
    auto cnt = lead.generator->context(z_src);
    // 3. One matcher step per stream, as one batch per character; the streams whose step is
    // another (the first frame, several model frames at once, nearest neighbour) step alone.
    std::map<uint64_t, std::vector<size_t>> steps;  // character_key -> rows of `run`
    for (size_t r = 0; r < run.size(); ++r) {
      Impl& m = *cs[run[r]]->impl_;
      const torch::Tensor row = cnt.index({Slice(int64_t(r), int64_t(r) + 1)});
      if (m.oneMatcherStep(pr[run[r]].model_frames)) steps[m.character_key].push_back(r);
      else m.advanceCharacterFeature(row, pr[run[r]].model_frames);
    }
    for (const auto& [key, rows] : steps) {
      std::vector<torch::Tensor> conds;
      std::vector<torch::Generator*> gens;
      for (size_t r : rows) {
        Impl& m = *cs[run[r]]->impl_;
        conds.push_back(m.matcherCondition(cnt.index({Slice(int64_t(r), int64_t(r) + 1)})));
        gens.push_back(&m.gen);
      }
      Impl& first = *cs[run[rows[0]]]->impl_;
      const torch::Tensor z = first.character.ncm->sampleRows(first.net(torch::cat(conds)), first.opt.deterministic, gens).to(torch::kFloat32);
      for (size_t k = 0; k < rows.size(); ++k) {
        Impl& m = *cs[run[rows[k]]]->impl_;
        m.z_cha = m.character.norm.denormZ(z.index({Slice(int64_t(k), int64_t(k) + 1)}));
        ++m.ticks;
      }
    }
    std::vector<torch::Tensor> z_cha;
    int track = -1;
    for (size_t r = 0; r < run.size(); ++r) {
      Impl& m = *cs[run[r]]->impl_;
      z_cha.push_back(m.decoded(z_src.index({Slice(int64_t(r), int64_t(r) + 1)})));
      track = std::max(track, m.trackJoint());
    }
    const nn::HeadOutput head = lead.generator->newestFrame(z_src, lead.net(torch::cat(z_cha)), track);
    for (size_t r = 0; r < run.size(); ++r) out[run[r]] = cs[run[r]]->impl_->finish(head, int64_t(r), pr[run[r]]);
    return out;
  } catch (const c10::Error& e) {
    fail("characterize: " + std::string(e.what_without_backtrace()).substr(0, 300));
  }
}

Motion Characterizer::run(const Motion& source, const std::function<void()>& on_frame) {
  if (source.joints() != impl_->J)
    fail("characterize: the motion has " + std::to_string(source.joints()) + " joints, the model expects " + std::to_string(impl_->J));
  if (std::abs(source.fps() - streamFps()) > 1e-4 * streamFps())
    fail("characterize: the motion is at " + std::to_string(source.fps()) + " fps, this characterizer's stream at " + std::to_string(streamFps()) +
         " (CharacterizerOptions::stream_fps)");
  reset();
  Motion out;
  out.skeleton = outputSkeleton();
  out.frame_time = 1.0 / streamFps();
  out.resize(source.frames);
  Pose p;
  p.rotations.resize(source.joints());
  p.positions.resize(source.joints());
  for (int f = 0; f < source.frames; ++f) {
    for (int j = 0; j < source.joints(); ++j) {
      p.rotations[j] = source.rotation(f, j);
      p.positions[j] = source.position(f, j);
    }
    Pose o = push(p);
    for (int j = 0; j < out.joints(); ++j) {
      out.rotation(f, j) = o.rotations[j];
      out.position(f, j) = o.positions[j];
    }
    if (on_frame) on_frame();
  }
  return out;
}

}  // namespace mocha
