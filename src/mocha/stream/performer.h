// A performer on a live stream: one sender's frames (VMC bones, Xsens segments, on the sender's
// own rig) through the humanoid retarget onto the model's joints, the streaming Characterizer,
// and out on the character's rig, one pose per frame of the stream.
//
// The clock. Once the stream's rate is known (PerformerOptions::stream_fps, or measured from its
// first frames' times), each frame has a slot: its time (the sender's, else its arrival) over the
// frame period, counted from the first frame. Slots are characterized in order, once each:
//   - a frame whose slot is already done is a duplicate (the same time) or late (reordered, or
//     come after its slot was held), and is dropped;
//   - slots a frame skips over were lost: the previous pose is pushed for each (held);
//   - when a slot's frame has not come half a period after it was due (on the receiver's clock,
//     which follows the sender's), tick() pushes the previous pose for it (held): a late or lost
//     frame never stops the output;
//   - after PerformerOptions::silence seconds of holding the performer falls silent (no output);
//     the next frame starts a new take (the characterizer reset), as does a sender whose clock
//     goes back (a restarted sender) or a stream whose skeleton changes (a new retarget).
// The floor. A sender's rig puts its toe joints at its own height above the sole, which the
// retarget does not carry; where the model records its data's floor (modelFloor), each take's
// poses are moved up or down once, at its first frame, so that the lower toe stands on that floor
// (a file's input is moved by its median over the clip instead: loadModelInput).
// Every case is counted (PerformerCounts, shown by `mocha live --status`).
#pragma once

#include <cmath>
#include <cstdint>
#include <deque>
#include <memory>
#include <string>
#include <vector>

#include "mocha/core/humanoid.h"
#include "mocha/core/retarget.h"
#include "mocha/format/model_bundle.h"
#include "mocha/runtime/characterizer.h"

namespace mocha::stream {

// One frame of a sender, on its own rig.
struct InputFrame {
  std::shared_ptr<const Skeleton> skeleton;  // the sender's rig (live::vmcSkeleton, live::mxtpSkeleton)
  std::vector<Quat> rotations;               // local, one per joint
  std::vector<Vec3> positions;               // local translations, metres (the root's: its world position)
  double time = std::nan("");                // the sender's clock, seconds; NaN: none (the arrival is used)
  double received = 0;                       // arrival, seconds on the receiver's steady clock
};

struct PerformerOptions {
  CharacterizerOptions characterizer;  // character, method, smoothing, foot IK ... (stream_fps is set here)
  HumanoidMapOptions humanoid;         // role overrides for a sender's rig whose names do not say them
  // The stream's rate in Hz; 0: measured from the first `rate_frames` frames (the median
  // interval of their times), which are not characterized.
  double stream_fps = 0;
  int rate_frames = 10;
  double silence = 1.0;       // seconds of holding before the performer falls silent
  // A slot waits at most this long (seconds since its frame came) for the characterizer; older
  // ones are dropped, counted, so that a machine too slow for the stream lags by this at most
  // instead of ever more (the characterizer then sees the stream jump ahead).
  double max_delay = 0.25;
  double restart_gap = 0.5;   // a sender's clock going back by more than this is a restart (s)
  // The retarget keeps the sender's planted feet planted as a file's input does
  // (format/network_motion.h: modelContacts); false: the plain retarget.
  bool keep_contacts = true;
};

struct PerformerCounts {
  long long frames = 0;      // frames received
  long long out = 0;         // poses characterized (and sent)
  long long held = 0;        // slots with no frame in time: the previous pose pushed
  long long lost = 0;        // of them, slots a later frame skipped over
  long long late = 0;        // frames whose slot was already done (reordered or after a hold)
  long long duplicates = 0;  // frames of a time already seen
  long long restarts = 0;    // the sender's clock went back
  long long resumed = 0;     // takes begun again after silence
  long long skeletons = 0;   // rigs met (1 + the changes)
  long long unmappable = 0;  // frames of a rig that is no humanoid (dropped)
  long long warmup = 0;      // frames spent measuring the rate
  long long dropped = 0;     // slots dropped unprocessed (waited over max_delay, or refused by the characterizer)
  std::string last_error;    // why the last rig or pose was refused
};

// Receive-to-send latencies (seconds) over the last 4,096 poses.
class LatencyStats {
 public:
  void add(double seconds);
  double percentile(double p) const;  // p in [0, 1]; NaN when empty
  size_t size() const { return v_.size(); }

 private:
  std::vector<double> v_;
  size_t next_ = 0;
};

// A slot waiting for the characterizer.
struct PendingPose {
  int64_t slot = 0;
  Pose source;          // on the model's network joints
  bool held = false;
  double received = 0;  // the frame's arrival (held: when it was held)
  std::shared_ptr<const InputFrame> input;  // the frame as it came (held: the one held)
};

// A characterized slot.
struct OutputPose {
  int64_t slot = 0;
  double time = 0;      // the slot's time on the stream's clock, seconds from the take's start
  bool held = false;
  double received = 0;
  Pose pose;            // on the character's skeleton (Characterizer::outputSkeleton())
  std::shared_ptr<const InputFrame> input;
};

class Performer {
 public:
  // Throws mocha::Error for an unknown character or a model that does not load.
  Performer(const ModelBundle& model, const PerformerOptions& options);

  // A frame came. Its slot (and any lost before it) is queued for the characterizer.
  void receive(const InputFrame& frame);
  // No frame came by `now`: holds the slots that are overdue (or falls silent), and drops the
  // slots that waited longer than max_delay.
  void tick(double now);
  // When the next slot falls due (+ half a period), for a receive loop's timeout; +inf while silent.
  double nextDeadline() const;

  // The slots waiting for the characterizer, oldest first: characterize() takes them one by one;
  // a Session batches them over performers (Characterizer::pushBatch) and calls finish().
  std::deque<PendingPose>& pending() { return pending_; }
  Characterizer& characterizer() { return *characterizer_; }
  OutputPose finish(const PendingPose& p, Pose characterized);
  void dropFront(const std::string& why);  // the oldest pending slot, refused
  // pending() through push() one at a time.
  std::vector<OutputPose> characterize();

  double streamFps() const { return fps_; }  // 0 until known
  bool silent() const { return silent_; }
  const PerformerCounts& counts() const { return counts_; }
  LatencyStats& latency() { return latency_; }
  const LatencyStats& latencyStats() const { return latency_; }
  // The rig the stream came in on (null before the first frame) and the one the output is on.
  std::shared_ptr<const Skeleton> inputSkeleton() const { return rig_skeleton_; }
  const Skeleton& outputSkeleton() const;
  // The model's rig of the output (for VMC: live::VmcPoser).
  const HumanoidRig& outputRig() const { return output_rig_; }

 private:
  void startTake(double frame_time, double received);
  void queue(int64_t slot, const Pose& source, bool held, double received, const std::shared_ptr<const InputFrame>& input);
  bool useRig(const std::shared_ptr<const Skeleton>& s);
  double frameTime(const InputFrame& f) const { return std::isfinite(f.time) ? f.time : f.received; }

  const ModelBundle& model_;
  PerformerOptions opt_;
  std::unique_ptr<Characterizer> characterizer_;
  HumanoidRig model_rig_, output_rig_;
  std::shared_ptr<const Skeleton> rig_skeleton_, refused_;
  HumanoidRig rig_;                           // the sender's (its skeleton the rig in use)
  std::unique_ptr<ContactRetarget> retarget_;  // at the stream's rate (30 Hz while it is measured)
  std::unique_ptr<ContactRetarget> makeRetarget(const HumanoidRig& rig) const;
  double fps_ = 0, period_ = 0;
  std::vector<double> rate_times_;  // the first frames' times, while measuring the rate
  // The take: slot = round((time - t0) / period); slot s is due at base + s * period.
  double t0_ = 0, base_ = 0, last_time_ = 0;
  int64_t done_ = -1;  // the newest slot queued
  bool in_take_ = false, silent_ = false;
  int64_t holds_in_row_ = 0;
  Pose last_source_;
  double floor_ = std::nan("");       // the model's data's floor (NaN: none recorded, no shift)
  double take_shift_ = std::nan("");  // the take's vertical shift, set by its first frame
  Vec3 up_{0, 1, 0};                  // the model rig's up (rigUp)
  std::shared_ptr<const InputFrame> last_input_;
  std::deque<PendingPose> pending_;
  PerformerCounts counts_;
  LatencyStats latency_;
  std::vector<Quat> scratch_rot_;
  std::vector<Vec3> scratch_pos_;
};

// Several performers, their pending slots characterized together: each round takes one slot from
// every performer that has one, and the performers whose characterizers batch together (one
// model, one precision) go through the networks as one batch; at most `max_rounds` rounds.
std::vector<std::pair<size_t, OutputPose>> characterizeAll(std::vector<Performer*>& performers, size_t max_rounds = SIZE_MAX);

}  // namespace mocha::stream
