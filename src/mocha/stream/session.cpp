#include "mocha/stream/session.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "mocha/core/error.h"
#include "mocha/format/bvh.h"
#include "mocha/live/mxtp.h"
#include "mocha/live/udp.h"
#include "mocha/live/vmc_rig.h"

namespace mocha::stream {

namespace {

double nowSeconds() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

// One input socket and what it has heard.
struct Input {
  std::string url, scheme, character;
  std::unique_ptr<live::UdpSocket> socket;
  live::VmcFrame vmc;     // VMC: the sender's bones so far
  live::VmcCounts vmc_counts;
  uint32_t vmc_mask = 0;  // which humanoid bones the current rig has
  std::shared_ptr<const Skeleton> vmc_rig;
  live::MxtpReader mxtp;
  long long truncated = 0, refused_rigs = 0;
  std::string rig_error;
};

// One performer: its characterizer, where its output goes, its recordings.
struct Seat {
  size_t input = 0;
  int mxtp_character = -1;
  std::shared_ptr<const Skeleton> mxtp_rig;
  std::unique_ptr<Performer> performer;
  live::UdpAddress out;
  std::unique_ptr<live::VmcPoser> poser;
  Motion pose_scratch;
  long long send_errors = 0;
  std::unique_ptr<BvhRecorder> rec_in, rec_out;
  std::shared_ptr<const Skeleton> rec_in_rig;
  int takes = 0;
  std::string name;  // for file names and status lines
};

}  // namespace

struct LiveSession::Impl {
  const ModelBundle& model;
  LiveSessionOptions opt;
  std::vector<live::UdpAddress> outs;
  std::vector<Input> inputs;
  std::vector<Seat> seats;
  std::vector<std::string> recorded;
  std::vector<unsigned char> buffer = std::vector<unsigned char>(65536);
  std::string record_error;

  Impl(const ModelBundle& m, const LiveSessionOptions& o) : model(m), opt(o) {
    if (o.inputs.empty()) fail("live: at least one input (--in)");
    if (o.outputs.empty()) fail("live: where to send the characterized stream (--out vmc://HOST:PORT) is needed");
    if (o.characters.empty()) fail("live: the target character (--character) is needed (see 'mocha characters')");
    if (o.characters.size() != 1 && o.characters.size() != o.inputs.size())
      fail("live: give one character for every performer or one per input (" + std::to_string(o.inputs.size()) + " inputs, " +
           std::to_string(o.characters.size()) + " characters)");
    if (o.outputs.size() != 1 && o.outputs.size() != o.inputs.size())
      fail("live: give one output (performer k then goes to its port + k) or one per input");
    for (const std::string& url : o.outputs) {
      std::string scheme, error;
      live::UdpAddress addr;
      if (!live::parseUdpAddress(url, addr, error, &scheme)) fail("--out: " + error);
      if (scheme != "vmc") fail("--out: '" + url + "': the output is a VMC stream (vmc://HOST:PORT)");
      outs.push_back(addr);
    }
    std::vector<live::UdpAddress> addrs;
    for (size_t k = 0; k < o.inputs.size(); ++k) {
      Input in;
      in.url = o.inputs[k];
      std::string error;
      live::UdpAddress addr;
      if (!live::parseUdpAddress(in.url, addr, error, &in.scheme, true)) fail("--in: " + error);
      if (in.scheme != "vmc" && in.scheme != "mxtp") fail("--in: '" + in.url + "': the inputs are vmc://HOST:PORT and mxtp://HOST:PORT");
      in.character = o.characters.size() == 1 ? o.characters[0] : o.characters[k];
      inputs.push_back(std::move(in));
      addrs.push_back(addr);
    }
    // Every character is loaded before anything listens (an unknown one fails here): a VMC input's
    // performer now; an MXTP input's performers come with their character ids, so its character
    // is checked alone where no performer has loaded it.
    for (size_t k = 0; k < inputs.size(); ++k)
      if (inputs[k].scheme == "vmc") addSeat(k, -1);
    for (const Input& in : inputs) {
      bool loaded = false;
      for (const Seat& s : seats) loaded = loaded || inputs[s.input].character == in.character;
      if (loaded) continue;
      PerformerOptions po = o.performer;
      po.characterizer.character = in.character;
      Performer check(model, po);
    }
    if (!o.record_dir.empty()) {
      std::error_code ec;
      std::filesystem::create_directories(o.record_dir, ec);
      if (!std::filesystem::is_directory(o.record_dir)) fail("--record: cannot make the folder " + o.record_dir);
    }
    for (size_t k = 0; k < inputs.size(); ++k) {
      inputs[k].socket = std::make_unique<live::UdpSocket>(addrs[k]);
      inputs[k].socket->setReceiveBuffer(o.receive_buffer);
    }
  }

  Seat* addSeat(size_t input, int mxtp_character) {
    if (int(seats.size()) >= opt.max_performers) return nullptr;
    Seat s;
    s.input = input;
    s.mxtp_character = mxtp_character;
    PerformerOptions po = opt.performer;
    po.characterizer.character = inputs[input].character;
    s.performer = std::make_unique<Performer>(model, po);
    const size_t k = seats.size();
    s.out = outs.size() == 1 ? outs[0] : outs[input];
    if (outs.size() == 1) s.out.port = outs[0].port + int(k);
    if (s.out.port > 65535) fail("--out: performer " + std::to_string(k + 1) + "'s port " + std::to_string(s.out.port) + " is over 65535");
    s.poser = std::make_unique<live::VmcPoser>(s.performer->outputRig());
    s.pose_scratch.skeleton = s.performer->outputSkeleton();
    s.pose_scratch.resize(1);
    s.name = "performer" + std::to_string(k + 1);
    seats.push_back(std::move(s));
    return &seats.back();
  }

  void step(double timeout) {
    double now = nowSeconds();
    double deadline = now + std::max(0.0, timeout);
    for (const Seat& s : seats) deadline = std::min(deadline, s.performer->nextDeadline());
    std::vector<live::UdpSocket*> sockets;
    for (Input& in : inputs) sockets.push_back(in.socket.get());
    if (live::UdpSocket::waitAny(sockets, int(std::ceil(std::max(0.0, deadline - now) * 1000))) >= 0) {
      // Everything waiting on every socket (bounded, so that the output keeps its turn).
      for (size_t i = 0; i < inputs.size(); ++i)
        for (int k = 0; k < 256; ++k) {
          bool truncated = false;
          const long n = inputs[i].socket->receive(buffer.data(), buffer.size(), 0, &truncated);
          if (n < 0) break;
          if (truncated) {
            ++inputs[i].truncated;
            continue;
          }
          onDatagram(i, buffer.data(), size_t(n), nowSeconds());
        }
    }
    now = nowSeconds();
    for (Seat& s : seats) s.performer->tick(now);
    characterizeAndSend();
  }

  void onDatagram(size_t i, const unsigned char* data, size_t n, double now) {
    Input& in = inputs[i];
    if (in.scheme == "vmc") {
      const long long bones_before = in.vmc_counts.bones;
      // A frame: a datagram that moved bones (VMC senders bundle a frame's bones with its time).
      if (!live::readVmcDatagram(data, n, in.vmc, in.vmc_counts) || in.vmc_counts.bones == bones_before) return;
      Seat* seat = nullptr;
      for (Seat& s : seats)
        if (s.input == i) seat = &s;
      if (!seat) return;
      uint32_t mask = 0;
      for (int r = 0; r < kHumanoidRoles; ++r)
        if (in.vmc.bone(live::unityBoneName(HumanoidRole(r)))) mask |= 1u << r;
      if (mask != in.vmc_mask || !in.vmc_rig) {
        try {
          in.vmc_rig = std::make_shared<const Skeleton>(live::vmcSkeleton(in.vmc));
          in.vmc_mask = mask;
        } catch (const Error& e) {
          // Not (yet) a humanoid: the sender may still be sending its first bones.
          ++in.refused_rigs;
          in.rig_error = e.what();
          in.vmc_rig = nullptr;
          return;
        }
      }
      InputFrame f;
      f.skeleton = in.vmc_rig;
      f.rotations.resize(size_t(in.vmc_rig->size()));
      f.positions.resize(size_t(in.vmc_rig->size()));
      live::vmcPose(in.vmc, *in.vmc_rig, f.rotations.data(), f.positions.data());
      f.time = in.vmc.time;
      f.received = now;
      seat->performer->receive(f);
      return;
    }
    std::vector<live::MxtpPose> poses;
    in.mxtp.read(data, n, poses);
    for (const live::MxtpPose& p : poses) {
      if (!p.complete()) {
        ++in.refused_rigs;
        in.rig_error = "an Xsens pose without all 23 body segments";
        continue;
      }
      Seat* seat = nullptr;
      for (Seat& s : seats)
        if (s.input == i && s.mxtp_character == p.character) seat = &s;
      // A character's rig from its first pose, and again after a pose whose rig was refused (a
      // sender that starts with a degenerate pose, or a datagram that only looks like one). A
      // character id gets a performer only once its rig is a humanoid: hostile datagrams cannot
      // take the performers' places.
      if (!seat || !seat->mxtp_rig) {
        std::shared_ptr<const Skeleton> rig;
        try {
          const Skeleton sk = live::mxtpSkeleton(p);
          standingTPose(HumanoidRig{sk, mapHumanoid(sk, "the Xsens stream", opt.performer.humanoid), {}});
          rig = std::make_shared<const Skeleton>(sk);
        } catch (const Error& e) {
          ++in.refused_rigs;
          in.rig_error = e.what();
          continue;
        }
        if (!seat && !(seat = addSeat(i, p.character))) continue;  // performers full
        seat->mxtp_rig = rig;
      }
      InputFrame f;
      f.skeleton = seat->mxtp_rig;
      f.rotations.resize(live::kMxtpSegments);
      f.positions.resize(live::kMxtpSegments);
      live::mxtpLocalPose(p, *seat->mxtp_rig, f.rotations.data(), f.positions.data());
      f.time = double(p.time_ms) / 1000.0;
      f.received = now;
      seat->performer->receive(f);
    }
  }

  void characterizeAndSend() {
    std::vector<Performer*> ps;
    for (Seat& s : seats) ps.push_back(s.performer.get());
    for (auto& [k, o] : characterizeAll(ps, 1)) {
      Seat& s = seats[k];
      const int J = s.pose_scratch.joints();
      for (int j = 0; j < J; ++j) {
        s.pose_scratch.rotation(0, j) = o.pose.rotations[size_t(j)];
        s.pose_scratch.position(0, j) = o.pose.positions[size_t(j)];
      }
      live::VmcFrame frame = s.poser->frame(s.pose_scratch, 0);
      frame.time = o.time;
      const std::string d = live::encodeVmcFrame(frame);
      try {
        inputs[s.input].socket->sendTo(s.out, d.data(), d.size());
      } catch (const Error&) {
        ++s.send_errors;  // nobody listening there yet: the stream goes on
      }
      if (!o.held) s.performer->latency().add(nowSeconds() - o.received);
      record(s, o);
    }
  }

  void record(Seat& s, const OutputPose& o) {
    if (opt.record_dir.empty() || !o.input) return;
    const double dt = 1.0 / s.performer->streamFps();
    try {
      if (!s.rec_in || s.rec_in_rig != o.input->skeleton) {
        // The first frame, or a new rig: new files.
        closeRecordings(s);
        ++s.takes;
        const std::string stem = opt.record_dir + "/" + s.name + (s.takes > 1 ? "-" + std::to_string(s.takes) : "");
        s.rec_in = std::make_unique<BvhRecorder>(stem + "-input.bvh", *o.input->skeleton, dt);
        s.rec_out = std::make_unique<BvhRecorder>(stem + "-output.bvh", s.performer->outputSkeleton(), dt);
        s.rec_in_rig = o.input->skeleton;
      }
      s.rec_in->append(o.input->rotations.data(), o.input->positions.data());
      s.rec_out->append(o.pose.rotations.data(), o.pose.positions.data());
    } catch (const Error& e) {
      // The disk is full or the folder went away: the stream goes on, unrecorded.
      record_error = e.what();
      s.rec_in.reset();
      s.rec_out.reset();
      opt.record_dir.clear();
    }
  }

  void closeRecordings(Seat& s) {
    for (auto* r : {&s.rec_in, &s.rec_out})
      if (*r) {
        const std::string path = (*r)->path();
        (*r)->close();
        recorded.push_back(path);
        r->reset();
      }
  }

  std::string status() const {
    std::string out;
    char line[1024];
    for (const Seat& s : seats) {
      const PerformerCounts& c = s.performer->counts();
      const Performer& p = *s.performer;
      std::snprintf(line, sizeof line,
                    "%s %s -> vmc://%s (%s): %.4g Hz, in %lld, out %lld, held %lld (lost %lld), late %lld, duplicates %lld, restarts %lld, "
                    "resumed %lld, rigs %lld, refused %lld, dropped %lld, send errors %lld, latency p50 %.2f ms p99 %.2f ms%s\n",
                    s.name.c_str(), inputs[s.input].url.c_str(), s.out.str().c_str(), inputs[s.input].character.c_str(), p.streamFps(), c.frames,
                    c.out, c.held, c.lost, c.late, c.duplicates, c.restarts, c.resumed, c.skeletons, c.unmappable, c.dropped, s.send_errors,
                    1000 * p.latencyStats().percentile(0.5), 1000 * p.latencyStats().percentile(0.99), p.silent() ? ", silent" : "");
      out += line;
      if (!c.last_error.empty()) out += "  last refusal: " + c.last_error + "\n";
    }
    for (const Input& in : inputs) {
      if (in.scheme == "vmc")
        std::snprintf(line, sizeof line, "%s: datagrams %lld, malformed %lld, truncated %lld, unknown messages %lld, bad arguments %lld, not a humanoid %lld\n",
                      in.url.c_str(), in.vmc_counts.datagrams, in.vmc_counts.malformed, in.truncated, in.vmc_counts.unknown_addresses,
                      in.vmc_counts.bad_arguments, in.refused_rigs);
      else
        std::snprintf(line, sizeof line, "%s: datagrams %lld, malformed %lld, truncated %lld, other types %lld, bad items %lld, incomplete %lld, not a humanoid %lld\n",
                      in.url.c_str(), in.mxtp.counts().datagrams, in.mxtp.counts().malformed, in.truncated, in.mxtp.counts().other_types,
                      in.mxtp.counts().bad_items, in.mxtp.counts().incomplete, in.refused_rigs);
      out += line;
      if (!in.rig_error.empty()) out += "  last refusal: " + in.rig_error + "\n";
    }
    if (!record_error.empty()) out += "recording stopped: " + record_error + "\n";
    return out;
  }
};

LiveSession::LiveSession(const ModelBundle& model, const LiveSessionOptions& options) : impl_(std::make_unique<Impl>(model, options)) {}
LiveSession::~LiveSession() {
  try {
    closeRecordings();
  } catch (const Error&) {
    // Destroyed while unwinding from another error: the recordings stay unwritten.
  }
}

void LiveSession::run(const std::atomic<bool>& stop, double seconds, const std::function<void(double)>& on_second) {
  const double start = nowSeconds();
  double next = start + 1;
  while (!stop) {
    const double now = nowSeconds();
    if (seconds > 0 && now - start >= seconds) break;
    step(0.02);  // back at least 50 times a second: the stop flag, the clock
    if (on_second && nowSeconds() >= next) {
      on_second(nowSeconds() - start);
      next += 1;
    }
  }
  closeRecordings();
}

void LiveSession::step(double timeout) { impl_->step(timeout); }
void LiveSession::closeRecordings() {
  for (Seat& s : impl_->seats) impl_->closeRecordings(s);
}
std::vector<int> LiveSession::inputPorts() const {
  std::vector<int> out;
  for (const Input& in : impl_->inputs) out.push_back(in.socket->port());
  return out;
}
size_t LiveSession::performers() const { return impl_->seats.size(); }
const Performer& LiveSession::performer(size_t k) const { return *impl_->seats.at(k).performer; }
std::string LiveSession::statusText() const { return impl_->status(); }
std::vector<std::string> LiveSession::recordings() const { return impl_->recorded; }

}  // namespace mocha::stream
