#include "mocha/runtime/characterizer.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>

#include "mocha/core/error.h"
#include "mocha/core/motion_ops.h"
#include "mocha/format/network_motion.h"
#include "mocha/nn/packed.h"
#include "model_fixtures.h"
#include "test_util.h"

namespace mocha {
namespace {

Motion toySource(const ModelBundle& b, int frames, unsigned seed = 4) {
  Motion m = test::syntheticMotion(test::mochaSkeleton(), frames, b.features.fps, seed);
  return m;
}

double maxDifference(const Motion& a, const Motion& b) {
  double d = 0;
  for (size_t i = 0; i < a.rotations.size(); ++i) {
    const Quat& p = a.rotations[i];
    const Quat& q = b.rotations[i];
    d = std::max({d, std::abs(p.w - q.w), std::abs(p.x - q.x), std::abs(p.y - q.y), std::abs(p.z - q.z)});
    d = std::max(d, length(a.positions[i] - b.positions[i]));
  }
  return d;
}

TEST(Characterizer, StreamingAndWholeClipOutputAreIdenticalFromTheFirstFrame) {
  const ModelBundle b = readModelBundle(test::toyCharacterBundle());
  CharacterizerOptions o;
  o.character = "proud";
  Characterizer c(b, o);
  EXPECT_EQ(c.window(), 16);
  const Motion src = toySource(b, 40);
  const Motion whole = c.run(src);
  ASSERT_EQ(whole.frames, src.frames);
  c.reset();
  Pose p;
  for (int f = 0; f < src.frames; ++f) {
    p.rotations.assign(src.rotations.begin() + f * src.joints(), src.rotations.begin() + (f + 1) * src.joints());
    p.positions.assign(src.positions.begin() + f * src.joints(), src.positions.begin() + (f + 1) * src.joints());
    Pose o2 = c.push(p);
    for (int j = 0; j < src.joints(); ++j) {
      EXPECT_EQ(o2.rotations[j].w, whole.rotation(f, j).w);
      EXPECT_EQ(o2.positions[j].x, whole.position(f, j).x);
    }
  }
  // The first output frame starts near the source's placement (same root, predicted hips).
  EXPECT_LT(length(whole.position(0, 0) - src.position(0, 0)), 2.0);
}

// Real data: the shipped model on a neutral Bandai walk. While the stream is shorter than a
// window, the root's speed ratio is taken over the frames given, not the held first pose (the
// whole-window ratio sent the first 0.4 s 5.5x too far).
TEST(Characterizer, TheRootTravelsLikeTheSourceFromTheFirstFrame) {
  const std::string data = test::datasetsDir(), model_path = std::string(MOCHA_SOURCE_DIR) + "/models/mocha-cpu.mocha";
  const std::string walk = data + "/bandai-namco-1/data/dataset-1_walk_normal_001.bvh";
  if (data.empty() || !std::ifstream(walk).good() || !std::ifstream(model_path).good())
    GTEST_SKIP() << "needs ../shared/datasets/bandai-namco-1 and models/mocha-cpu.mocha: skipped";
  const ModelBundle b = readModelBundle(model_path);
  SkeletonMap map;
  const Motion src = loadNetworkMotion(walk, b.profile, 0, map);
  auto travel = [](const Motion& m, int a, int z) {
    const Vec3 d = m.position(z, 0) - m.position(a, 0);
    return std::hypot(d.x, d.z);
  };
  const int early = 12;  // 0.4 s at 30 fps
  ASSERT_GT(src.frames, 4 * early);
  for (RootScaling root : {RootScaling::Feet, RootScaling::Ratio}) {
    CharacterizerOptions o;
    o.character = "feminine";
    o.stream_fps = src.fps();
    o.root = root;
    const Motion out = Characterizer(b, o).run(src);
    const double first = travel(out, 0, early) / travel(src, 0, early), whole = travel(out, 0, src.frames - 1) / travel(src, 0, src.frames - 1);
    std::printf("root %s: travel over the source's: first %d frames %.2f, whole clip %.2f\n", rootScalingName(root), early, first, whole);
    EXPECT_GT(first, 0.33) << rootScalingName(root);
    EXPECT_LT(first, 2.0) << rootScalingName(root);
    EXPECT_GT(whole, 0.33) << rootScalingName(root);
    EXPECT_LT(whole, 2.0) << rootScalingName(root);
    // No step of the root is more than a sprinter's (the first step once took a stale source position).
    for (int f = 1; f < out.frames; ++f) EXPECT_LT(travel(out, f - 1, f) * src.fps(), 8.0) << rootScalingName(root) << " frame " << f;
  }
}

TEST(Characterizer, SeededSamplingIsReproducibleAndTheSeedMatters) {
  const ModelBundle b = readModelBundle(test::toyCharacterBundle());
  const Motion src = toySource(b, 30);
  CharacterizerOptions o;
  o.character = "proud";
  o.seed = 7;
  const Motion a = Characterizer(b, o).run(src), a2 = Characterizer(b, o).run(src);
  EXPECT_EQ(maxDifference(a, a2), 0.0);
  o.seed = 8;
  EXPECT_GT(maxDifference(a, Characterizer(b, o).run(src)), 0.0);
  o.deterministic = true;
  const Motion d1 = Characterizer(b, o).run(src);
  o.seed = 9;
  EXPECT_EQ(maxDifference(d1, Characterizer(b, o).run(src)), 0.0);
}

TEST(Characterizer, OutputsTheCharactersProportions) {
  const ModelBundle b = readModelBundle(test::toyCharacterBundle());
  CharacterizerOptions o;
  o.character = "giant";
  o.method = MatchMethod::NearestNeighbour;
  Characterizer c(b, o);
  const Skeleton& in = c.inputSkeleton();
  const Skeleton& out = c.outputSkeleton();
  ASSERT_EQ(in.size(), out.size());
  for (int j = 1; j < in.size(); ++j) EXPECT_NEAR(length(out.offsets[j]), 1.3 * length(b.skeleton.offsets[j]), 1e-4);
  const Motion m = c.run(toySource(b, 20));
  for (int f = 0; f < m.frames; ++f)
    for (int j = 1; j < m.joints(); ++j) EXPECT_EQ(m.position(f, j).x, out.offsets[j].x);
}

TEST(Characterizer, FootIkChangesOnlyTheLegsAndKeepsTheFeetsRotation) {
  const ModelBundle b = readModelBundle(test::toyCharacterBundle());
  CharacterizerOptions o;
  o.character = "proud";
  o.deterministic = true;
  EXPECT_TRUE(o.foot_ik);  // the default
  const Motion src = toySource(b, 40);
  o.foot_ik = false;
  const Motion plain = Characterizer(b, o).run(src);
  o.foot_ik = true;
  const Motion ik = Characterizer(b, o).run(src);
  const SkeletonMap map = b.skeletonMap();
  std::vector<int> legs, feet;
  for (int toe : {map.left_toe, map.right_toe}) {
    const int heel = map.skeleton.parents[toe], knee = map.skeleton.parents[heel];
    feet.push_back(heel);
    legs.push_back(heel);
    legs.push_back(knee);
    legs.push_back(map.skeleton.parents[knee]);
  }
  double leg_change = 0;
  std::vector<Vec3> p0, p1;
  std::vector<Quat> q0, q1;
  for (int f = 0; f < src.frames; ++f) {
    for (int j = 0; j < src.joints(); ++j) {
      if (std::find(legs.begin(), legs.end(), j) != legs.end()) {
        leg_change = std::max(leg_change, angleBetween(plain.rotation(f, j), ik.rotation(f, j)));
        continue;
      }
      EXPECT_EQ(plain.rotation(f, j).w, ik.rotation(f, j).w) << map.skeleton.names[j];
    }
    // The ankles turn back what the legs turned: each foot keeps its world rotation.
    forwardKinematics(plain, f, p0, q0);
    forwardKinematics(ik, f, p1, q1);
    for (int heel : feet) EXPECT_LT(angleBetween(q0[size_t(heel)], q1[size_t(heel)]), 1e-6) << f;
  }
  EXPECT_GT(leg_change, 1e-3);  // the IK did something
}

// The gain itself is tested in core/pose_filter_test.cpp: here, where it comes from.
TEST(Characterizer, TheAmplitudeGainIsTheCharactersCalibratedOneUnlessGiven) {
  EXPECT_EQ(calibratedAmplitudeGain(R"({"ncm": {}})", MatchMethod::Ncm), 1.0);  // none calibrated
  const std::string calibrated = R"({"amplitude_gain": {"ncm": 0.6, "nn": 1.3}})";
  EXPECT_EQ(calibratedAmplitudeGain(calibrated, MatchMethod::Ncm), 0.6);
  EXPECT_EQ(calibratedAmplitudeGain(calibrated, MatchMethod::NearestNeighbour), 1.3);
  EXPECT_THROW(calibratedAmplitudeGain(R"({"amplitude_gain": {"ncm": 9}})", MatchMethod::Ncm), Error);

  ModelBundle b = readModelBundle(test::toyCharacterBundle());
  CharacterizerOptions o;
  o.character = "proud";
  o.deterministic = true;
  o.foot_ik = false;  // the legs as the network makes them
  const Motion src = toySource(b, 40);
  const Motion plain = Characterizer(b, o).run(src);
  EXPECT_EQ(Characterizer(b, o).amplitudeGain(), 1.0);
  nlohmann::json meta = nlohmann::json::parse(b.characters.at("proud"));
  meta["amplitude_gain"] = {{"ncm", 1.8}};
  b.characters["proud"] = meta.dump();
  Characterizer ch(b, o);
  EXPECT_EQ(ch.amplitudeGain(), 1.8);
  const Motion livelier = ch.run(src);
  // The output is the plain one through the gain filter, frame by frame, the legs left as they
  // are (how far it moves depends on how much an untrained toy network moves: not asserted).
  const std::vector<char> legs = b.skeletonMap().legJoints();
  EXPECT_EQ(std::count(legs.begin(), legs.end(), 1), 8);
  AmplitudeGainOptions ao;
  ao.gain = 1.8;
  AmplitudeGain filter(ao, b.features.fps, legs);
  double from_filter = 0, changed = 0;
  for (int f = 0; f < src.frames; ++f) {
    std::vector<Quat> q(plain.rotations.begin() + ptrdiff_t(f) * src.joints(),
                        plain.rotations.begin() + ptrdiff_t(f + 1) * src.joints());
    filter.apply(q);
    for (int j = 0; j < src.joints(); ++j) {
      from_filter = std::max(from_filter, angleBetween(q[size_t(j)], livelier.rotation(f, j)));
      changed = std::max(changed, angleBetween(plain.rotation(f, j), livelier.rotation(f, j)));
    }
  }
  EXPECT_LT(from_filter, 1e-5);
  EXPECT_GT(changed, 1e-5);
  // The hips (heading, path) and the legs (the stride the root moves with) as they were.
  for (int f = 0; f < src.frames; ++f)
    for (int j = 0; j < src.joints(); ++j)
      if (j == 0 || legs[size_t(j)]) {
        EXPECT_LT(angleBetween(plain.rotation(f, j), livelier.rotation(f, j)), 1e-6) << f << " " << j;
      }
  o.amplitude_gain = 1;  // off
  EXPECT_LT(maxDifference(plain, Characterizer(b, o).run(src)), 1e-9);
  o.amplitude_gain = 0.1;
  EXPECT_THROW(Characterizer(b, o), Error);
}

// The stride gain is the amplitude gain on the legs alone: only the legs' rotations (and, with
// the root on the planted feet, the root) change, by the gain filter's law; 1 is off, 0 (the
// default) the character's calibrated one.
TEST(Characterizer, TheStrideGainScalesTheLegsAlone) {
  EXPECT_EQ(calibratedStrideGain(R"({"amplitude_gain": {"ncm": 0.6}})", MatchMethod::Ncm), 1.0);  // none calibrated
  EXPECT_EQ(calibratedStrideGain(R"({"stride_gain": {"ncm": 1.2, "nn": 0.9}})", MatchMethod::NearestNeighbour), 0.9);
  EXPECT_THROW(calibratedStrideGain(R"({"stride_gain": {"ncm": 0.1}})", MatchMethod::Ncm), Error);
  ModelBundle b = readModelBundle(test::toyCharacterBundle());
  CharacterizerOptions o;
  o.character = "proud";
  o.deterministic = true;
  o.foot_ik = false;  // the legs as the gain leaves them
  const Motion src = toySource(b, 40);
  const Motion plain = Characterizer(b, o).run(src);
  o.stride_gain = 1.6;
  const Motion longer = Characterizer(b, o).run(src);
  const std::vector<char> legs = b.skeletonMap().legJoints();
  std::vector<char> not_legs = legs;
  for (char& j : not_legs) j = !j;
  AmplitudeGainOptions ao;
  ao.gain = 1.6;
  AmplitudeGain filter(ao, b.features.fps, not_legs);
  double from_filter = 0, legs_changed = 0, others_changed = 0;
  for (int f = 0; f < src.frames; ++f) {
    std::vector<Quat> q(plain.rotations.begin() + ptrdiff_t(f) * src.joints(), plain.rotations.begin() + ptrdiff_t(f + 1) * src.joints());
    filter.apply(q);
    for (int j = 0; j < src.joints(); ++j) {
      from_filter = std::max(from_filter, angleBetween(q[size_t(j)], longer.rotation(f, j)));
      const double d = angleBetween(plain.rotation(f, j), longer.rotation(f, j));
      (legs[size_t(j)] ? legs_changed : others_changed) = std::max(legs[size_t(j)] ? legs_changed : others_changed, d);
    }
  }
  EXPECT_LT(from_filter, 1e-5);
  EXPECT_GT(legs_changed, 1e-5);
  EXPECT_LT(others_changed, 1e-9);
  o.stride_gain = 1;  // off
  EXPECT_LT(maxDifference(plain, Characterizer(b, o).run(src)), 1e-12);
  o.stride_gain = 0.1;
  EXPECT_THROW(Characterizer(b, o), Error);
  // Calibrated in the model: the default takes it, 1 leaves it out.
  nlohmann::json meta = nlohmann::json::parse(b.characters.at("proud"));
  meta["stride_gain"] = {{"ncm", 1.6}};
  b.characters["proud"] = meta.dump();
  o.stride_gain = CharacterizerOptions{}.stride_gain;
  Characterizer calibrated(b, o);
  EXPECT_EQ(calibrated.strideGain(), 1.6);
  EXPECT_LT(maxDifference(longer, calibrated.run(src)), 1e-12);
  o.stride_gain = 1;
  EXPECT_LT(maxDifference(plain, Characterizer(b, o).run(src)), 1e-12);
  // Under the source's root a longer stride would slide: the calibrated one is left out there.
  o.stride_gain = CharacterizerOptions{}.stride_gain;
  o.root = RootScaling::Ratio;
  EXPECT_EQ(Characterizer(b, o).strideGain(), 1.0);
  o.stride_gain = 1.6;  // given, it applies
  EXPECT_EQ(Characterizer(b, o).strideGain(), 1.6);
}

// A source in a sustained flight (a jump) lifts the output's body so that its lower toe is as
// high as the source's (less flight_height); a short hop (a run's flight) lifts nothing.
TEST(Characterizer, ASourcesJumpLiftsTheBody) {
  const ModelBundle b = readModelBundle(test::toyCharacterBundle());
  CharacterizerOptions o;
  o.character = "proud";
  o.deterministic = true;
  const double fps = b.features.fps;
  // The source holds its first pose, gliding along at `glide` m/s (its toes never stand: a run's
  // flight leaves from a moving foot) or standing, then leaves the floor by `height` for `seconds`.
  auto jump = [&](double height, double seconds, double glide = 0) {
    Motion m = toySource(b, 80);
    for (int f = 0; f < m.frames; ++f) {
      for (int j = 0; j < m.joints(); ++j) m.rotations[size_t(f * m.joints() + j)] = m.rotations[size_t(j)];
      m.positions[size_t(f * m.joints())] = m.positions[0] + Vec3{glide * f / fps, 0, 0};
      const double t = (f - 40) / fps;
      if (t >= 0 && t < seconds) m.positions[size_t(f * m.joints())].y += height;
    }
    return m;
  };
  auto lift = [&](const Motion& src, const CharacterizerOptions& with_lift) {  // the hips' largest rise over the output without the lift
    CharacterizerOptions off = with_lift;
    off.flight_height = -1;
    const Motion with = Characterizer(b, with_lift).run(src), without = Characterizer(b, off).run(src);
    double most = 0;
    for (int f = 0; f < src.frames; ++f) most = std::max(most, with.position(f, 0).y - without.position(f, 0).y);
    return most;
  };
  EXPECT_GT(o.flight_height, 0);
  EXPECT_GT(o.flight_takeoff, 0);
  // Up 0.3 m for 0.6 s: the body goes up (by how much depends on where the untrained toy
  // network's own toes are: 0.09-0.25 m; not asserted).
  EXPECT_GT(lift(jump(0.3, 0.6), o), 0.03);
  // For 0.1 s: from both feet standing, a jump, lifted at once; from moving feet, a run's flight,
  // nothing (shorter than flight_time); 3 cm up is no flight.
  EXPECT_GT(lift(jump(0.3, 0.1), o), 0.03);
  EXPECT_LT(lift(jump(0.3, 0.1, 1.0), o), 1e-9);
  EXPECT_LT(lift(jump(0.03, 0.6), o), 1e-9);
  CharacterizerOptions sustained = o;  // only the sustained flights
  sustained.flight_takeoff = -1;
  EXPECT_LT(lift(jump(0.3, 0.1), sustained), 1e-9);
  EXPECT_GT(lift(jump(0.3, 0.6), sustained), 0.03);
  o.flight_time = 9;
  EXPECT_THROW(Characterizer(b, o), Error);
  o.flight_time = 0.15;
  o.flight_takeoff = std::nan("");
  EXPECT_THROW(Characterizer(b, o), Error);
}

// The filter itself is tested in core/pose_filter_test.cpp (an untrained model's velocity
// outputs are noise, so its damping is not asserted here): the first frame is the network's, the
// later ones move, and a half-life of 0 is the network's output as it is.
TEST(Characterizer, SmoothingStartsOnThePredictionAndZeroIsOff) {
  const ModelBundle b = readModelBundle(test::toyCharacterBundle());
  CharacterizerOptions o;
  o.character = "proud";
  const Motion src = toySource(b, 40);
  o.smoothing.halflife = 0;
  const Motion plain = Characterizer(b, o).run(src);
  o.smoothing.halflife = 0.1;
  const Motion smooth = Characterizer(b, o).run(src);
  double later = 0;
  for (int j = 0; j < plain.joints(); ++j) {
    EXPECT_NEAR(angleBetween(plain.rotation(0, j), smooth.rotation(0, j)), 0.0, 1e-9);
    later += angleBetween(plain.rotation(20, j), smooth.rotation(20, j));
  }
  EXPECT_GT(later, 1e-4);
  o.smoothing.halflife = -1;
  EXPECT_THROW(Characterizer(b, o), Error);
}

// bfloat16 networks and bfloat16 products: the same kind of output, close to float32's
// (deterministic decoding, so that only the number format differs); float32 with libtorch's
// products instead of the packed ones: the same output up to summation order.
TEST(Characterizer, BFloat16StaysCloseToFloat32) {
  const ModelBundle b = readModelBundle(test::toyCharacterBundle());
  CharacterizerOptions o;
  o.character = "proud";
  o.deterministic = true;
  const Motion src = toySource(b, 30);
  const Motion full = Characterizer(b, o).run(src);
  struct Case { Precision precision; bool packed; };
  const bool bf16 = nn::bfloat16Capability().support != nn::BFloat16Support::None;
  if (!bf16) std::printf("note: no bfloat16 products on this CPU (oneDNN: %s): only float32 is compared\n", nn::bfloat16Capability().isa.c_str());
  for (Case c : {Case{Precision::BFloat16, true}, Case{Precision::BFloat16Products, true}, Case{Precision::Float32, false}}) {
    if (c.precision != Precision::Float32 && !bf16) continue;
    CharacterizerOptions oc = o;
    oc.precision = c.precision;
    oc.packed_products = c.packed;
    const Motion half = Characterizer(b, oc).run(src);
    const std::string what = std::string(precisionName(c.precision)) + (c.packed ? "" : " libtorch");
    ASSERT_EQ(half.frames, full.frames);
    double sum = 0, worst = 0;
    for (int f = 0; f < full.frames; ++f)
      for (int j = 1; j < full.joints(); ++j) {
        const double a = angleBetween(full.rotation(f, j), half.rotation(f, j));
        sum += a;
        worst = std::max(worst, a);
      }
    if (c.precision == Precision::Float32) {
      EXPECT_LT(worst, 1e-3) << what;  // radians: summation order only
    } else {
      if (c.precision == Precision::BFloat16 || nn::packedProductsAvailable()) {
        EXPECT_GT(worst, 0.0) << what;  // the format did change
      }
      EXPECT_LT(sum / (full.frames * (full.joints() - 1)), 0.02) << what;  // radians: about a degree
      EXPECT_LT(worst, 0.2) << what;
    }
    EXPECT_LT(length(full.position(full.frames - 1, 0) - half.position(half.frames - 1, 0)), 0.05) << what;
  }
  Precision p;
  EXPECT_TRUE(parsePrecision("bf16-products", p));
  EXPECT_EQ(p, Precision::BFloat16Products);
  EXPECT_FALSE(parsePrecision("fp16", p));
}

// Every `step`-th frame of m, at 1/step its rate.
Motion everyNth(const Motion& m, int step) {
  Motion out;
  out.skeleton = m.skeleton;
  out.frame_time = m.frame_time * step;
  out.resize((m.frames + step - 1) / step);
  for (int f = 0; f < out.frames; ++f)
    for (int j = 0; j < m.joints(); ++j) {
      out.rotation(f, j) = m.rotation(f * step, j);
      out.position(f, j) = m.position(f * step, j);
    }
  return out;
}

// A stream at twice the model's rate: one output per pushed pose; the poses at the model's
// instants are the model-rate run's (the window's frames are the stream's every other frame and
// the character feature advances once per model frame), and the poses between them are
// computed, not held.
TEST(Characterizer, AStreamAtTwiceTheModelsRateGetsAnOutputPerPose) {
  const ModelBundle b = readModelBundle(test::toyCharacterBundle());
  for (MatchMethod method : {MatchMethod::Ncm, MatchMethod::NearestNeighbour}) {
    CharacterizerOptions o;
    o.character = "proud";
    o.method = method;
    o.root = RootScaling::None;  // the hip-speed ratio is measured over each pose's own window
    o.smoothing.halflife = 0;    // the filter runs on the stream's frames
    o.foot_ik = false;           // so does foot IK, its contacts from each rate's own velocities
    o.flight_height = -1;        // and the flight lift's easing
    const Motion fast = test::syntheticMotion(test::mochaSkeleton(), 61, 2 * b.features.fps, 9);
    const Motion slow = everyNth(fast, 2);
    const Motion at_model = Characterizer(b, o).run(slow);
    CharacterizerOptions of = o;
    of.stream_fps = 2 * b.features.fps;
    Characterizer c(b, of);
    EXPECT_DOUBLE_EQ(c.streamFps(), 2 * b.features.fps);
    EXPECT_DOUBLE_EQ(c.fps(), b.features.fps);
    const Motion out = c.run(fast);
    ASSERT_EQ(out.frames, fast.frames);
    EXPECT_NEAR(out.fps(), fast.fps(), 1e-9);
    double at_instants = 0, between = 0;
    for (int f = 0; f < out.frames; ++f)
      for (int j = 0; j < out.joints(); ++j) {
        if (f % 2 == 0) {
          at_instants = std::max(at_instants, angleBetween(out.rotation(f, j), at_model.rotation(f / 2, j)));
          at_instants = std::max(at_instants, length(out.position(f, j) - at_model.position(f / 2, j)));
        } else {
          between = std::max(between, angleBetween(out.rotation(f, j), out.rotation(f - 1, j)));
        }
      }
    EXPECT_LT(at_instants, 1e-4);
    EXPECT_GT(between, 1e-4);
    // The same rate given explicitly is the default path, exactly.
    CharacterizerOptions oe = o;
    oe.stream_fps = b.features.fps;
    EXPECT_EQ(maxDifference(Characterizer(b, oe).run(slow), at_model), 0.0);
  }
}

// Rates that do not divide (50 Hz into 30 fps, 24 Hz into 30 fps): every pose answered, smooth
// and finite, the root following the source's (unscaled).
TEST(Characterizer, StreamsAtOtherRatesAreResampled) {
  const ModelBundle b = readModelBundle(test::toyCharacterBundle());
  CharacterizerOptions o;
  o.character = "proud";
  o.root = RootScaling::None;
  for (double ratio : {5.0 / 3.0, 0.8}) {
    const double fps = b.features.fps * ratio;
    const Motion src = test::syntheticMotion(test::mochaSkeleton(), 50, fps, 5);
    CharacterizerOptions of = o;
    of.stream_fps = fps;
    const Motion out = Characterizer(b, of).run(src);
    ASSERT_EQ(out.frames, src.frames);
    for (int f = 0; f < out.frames; ++f)
      for (int j = 0; j < out.joints(); ++j) {
        const Quat& q = out.rotation(f, j);
        ASSERT_TRUE(std::isfinite(q.w + q.x + q.y + q.z)) << ratio << " frame " << f;
      }
    const Vec3 src_path = src.position(src.frames - 1, 0) - src.position(0, 0), out_path = out.position(out.frames - 1, 0) - out.position(0, 0);
    EXPECT_LT(length(Vec3{src_path.x - out_path.x, 0, src_path.z - out_path.z}), 0.5 * length(src_path) + 0.1) << ratio;
  }
  // A motion at another rate than the stream's, and a rate out of range, are refused.
  try {
    Characterizer(b, o).run(test::syntheticMotion(test::mochaSkeleton(), 10, 2 * b.features.fps, 5));
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("stream_fps"), std::string::npos) << e.what();
  }
  o.stream_fps = 5000;
  EXPECT_THROW(Characterizer(b, o), Error);
}

// The nearest-neighbour search over given motions instead of the bundle's database: every
// window of them is a candidate, so the output changes; motions that do not fit are refused.
TEST(Characterizer, ADatabaseOfMotionsReplacesTheBundles) {
  const ModelBundle b = readModelBundle(test::toyCharacterBundle());
  CharacterizerOptions o;
  o.character = "proud";
  o.method = MatchMethod::NearestNeighbour;
  const Motion src = toySource(b, 30);
  const Motion from_bundle = Characterizer(b, o).run(src);
  CharacterizerOptions od = o;
  od.database = {std::make_shared<const Motion>(toySource(b, 50, 11)), std::make_shared<const Motion>(toySource(b, 8, 12))};
  od.database_stride = 3;
  const Motion from_motions = Characterizer(b, od).run(src);
  EXPECT_GT(maxDifference(from_bundle, from_motions), 0.0);  // (the toy's decoder barely reads the character feature)
  EXPECT_EQ(maxDifference(from_motions, Characterizer(b, od).run(src)), 0.0);
  od.database.push_back(std::make_shared<const Motion>(test::syntheticMotion(test::mochaSkeleton(), 20, 2 * b.features.fps, 3)));
  try {
    Characterizer c(b, od);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("database motion 2"), std::string::npos) << e.what();
  }
}

TEST(Characterizer, EnumNamesRoundTripAndUnknownNamesAreRefused) {
  for (MatchMethod m : {MatchMethod::Ncm, MatchMethod::NearestNeighbour, MatchMethod::Oracle}) {
    MatchMethod back = m == MatchMethod::Ncm ? MatchMethod::Oracle : MatchMethod::Ncm;
    ASSERT_TRUE(parseMatchMethod(matchMethodName(m), back)) << matchMethodName(m);
    EXPECT_EQ(back, m);
  }
  for (RootScaling r : {RootScaling::Ratio, RootScaling::ClampedRatio, RootScaling::None, RootScaling::Feet}) {
    RootScaling back = r == RootScaling::None ? RootScaling::Ratio : RootScaling::None;
    ASSERT_TRUE(parseRootScaling(rootScalingName(r), back)) << rootScalingName(r);
    EXPECT_EQ(back, r);
  }
  MatchMethod m = MatchMethod::Ncm;
  RootScaling r = RootScaling::Ratio;
  Precision p = Precision::Float32;
  EXPECT_FALSE(parseMatchMethod("NCM", m));
  EXPECT_FALSE(parseRootScaling("", r));
  EXPECT_FALSE(parsePrecision("fp16", p));
  EXPECT_EQ(std::string(matchMethodName(CharacterizerOptions{}.method)), "ncm");
  EXPECT_EQ(std::string(rootScalingName(CharacterizerOptions{}.root)), "feet");
}

TEST(Characterizer, BadRequestsAreClearErrors) {
  const ModelBundle b = readModelBundle(test::toyCharacterBundle());
  CharacterizerOptions o;
  o.character = "zombie";
  try {
    Characterizer c(b, o);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("unknown character 'zombie'; this model has giant, proud"), std::string::npos) << e.what();
  }
  o.character = "proud";
  Characterizer c(b, o);
  Pose p;
  p.rotations.resize(3);
  p.positions.resize(3);
  EXPECT_THROW(c.push(p), Error);
  p.rotations.assign(size_t(c.inputSkeleton().size()), Quat{});
  p.positions = c.inputSkeleton().offsets;
  p.positions[0].y = std::nan("");
  EXPECT_THROW(c.push(p), Error);
  const ModelBundle s1 = readModelBundle(test::toyStage1Bundle());
  EXPECT_THROW(Characterizer(s1, o), Error);  // a stage-1 bundle has no characters
  auto list = listCharacters(b);
  ASSERT_EQ(list.size(), 2u);
  EXPECT_EQ(list[0].name, "giant");
  EXPECT_EQ(list[0].description, "big");
  // What `mocha characters` prints, read by the library from each character's metadata.
  EXPECT_EQ(list[0].source_clips.rfind("toy / proud", 0), 0u) << list[0].source_clips;
  EXPECT_EQ(list[0].proportions, "global x1.30");
  EXPECT_EQ(list[1].name, "proud");
  EXPECT_EQ(list[1].proportions, "");
}

}  // namespace
}  // namespace mocha

namespace mocha {
namespace {

Pose poseOf(const Motion& m, int f) {
  Pose p;
  p.rotations.assign(m.rotations.begin() + f * m.joints(), m.rotations.begin() + (f + 1) * m.joints());
  p.positions.assign(m.positions.begin() + f * m.joints(), m.positions.begin() + (f + 1) * m.joints());
  return p;
}

double poseDifference(const Pose& a, const Pose& b) {
  double d = 0;
  for (size_t j = 0; j < a.rotations.size(); ++j)
    d = std::max({d, angleBetween(a.rotations[j], b.rotations[j]), length(a.positions[j] - b.positions[j])});
  return d;
}

TEST(Characterizer, ABatchOfStreamsGivesWhatEachGivesAlone) {
  const ModelBundle b = readModelBundle(test::toyCharacterBundle());
  CharacterizerOptions po, go;
  po.character = "proud";
  go.character = "giant";
  go.seed = 9;
  CharacterizerOptions qo = po;  // a second 'proud' stream: the two share their matcher's batch
  qo.seed = 21;
  Characterizer p1(b, po), g1(b, go), q1(b, qo), p2(b, po), g2(b, go), q2(b, qo);
  ASSERT_TRUE(p1.batchesWith(g1));
  const Motion a = toySource(b, 30, 1), c = toySource(b, 30, 2), d = toySource(b, 30, 3);
  double worst = 0;
  for (int f = 0; f < 30; ++f) {
    const std::vector<Pose> batch = Characterizer::pushBatch({&p1, &g1, &q1}, {poseOf(a, f), poseOf(c, f), poseOf(d, f)});
    ASSERT_EQ(batch.size(), 3u);
    worst = std::max({worst, poseDifference(batch[0], p2.push(poseOf(a, f))), poseDifference(batch[1], g2.push(poseOf(c, f))),
                      poseDifference(batch[2], q2.push(poseOf(d, f)))});
  }
  EXPECT_LT(worst, 1e-4);
  // What cannot be batched is refused, before any stream moves.
  EXPECT_THROW(Characterizer::pushBatch({&p1, &p1}, {poseOf(a, 0), poseOf(a, 0)}), Error);
  Pose bad = poseOf(a, 0);
  bad.rotations.pop_back();
  EXPECT_THROW(Characterizer::pushBatch({&p1, &g1}, {poseOf(a, 0), bad}), Error);
  CharacterizerOptions lt = po;
  lt.packed_products = false;
  Characterizer other(b, lt);
  EXPECT_FALSE(p1.batchesWith(other));
  EXPECT_THROW(Characterizer::pushBatch({&p1, &other}, {poseOf(a, 0), poseOf(a, 0)}), Error);
  // The refused batches left p1 where it was: it still follows its twin.
  EXPECT_LT(poseDifference(p1.push(poseOf(a, 0)), p2.push(poseOf(a, 0))), 1e-4);
}

// Style strength 0 decodes the source's own feature, whatever the character; the default is the
// character's own for the method, as the model records it (calibratedStyleStrength; 1 where none).
TEST(Characterizer, StyleStrengthZeroDecodesTheSourcesOwnFeature) {
  ModelBundle b = readModelBundle(test::toyCharacterBundle());
  const Motion src = toySource(b, 24);
  CharacterizerOptions p, q;
  p.character = "proud";
  q.character = "proud";
  q.seed = 99;  // another matcher sample
  p.foot_ik = q.foot_ik = false;
  p.style_strength = q.style_strength = 0;
  const Motion a = Characterizer(b, p).run(src), c = Characterizer(b, q).run(src);
  EXPECT_LT(maxDifference(a, c), 1e-5);
  CharacterizerOptions one = p;
  one.style_strength = 1;
  EXPECT_GT(maxDifference(a, Characterizer(b, one).run(src)), 0.0);

  EXPECT_EQ(calibratedStyleStrength(b.characters.at("proud"), MatchMethod::Ncm), 1.0);  // none recorded
  EXPECT_EQ(calibratedStyleStrength(R"({"style_strength": {"ncm": 1.3}})", MatchMethod::Ncm), 1.3);
  EXPECT_EQ(calibratedStyleStrength(R"({"style_strength": {"ncm": 1.3}})", MatchMethod::NearestNeighbour), 1.0);
  EXPECT_THROW(calibratedStyleStrength(R"({"style_strength": {"nn": 3.5}})", MatchMethod::NearestNeighbour), Error);
  nlohmann::json meta = nlohmann::json::parse(b.characters.at("proud"));
  meta["style_strength"] = {{"ncm", 1.6}};
  b.characters["proud"] = meta.dump();
  for (const MatchMethod m : {MatchMethod::Ncm, MatchMethod::NearestNeighbour}) {
    CharacterizerOptions plain = p, own = p;
    plain.method = own.method = m;
    plain.style_strength = CharacterizerOptions{}.style_strength;
    ASSERT_EQ(plain.style_strength, kStyleStrengthAuto);
    own.style_strength = m == MatchMethod::Ncm ? 1.6 : 1.0;
    EXPECT_EQ(maxDifference(Characterizer(b, plain).run(src), Characterizer(b, own).run(src)), 0.0) << matchMethodName(m);
  }
  // The recorded strength is not 1: auto is not the unscaled feature.
  CharacterizerOptions plain = p, unscaled = p;
  plain.style_strength = kStyleStrengthAuto;
  unscaled.style_strength = 1;
  EXPECT_GT(maxDifference(Characterizer(b, plain).run(src), Characterizer(b, unscaled).run(src)), 0.0);
  p.style_strength = -0.5;
  EXPECT_THROW(Characterizer(b, p), Error);
  meta["style_strength"] = {{"ncm", 7}};
  b.characters["proud"] = meta.dump();
  EXPECT_THROW(Characterizer(b, plain), Error);
}

TEST(Characterizer, AnotherStreamRateIsTheCharacterizerMadeAtThatRate) {
  const ModelBundle b = readModelBundle(test::toyCharacterBundle());
  CharacterizerOptions o;
  o.character = "proud";
  Characterizer changed(b, o);
  changed.setStreamFps(60);
  o.stream_fps = 60;
  Characterizer made(b, o);
  EXPECT_EQ(changed.streamFps(), 60);
  const Motion m = test::syntheticMotion(test::mochaSkeleton(), 40, 60, 3);
  double worst = 0;
  for (int f = 0; f < m.frames; ++f) worst = std::max(worst, poseDifference(changed.push(poseOf(m, f)), made.push(poseOf(m, f))));
  EXPECT_LT(worst, 1e-9);
  EXPECT_THROW(changed.setStreamFps(5000), Error);
}

TEST(Characterizer, NetworksAtTheModelsRateExtrapolateThePosesBetween) {
  // A 60 Hz stream into the 30 fps toy: with the networks at the model's rate, every other pose
  // is the networks' (the same as at every pose: the same windows, the same matcher steps) and
  // the ones between are extrapolated, close to what the networks would have said.
  const ModelBundle b = readModelBundle(test::toyCharacterBundle());
  CharacterizerOptions o;
  o.character = "proud";
  o.stream_fps = 60;
  o.root = RootScaling::None;
  o.smoothing.halflife = 0;  // the filter's state would carry the extrapolated frames on
  o.foot_ik = false;         // and foot IK's locks would too
  o.flight_height = -1;      // and the flight lift's easing
  Characterizer every(b, o);
  o.networks_at_model_rate = true;
  Characterizer model_rate(b, o);
  const Motion m = test::syntheticMotion(test::mochaSkeleton(), 40, 60, 8);
  double same = 0, between = 0;
  for (int f = 0; f < m.frames; ++f) {
    const double d = poseDifference(every.push(poseOf(m, f)), model_rate.push(poseOf(m, f)));
    (f % 2 == 0 ? same : between) = std::max(f % 2 == 0 ? same : between, d);
  }
  EXPECT_LT(same, 1e-6);
  EXPECT_GT(between, 1e-6);  // really extrapolated
  EXPECT_LT(between, 0.5);   // radians or metres: near
  // At the model's own rate nothing is extrapolated.
  o.stream_fps = 0;
  Characterizer at_model(b, o);
  o.networks_at_model_rate = false;
  Characterizer plain(b, o);
  double d30 = 0;
  for (int f = 0; f < 20; ++f) d30 = std::max(d30, poseDifference(at_model.push(poseOf(m, f)), plain.push(poseOf(m, f))));
  EXPECT_LT(d30, 1e-9);
}

}  // namespace
}  // namespace mocha
