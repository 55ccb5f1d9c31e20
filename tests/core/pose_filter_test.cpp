#include "mocha/core/pose_filter.h"

#include <gtest/gtest.h>

#include <cmath>

#include "mocha/core/error.h"

namespace mocha {
namespace {

// Two joints turning at constant rates about fixed axes, the hips moving at a constant velocity;
// `noise` alternates in sign every frame (the newest frames of consecutive windows disagreeing).
struct Track {
  double fps = 60;
  Vec3 w0{0, 1.5, 0}, w1{2.0, 0, 0.5}, v{1.2, 0, 0.3};
  std::vector<Quat> rotations(int f, double noise) const {
    const double t = f / fps, s = (f % 2 ? 1 : -1) * noise;
    return {fromRotationVector(w0 * t + Vec3{s, 0, 0}), fromRotationVector(w1 * t + Vec3{0, s, 0})};
  }
  Vec3 hips(int f, double noise) const { return v * (f / fps) + Vec3{0, (f % 2 ? 1 : -1) * noise * 0.01, 0}; }
};

// Mean rotation error (radians) and hips error (m) of the filtered frames 30..119 against the
// noiseless track.
void run(double halflife, double noise, bool with_velocities, double& rot_err, double& hips_err) {
  const Track tr;
  PoseFilter filter({halflife}, tr.fps);
  rot_err = hips_err = 0;
  int n = 0;
  for (int f = 0; f < 120; ++f) {
    std::vector<Quat> r = tr.rotations(f, noise);
    Vec3 h = tr.hips(f, noise);
    const std::vector<Vec3> w = with_velocities ? std::vector<Vec3>{tr.w0, tr.w1} : std::vector<Vec3>{{}, {}};
    filter.apply(r, h, w, with_velocities ? tr.v : Vec3{});
    if (f < 30) continue;
    const std::vector<Quat> truth = tr.rotations(f, 0);
    for (int j = 0; j < 2; ++j) rot_err += angleBetween(r[j], truth[j]) / 2;  // mean over the 2 joints
    hips_err += length(h - tr.hips(f, 0));
    ++n;
  }
  rot_err /= n;
  hips_err /= n;
}

TEST(PoseFilter, OffPassesThePoseThrough) {
  const Track tr;
  PoseFilter filter({0.0}, tr.fps);
  EXPECT_FALSE(filter.enabled());
  for (int f = 0; f < 5; ++f) {
    std::vector<Quat> r = tr.rotations(f, 0.1);
    Vec3 h = tr.hips(f, 0.1);
    filter.apply(r, h, {{}, {}}, {});
    EXPECT_LT(angleBetween(r[1], tr.rotations(f, 0.1)[1]), 1e-12);
    EXPECT_LT(length(h - tr.hips(f, 0.1)), 1e-12);
  }
}

TEST(PoseFilter, AConstantVelocityMotionComesOutWithoutLag) {
  double rot, hips;
  run(0.05, 0.0, true, rot, hips);
  EXPECT_LT(rot, 1e-9);
  EXPECT_LT(hips, 1e-9);
  // Holding the previous pose instead (no velocities) lags behind the same motion.
  run(0.05, 0.0, false, rot, hips);
  EXPECT_GT(rot, 0.05);
  EXPECT_GT(hips, 0.05);
}

TEST(PoseFilter, FrameToFrameJitterIsDamped) {
  double raw_rot, raw_hips, rot, hips;
  run(0.0, 0.02, true, raw_rot, raw_hips);
  EXPECT_GT(raw_rot, 0.01);  // the 0.02 rad offsets, about axes across the motion's
  run(0.03, 0.02, true, rot, hips);
  EXPECT_LT(rot, 0.4 * raw_rot);
  EXPECT_LT(hips, 0.4 * raw_hips);
}

TEST(PoseFilter, ResetStartsAFreshStream) {
  const Track tr;
  PoseFilter filter({0.1}, tr.fps);
  for (int f = 0; f < 10; ++f) {
    std::vector<Quat> r = tr.rotations(f, 0);
    Vec3 h = tr.hips(f, 0);
    filter.apply(r, h, {{}, {}}, {});
  }
  filter.reset();
  std::vector<Quat> r = tr.rotations(100, 0);
  Vec3 h = tr.hips(100, 0);
  filter.apply(r, h, {{}, {}}, {});
  EXPECT_LT(length(h - tr.hips(100, 0)), 1e-12);  // the first frame after a reset is passed through
}

// The characterizer filters the rotations, places its root from their feet, then filters the hips:
// the two steps are apply().
TEST(PoseFilter, RotationsThenHipsIsApply) {
  const Track tr;
  PoseFilter whole({0.03}, tr.fps), steps({0.03}, tr.fps);
  for (int f = 0; f < 40; ++f) {
    std::vector<Quat> r = tr.rotations(f, 0.02), rs = r;
    Vec3 h = tr.hips(f, 0.02), hs = h;
    whole.apply(r, h, {tr.w0, tr.w1}, tr.v);
    steps.applyRotations(rs, {tr.w0, tr.w1});
    steps.applyHips(hs, tr.v);
    for (int j = 0; j < 2; ++j) EXPECT_LT(angleBetween(r[size_t(j)], rs[size_t(j)]), 1e-12) << "frame " << f;
    EXPECT_LT(length(h - hs), 1e-12) << "frame " << f;
  }
  steps.reset();  // both parts start afresh
  std::vector<Quat> r = tr.rotations(100, 0.02);
  Vec3 h = tr.hips(100, 0.02);
  steps.applyRotations(r, {tr.w0, tr.w1});
  steps.applyHips(h, tr.v);
  EXPECT_LT(angleBetween(r[1], tr.rotations(100, 0.02)[1]), 1e-12);
  EXPECT_LT(length(h - tr.hips(100, 0.02)), 1e-12);
}

TEST(PoseFilter, AHalfLifeOutOfRangeIsRefused) {
  EXPECT_THROW(PoseFilter({-0.1}, 60), Error);
  EXPECT_THROW(PoseFilter({std::nan("")}, 60), Error);
  EXPECT_THROW(PoseFilter({0.05}, 0), Error);
}

// A joint swinging about a held posture (sin at 1 Hz, 0.4 rad about X, after a 0.5 rad turn about Z);
// the hips turning. Returns the swing's RMS angle about the posture over the second half.
double swingSpread(double gain, std::vector<Quat>* last = nullptr) {
  const double fps = 60;
  AmplitudeGain g({gain, 1.0}, fps);
  const Quat posture = fromRotationVector(Vec3{0, 0, 0.5});
  double sq = 0;
  int n = 0;
  for (int f = 0; f < 600; ++f) {
    const double t = f / fps;
    std::vector<Quat> r = {fromRotationVector(Vec3{0, 0.3 * t, 0}), posture * fromRotationVector(Vec3{0.4 * std::sin(2 * M_PI * t), 0, 0})};
    const Quat hips = r[0];
    g.apply(r);
    EXPECT_LT(angleBetween(r[0], hips), 1e-12) << "the hips (the heading) are left as they are";
    if (f >= 300) {
      const double a = angleBetween(r[1], posture);
      sq += a * a;
      ++n;
    }
    if (last) *last = r;
  }
  return std::sqrt(sq / n);
}

TEST(AmplitudeGain, ScalesTheSwingAboutThePostureItHolds) {
  const double plain = swingSpread(1.0);
  EXPECT_NEAR(plain, 0.4 / std::sqrt(2.0), 1e-6);  // gain 1: the pose as it is
  EXPECT_FALSE(AmplitudeGain({1.0, 1.0}, 60).enabled());
  // The running mean follows the posture, not the swing: the gain scales the swing about it.
  EXPECT_NEAR(swingSpread(1.5) / plain, 1.5, 0.08);
  EXPECT_NEAR(swingSpread(0.5) / plain, 0.5, 0.05);
}

TEST(AmplitudeGain, LeavesTheFixedJointsAsTheyAre) {
  AmplitudeGain g({2.0, 1.0}, 60, {0, 1, 0});
  const Quat a = fromRotationVector(Vec3{0.3, 0, 0}), b = fromRotationVector(Vec3{0, 0.2, 0});
  std::vector<Quat> r = {Quat{}, a, b};
  g.apply(r);  // the first frame starts the means
  r = {Quat{}, a * fromRotationVector(Vec3{0.1, 0, 0}), b * fromRotationVector(Vec3{0.1, 0, 0})};
  const std::vector<Quat> in = r;
  g.apply(r);
  EXPECT_LT(angleBetween(r[1], in[1]), 1e-12);  // fixed
  EXPECT_GT(angleBetween(r[2], in[2]), 0.05);   // scaled away from its mean
}

TEST(AmplitudeGain, RefusesGainsOutOfRange) {
  EXPECT_THROW(AmplitudeGain({0.1, 1.0}, 60), Error);
  EXPECT_THROW(AmplitudeGain({5.0, 1.0}, 60), Error);
  EXPECT_THROW(AmplitudeGain({1.5, 0.0}, 60), Error);
  EXPECT_THROW(AmplitudeGain({1.5, 1.0}, 0), Error);
}

}  // namespace
}  // namespace mocha
