#include "mocha/stream/performer.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include "mocha/core/error.h"
#include "mocha/format/model_bundle.h"
#include "mocha/format/network_motion.h"
#include "model_fixtures.h"
#include "test_util.h"

namespace mocha::stream {
namespace {

// A sender on the test rig (T-pose, Y up): frame k of a synthetic motion at 30 Hz, its time on
// the sender's clock k / 30 + offset, received `delay` later.
struct Sender {
  std::shared_ptr<const Skeleton> rig = std::make_shared<const Skeleton>(test::mochaSkeleton());
  Motion m = test::syntheticMotion(*rig, 400, 30, 4);
  InputFrame frame(int k, double time_offset = 0, double delay = 0.002) const {
    InputFrame f;
    f.skeleton = rig;
    const int J = rig->size(), src = k % m.frames;
    f.rotations.assign(m.rotations.begin() + src * J, m.rotations.begin() + (src + 1) * J);
    f.positions.assign(m.positions.begin() + src * J, m.positions.begin() + (src + 1) * J);
    f.time = k / 30.0 + time_offset;
    f.received = 100 + k / 30.0 + delay;
    return f;
  }
};

PerformerOptions toyOptions(const std::string& character = "proud") {
  PerformerOptions o;
  o.characterizer.character = character;
  return o;
}

const ModelBundle& toyModel() {
  static const ModelBundle b = readModelBundle(test::toyCharacterBundle());
  return b;
}

TEST(Performer, MeasuresTheRateThenGivesOnePosePerFrame) {
  Performer p(toyModel(), toyOptions());
  Sender s;
  std::vector<OutputPose> out;
  for (int k = 0; k < 40; ++k) {
    p.receive(s.frame(k));
    p.tick(s.frame(k).received);
    for (OutputPose& o : p.characterize()) out.push_back(std::move(o));
  }
  EXPECT_NEAR(p.streamFps(), 30, 1e-6);
  EXPECT_EQ(p.counts().warmup, 10);
  ASSERT_EQ(out.size(), 30u);
  for (size_t k = 0; k < out.size(); ++k) {
    EXPECT_EQ(out[k].slot, int64_t(k));
    EXPECT_FALSE(out[k].held);
    ASSERT_EQ(out[k].pose.rotations.size(), size_t(p.outputSkeleton().size()));
    for (const Quat& q : out[k].pose.rotations) EXPECT_NEAR(std::sqrt(dot(q, q)), 1, 1e-5);
  }
  EXPECT_EQ(p.counts().held + p.counts().late + p.counts().duplicates, 0);
  EXPECT_EQ(p.counts().out, 30);
  EXPECT_EQ(p.counts().skeletons, 1);
}

TEST(Performer, LostLateDuplicateAndReorderedFramesAreCountedAndTheSlotsStayInOrder) {
  PerformerOptions o = toyOptions();
  o.stream_fps = 30;  // known: no warm-up
  Performer p(toyModel(), o);
  Sender s;
  std::vector<OutputPose> out;
  auto give = [&](int k) {
    p.receive(s.frame(k));
    for (OutputPose& x : p.characterize()) out.push_back(std::move(x));
  };
  for (int k = 0; k < 5; ++k) give(k);
  give(6);   // 5 lost: held
  give(6);   // a duplicate
  give(8);   // 7 ...
  give(7);   // ... comes after 8: late
  give(9);
  EXPECT_EQ(p.counts().lost, 2);
  EXPECT_EQ(p.counts().held, 2);
  EXPECT_EQ(p.counts().duplicates, 1);
  EXPECT_EQ(p.counts().late, 1);
  ASSERT_EQ(out.size(), 10u);
  for (size_t k = 0; k < out.size(); ++k) {
    EXPECT_EQ(out[k].slot, int64_t(k));
    EXPECT_EQ(out[k].held, k == 5 || k == 7) << k;
  }
}

TEST(Performer, SilenceIsHeldThenStopsAndTheNextFrameStartsANewTake) {
  PerformerOptions o = toyOptions();
  o.stream_fps = 30;
  o.silence = 0.5;
  Performer p(toyModel(), o);
  Sender s;
  for (int k = 0; k < 3; ++k) p.receive(s.frame(k));
  // Nothing for a second: held at the stream's rate for 0.5 s, then silent.
  const double last = s.frame(2).received;
  size_t out = 0;
  for (double t = last; t < last + 1.0; t += 0.005) {
    p.tick(t);
    out += p.characterize().size();
  }
  EXPECT_TRUE(p.silent());
  EXPECT_EQ(p.counts().held, 15);  // 0.5 s at 30 Hz
  EXPECT_EQ(out, 18u);
  EXPECT_EQ(p.counts().dropped, 0);
  EXPECT_TRUE(std::isinf(p.nextDeadline()));
  p.receive(s.frame(60));
  EXPECT_FALSE(p.silent());
  EXPECT_EQ(p.counts().resumed, 1);
  const std::vector<OutputPose> again = p.characterize();
  ASSERT_EQ(again.size(), 1u);
  EXPECT_EQ(again[0].slot, 0);  // a new take
  // A sender that restarts (its clock back to 0) begins a take too.
  p.receive(s.frame(61));
  p.receive(s.frame(0, -50));
  EXPECT_EQ(p.counts().restarts, 1);
  // A clock that jumps to a time no take reaches (hostile or broken): a restart too, no overflow.
  p.receive(s.frame(1, 1e300));
  EXPECT_EQ(p.counts().restarts, 2);
  p.receive(s.frame(2, -1e300));
  EXPECT_EQ(p.counts().restarts, 3);
}

// Where the model records its data's floor, each take stands on it from its first frame: a sender
// whose whole rig is 0.5 m higher is characterized as the one on the floor; without a floor the
// two differ. (The shipped model: the toy model's networks do not answer the hips' height.)
TEST(Performer, ATakeStandsOnTheModelsFloor) {
  const std::string shipped = std::string(MOCHA_SOURCE_DIR) + "/models/mocha-cpu.mocha";
  if (!std::filesystem::exists(shipped)) GTEST_SKIP() << "needs models/mocha-cpu.mocha: skipped";
  const ModelBundle model = readModelBundle(shipped);
  ASSERT_TRUE(std::isfinite(modelFloor(model))) << shipped << " records no floor";
  for (const bool floor : {true, false}) {
    ModelBundle b = model;
    if (!floor) b.metadata_json = "{}";
    std::vector<Pose> outs[2];
    for (int raised = 0; raised < 2; ++raised) {
      PerformerOptions o = toyOptions("feminine");
      o.stream_fps = 30;
      o.characterizer.foot_ik = false;  // the network's own legs
      Performer p(b, o);
      Sender s;
      for (int k = 0; k < 20; ++k) {
        InputFrame f = s.frame(k);
        if (raised) f.positions[0] = f.positions[0] + Vec3{0, 0.5, 0};
        p.receive(f);
        p.tick(f.received);
        for (OutputPose& out : p.characterize()) outs[raised].push_back(std::move(out.pose));
      }
    }
    ASSERT_EQ(outs[0].size(), 20u);
    ASSERT_EQ(outs[1].size(), 20u);
    double worst = 0;
    for (size_t k = 0; k < outs[0].size(); ++k)
      for (size_t j = 0; j < outs[0][k].positions.size(); ++j)
        worst = std::max(worst, length(outs[0][k].positions[j] - outs[1][k].positions[j]));
    if (floor) {
      EXPECT_LT(worst, 1e-3) << "the raised sender is not put on the floor";
    } else {
      EXPECT_GT(worst, 0.01) << "without a floor the raise should show";
    }
  }
}

TEST(Performer, ASlotThatWaitsTooLongIsDropped) {
  PerformerOptions o = toyOptions();
  o.stream_fps = 30;
  o.max_delay = 0.1;
  Performer p(toyModel(), o);
  Sender s;
  for (int k = 0; k < 10; ++k) p.receive(s.frame(k));  // a characterizer that never had time
  p.tick(s.frame(9).received);
  EXPECT_EQ(p.counts().dropped, 6);  // frames 0-5 came over 0.1 s before frame 9
  EXPECT_EQ(p.characterize().size(), 4u);
}

TEST(Performer, ASkeletonChangeRetargetsAndARigThatIsNoHumanoidIsRefused) {
  PerformerOptions o = toyOptions();
  o.stream_fps = 30;
  Performer p(toyModel(), o);
  Sender s;
  for (int k = 0; k < 3; ++k) p.receive(s.frame(k));
  // The same body from another sender: its bones scaled (a new rig object, other offsets).
  Skeleton big = *s.rig;
  for (Vec3& off : big.offsets) off = off * 1.2;
  big.names[5] = "Spine_new";  // a rig of other names
  Sender t;
  t.rig = std::make_shared<const Skeleton>(big);
  p.receive(t.frame(3));
  EXPECT_EQ(p.counts().skeletons, 2);
  // Legs without feet or hips: refused, counted, nothing queued, and refused once (not mapped
  // again for every frame).
  Skeleton stick;
  stick.addJoint("root", -1, {0, 1, 0});
  stick.addJoint("tip", 0, {0, 0.5, 0});
  Sender u;
  u.rig = std::make_shared<const Skeleton>(stick);
  u.m = test::syntheticMotion(stick, 10, 30, 1);
  const size_t before = p.characterize().size();
  (void)before;
  for (int k = 4; k < 8; ++k) p.receive(u.frame(k));
  EXPECT_EQ(p.counts().unmappable, 4);
  EXPECT_FALSE(p.counts().last_error.empty());
  EXPECT_TRUE(p.characterize().empty());
  // A frame whose pose does not fit its skeleton.
  InputFrame bad = s.frame(9);
  bad.rotations.pop_back();
  p.receive(bad);
  EXPECT_EQ(p.counts().unmappable, 5);
}

// A sender whose legs are not the model's (a longer thigh on a shorter shin, as long a leg)
// crouches on planted feet: its hips go back as they sink. The retarget keeps its toes where they
// stand on the model's legs (the plain retarget slides them back with the hips).
TEST(Performer, TheRetargetKeepsTheSendersPlantedFeet) {
  Skeleton legs = test::mochaSkeleton();
  for (const char* side : {"Left", "Right"}) {
    legs.offsets[legs.find(std::string(side) + "Leg")] = {0, -0.50, 0};
    legs.offsets[legs.find(std::string(side) + "Foot")] = {0, -0.34, 0};
  }
  Sender s;
  s.rig = std::make_shared<const Skeleton>(legs);
  s.m = test::syntheticMotion(legs, 60, 30, 4);
  for (int f = 0; f < s.m.frames; ++f) {
    const double theta = 0.7 * (0.5 - 0.5 * std::cos(2 * kPi * f / (s.m.frames - 1)));
    for (int j = 0; j < legs.size(); ++j) {
      s.m.rotation(f, j) = Quat();
      s.m.position(f, j) = legs.offsets[j];
    }
    for (const char* side : {"Left", "Right"}) {
      s.m.rotation(f, legs.find(std::string(side) + "UpLeg")) = quatFromAxisAngle({1, 0, 0}, -theta);
      s.m.rotation(f, legs.find(std::string(side) + "Leg")) = quatFromAxisAngle({1, 0, 0}, 2 * theta);
      s.m.rotation(f, legs.find(std::string(side) + "Foot")) = quatFromAxisAngle({1, 0, 0}, -theta);
    }
    // The thigh puts the ankle 0.16 sin(theta) ahead of the hips: the hips go back as much.
    s.m.position(f, 0) = Vec3{0, 0.95 - 0.84 * (1 - std::cos(theta)), -0.16 * std::sin(theta)};
  }
  auto drift = [&](bool keep, int lose_every = 0) {  // the furthest the model's left toe gets along the floor
    PerformerOptions o = toyOptions();
    o.stream_fps = 30;
    o.keep_contacts = keep;
    Performer p(toyModel(), o);
    const Skeleton& net = p.characterizer().inputSkeleton();
    const int toe = net.find("LeftToeBase");
    Motion one;
    one.skeleton = net;
    one.resize(1);
    std::vector<Vec3> gp;
    std::vector<Quat> gr;
    Vec3 first;
    double worst = 0;
    for (int k = 0; k < s.m.frames; ++k) {
      if (lose_every > 0 && k % lose_every == lose_every - 1) continue;  // lost on the way
      p.receive(s.frame(k));
      const Pose& src = p.pending().back().source;
      std::copy(src.rotations.begin(), src.rotations.end(), one.rotations.begin());
      std::copy(src.positions.begin(), src.positions.end(), one.positions.begin());
      forwardKinematics(one, 0, gp, gr);
      if (k == 0) first = gp[size_t(toe)];
      worst = std::max(worst, std::hypot(gp[size_t(toe)].x - first.x, gp[size_t(toe)].z - first.z));
      p.characterize();
    }
    return worst;
  };
  EXPECT_GT(drift(false), 0.08);
  EXPECT_LT(drift(true), 0.01);
  EXPECT_LT(drift(true, 5), 0.01);  // every fifth frame lost: the lock holds across the gaps
}

TEST(Performer, PerformersBatchedGiveWhatEachGivesAlone) {
  // Three performers (two characters) through characterizeAll, against three alone.
  Sender s;
  std::vector<std::unique_ptr<Performer>> together, alone;
  for (const char* c : {"proud", "giant", "proud"}) {
    PerformerOptions o = toyOptions(c);
    o.stream_fps = 30;
    together.push_back(std::make_unique<Performer>(toyModel(), o));
    alone.push_back(std::make_unique<Performer>(toyModel(), o));
  }
  std::vector<Performer*> ps;
  for (auto& p : together) ps.push_back(p.get());
  double worst = 0;
  size_t outputs = 0;
  for (int k = 0; k < 24; ++k) {
    for (size_t i = 0; i < 3; ++i) {
      together[i]->receive(s.frame(k + int(i) * 50));
      alone[i]->receive(s.frame(k + int(i) * 50));
    }
    auto batched = characterizeAll(ps);
    ASSERT_EQ(batched.size(), 3u);
    for (auto& [i, o] : batched) {
      const std::vector<OutputPose> one = alone[i]->characterize();
      ASSERT_EQ(one.size(), 1u);
      for (size_t j = 0; j < o.pose.rotations.size(); ++j) {
        worst = std::max(worst, angleBetween(o.pose.rotations[j], one[0].pose.rotations[j]));
        worst = std::max(worst, length(o.pose.positions[j] - one[0].pose.positions[j]));
      }
      ++outputs;
    }
  }
  EXPECT_EQ(outputs, 72u);
  EXPECT_LT(worst, 1e-3);
}

TEST(LatencyStats, PercentilesOverTheNewest) {
  LatencyStats l;
  EXPECT_TRUE(std::isnan(l.percentile(0.5)));
  for (int k = 1; k <= 100; ++k) l.add(k);
  EXPECT_NEAR(l.percentile(0.5), 50, 1);
  EXPECT_NEAR(l.percentile(0.99), 99, 1);
  for (int k = 0; k < 10000; ++k) l.add(1);
  EXPECT_EQ(l.size(), 4096u);
  EXPECT_EQ(l.percentile(0.99), 1);
}

}  // namespace
}  // namespace mocha::stream
