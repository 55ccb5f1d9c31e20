#include "mocha/stream/performer.h"

#include <algorithm>
#include <limits>
#include <vector>

#include "mocha/core/error.h"
#include "mocha/format/network_motion.h"

namespace mocha::stream {

namespace {

bool sameRig(const Skeleton& a, const Skeleton& b) { return a.names == b.names && a.parents == b.parents; }

}  // namespace

void LatencyStats::add(double seconds) {
  constexpr size_t kKeep = 4096;
  if (v_.size() < kKeep) v_.push_back(seconds);
  else v_[next_] = seconds;
  next_ = (next_ + 1) % kKeep;
}

double LatencyStats::percentile(double p) const {
  if (v_.empty()) return std::nan("");
  std::vector<double> s = v_;
  const size_t k = std::min(s.size() - 1, size_t(std::clamp(p, 0.0, 1.0) * double(s.size() - 1) + 0.5));
  std::nth_element(s.begin(), s.begin() + std::ptrdiff_t(k), s.end());
  return s[k];
}

Performer::Performer(const ModelBundle& model, const PerformerOptions& options) : model_(model), opt_(options) {
  if (!(opt_.silence > 0) || !(opt_.restart_gap > 0) || !(opt_.max_delay > 0) || opt_.rate_frames < 2)
    fail("live: silence, restart gap and maximum delay must be positive, and the rate measured over at least 2 frames");
  if (opt_.stream_fps != 0 && !(opt_.stream_fps >= 1 && opt_.stream_fps <= 1000))
    fail("live: a stream rate of " + std::to_string(opt_.stream_fps) + " Hz is out of range (1 to 1000, or 0 to measure it)");
  opt_.characterizer.stream_fps = opt_.stream_fps;
  characterizer_ = std::make_unique<Characterizer>(model, opt_.characterizer);  // refuses an unknown character now
  if (opt_.stream_fps > 0) {
    fps_ = opt_.stream_fps;
    period_ = 1.0 / fps_;
  }
  model_rig_ = modelRig(model, characterizer_->inputSkeleton());
  output_rig_ = modelRig(model, characterizer_->outputSkeleton());
  floor_ = modelFloor(model);
  up_ = rigUp(model_rig_);
}

std::unique_ptr<ContactRetarget> Performer::makeRetarget(const HumanoidRig& rig) const {
  ContactRetargetOptions co = modelContacts(model_);
  if (!opt_.keep_contacts) co.contact_speed = 0;  // the plain retarget
  return std::make_unique<ContactRetarget>(rig, model_rig_, fps_ > 0 ? fps_ : 30.0, co);
}

const Skeleton& Performer::outputSkeleton() const { return characterizer_->outputSkeleton(); }

bool Performer::useRig(const std::shared_ptr<const Skeleton>& s) {
  if (rig_skeleton_ && (s == rig_skeleton_ || sameRig(*s, *rig_skeleton_))) return true;
  if (refused_ && (s == refused_ || sameRig(*s, *refused_))) return false;  // refused already: not mapped again each frame
  try {
    HumanoidRig in{*s, mapHumanoid(*s, "the stream", opt_.humanoid), {}};
    retarget_ = makeRetarget(in);
    rig_ = std::move(in);
  } catch (const Error& e) {
    counts_.last_error = e.what();
    refused_ = s;
    return false;
  }
  const bool change = rig_skeleton_ != nullptr;
  rig_skeleton_ = s;
  ++counts_.skeletons;
  if (change) in_take_ = false;  // a new rig: a new take
  return true;
}

void Performer::receive(const InputFrame& f) {
  ++counts_.frames;
  if (!f.skeleton || int(f.rotations.size()) != f.skeleton->size() || int(f.positions.size()) != f.skeleton->size()) {
    ++counts_.unmappable;
    counts_.last_error = "a frame whose pose does not fit its skeleton";
    return;
  }
  if (!useRig(f.skeleton)) {
    ++counts_.unmappable;
    return;
  }
  const double t = frameTime(f);
  if (fps_ == 0) {
    // The rate: the median interval of the first frames' times (those that move forward).
    ++counts_.warmup;
    if (rate_times_.empty() || t > rate_times_.back()) rate_times_.push_back(t);
    if (int(rate_times_.size()) < opt_.rate_frames) return;
    std::vector<double> d;
    for (size_t k = 1; k < rate_times_.size(); ++k) d.push_back(rate_times_[k] - rate_times_[k - 1]);
    std::nth_element(d.begin(), d.begin() + std::ptrdiff_t(d.size() / 2), d.end());
    fps_ = std::clamp(1.0 / d[d.size() / 2], 1.0, 1000.0);
    // Times sent as float32 seconds (VMC) measure 30 Hz as 30.000002: a rate within 0.1 % of a
    // whole number of Hz is taken to be that number.
    if (std::abs(fps_ - std::round(fps_)) < 1e-3 * fps_) fps_ = std::round(fps_);
    period_ = 1.0 / fps_;
    rate_times_.clear();
    opt_.characterizer.stream_fps = fps_;
    characterizer_->setStreamFps(fps_);
    retarget_ = makeRetarget(rig_);  // at the measured rate
    return;
  }
  // The frame on the model's joints, once its slot is known (the retarget's contacts go by the
  // slots' times, not by arrivals, which come in bursts; a dropped duplicate or late frame must
  // not reach it).
  const int J = model_rig_.skeleton.size();
  Pose src;
  auto retarget = [&](int64_t slot) {
    src.rotations.resize(size_t(J));
    src.positions.resize(size_t(J));
    retarget_->applyFrame(f.rotations.data(), f.positions.data(), src.rotations.data(), src.positions.data(), double(slot) * period_);
  };
  auto in = std::make_shared<const InputFrame>(f);
  if (!in_take_) {
    startTake(t, f.received);
    retarget(0);
    queue(0, src, false, f.received, in);
  } else if (t < last_time_ - opt_.restart_gap || !(std::abs(t - t0_) < 1e9)) {
    // The sender's clock went back (it restarted), or to a time no take reaches (a clock that
    // jumped by decades would count slots past any integer).
    ++counts_.restarts;
    startTake(t, f.received);
    retarget(0);
    queue(0, src, false, f.received, in);
  } else {
    const int64_t slot = std::llround((t - t0_) / period_);
    if (slot <= done_) {
      if (std::abs(t - last_time_) < 1e-9) ++counts_.duplicates;
      else ++counts_.late;
      return;
    }
    if (silent_ || double(slot - done_) * period_ > opt_.silence) {
      // Back after silence (or a gap as long): a new take.
      ++counts_.resumed;
      startTake(t, f.received);
      retarget(0);
      queue(0, src, false, f.received, in);
    } else {
      retarget(slot);
      for (int64_t s = done_ + 1; s < slot; ++s) {
        ++counts_.held;
        ++counts_.lost;
        queue(s, last_source_, true, f.received, last_input_);
      }
      queue(slot, src, false, f.received, in);
      // The receiver's clock follows the sender's: slots fall due by the earliest arrivals,
      // allowed to drift later by 0.2 % of a period per frame.
      base_ = std::min(base_ + 0.002 * period_, f.received - double(slot) * period_);
    }
  }
  last_source_ = std::move(src);
  last_input_ = std::move(in);
  last_time_ = t;
  holds_in_row_ = 0;
}

void Performer::tick(double now) {
  while (!pending_.empty() && now - pending_.front().received > opt_.max_delay) {
    pending_.pop_front();
    ++counts_.dropped;
  }
  if (!in_take_ || silent_ || fps_ == 0) return;
  while (now > base_ + (double(done_) + 1.5) * period_) {
    if (double(holds_in_row_ + 1) * period_ > opt_.silence) {
      silent_ = true;
      return;
    }
    ++counts_.held;
    ++holds_in_row_;
    queue(done_ + 1, last_source_, true, now, last_input_);
  }
}

double Performer::nextDeadline() const {
  if (!in_take_ || silent_ || fps_ == 0) return std::numeric_limits<double>::infinity();
  return base_ + (double(done_) + 1.5) * period_;
}

void Performer::startTake(double frame_time, double received) {
  t0_ = frame_time;
  base_ = received;
  done_ = -1;
  in_take_ = true;
  silent_ = false;
  holds_in_row_ = 0;
  pending_.clear();
  take_shift_ = std::nan("");
  characterizer_->reset();
  retarget_->reset();
}

void Performer::queue(int64_t slot, const Pose& source, bool held, double received, const std::shared_ptr<const InputFrame>& input) {
  pending_.push_back({slot, source, held, received, input});
  if (std::isfinite(floor_)) {
    // The take's shift from its first pose: its lower toe onto the model's floor.
    Pose& p = pending_.back().source;
    if (std::isnan(take_shift_)) {
      Motion one;
      one.skeleton = model_rig_.skeleton;
      one.resize(1);
      std::copy(p.rotations.begin(), p.rotations.end(), one.rotations.begin());
      std::copy(p.positions.begin(), p.positions.end(), one.positions.begin());
      take_shift_ = floor_ - floorHeight(one, model_rig_.map, up_);  // the file's rule, on one frame
    }
    for (int j = 0; j < model_rig_.skeleton.size(); ++j)
      if (model_rig_.skeleton.parents[j] < 0) p.positions[size_t(j)] = p.positions[size_t(j)] + up_ * take_shift_;
  }
  done_ = slot;
  // Bounded: at most 2 s of slots wait (a characterizer that cannot keep up drops the oldest).
  while (double(pending_.size()) > std::max(4.0, 2 * fps_)) {
    pending_.pop_front();
    ++counts_.dropped;
  }
}

OutputPose Performer::finish(const PendingPose& p, Pose characterized) {
  ++counts_.out;
  return {p.slot, double(p.slot) * period_, p.held, p.received, std::move(characterized), p.input};
}

void Performer::dropFront(const std::string& why) {
  if (pending_.empty()) return;
  pending_.pop_front();
  ++counts_.dropped;
  counts_.last_error = why;
}

std::vector<OutputPose> Performer::characterize() {
  std::vector<OutputPose> out;
  while (!pending_.empty()) {
    try {
      Pose o = characterizer_->push(pending_.front().source);
      out.push_back(finish(pending_.front(), std::move(o)));
      pending_.pop_front();
    } catch (const Error& e) {
      dropFront(e.what());
    }
  }
  return out;
}

std::vector<std::pair<size_t, OutputPose>> characterizeAll(std::vector<Performer*>& ps, size_t max_rounds) {
  std::vector<std::pair<size_t, OutputPose>> out;
  for (size_t round = 0; round < max_rounds; ++round) {
    std::vector<size_t> ready;
    for (size_t i = 0; i < ps.size(); ++i)
      if (!ps[i]->pending().empty()) ready.push_back(i);
    if (ready.empty()) return out;
    std::vector<bool> taken(ready.size(), false);
    for (size_t a = 0; a < ready.size(); ++a) {
      if (taken[a]) continue;
      std::vector<size_t> group;
      for (size_t b = a; b < ready.size(); ++b)
        if (!taken[b] && ps[ready[b]]->characterizer().batchesWith(ps[ready[a]]->characterizer())) {
          group.push_back(ready[b]);
          taken[b] = true;
        }
      std::vector<Characterizer*> cs;
      std::vector<Pose> src;
      for (size_t i : group) {
        cs.push_back(&ps[i]->characterizer());
        src.push_back(ps[i]->pending().front().source);
      }
      std::vector<Pose> poses;
      try {
        poses = Characterizer::pushBatch(cs, src);
      } catch (const Error& e) {
        // A pose the characterizer refuses: the batch's slots go one by one, so only it is lost.
        for (size_t i : group) {
          try {
            Pose o = ps[i]->characterizer().push(ps[i]->pending().front().source);
            out.emplace_back(i, ps[i]->finish(ps[i]->pending().front(), std::move(o)));
            ps[i]->pending().pop_front();
          } catch (const Error& e1) {
            ps[i]->dropFront(e1.what());
          }
        }
        continue;
      }
      for (size_t k = 0; k < group.size(); ++k) {
        Performer& p = *ps[group[k]];
        out.emplace_back(group[k], p.finish(p.pending().front(), std::move(poses[k])));
        p.pending().pop_front();
      }
    }
  }
  return out;
}

}  // namespace mocha::stream
