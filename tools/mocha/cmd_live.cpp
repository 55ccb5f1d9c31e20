// mocha live: a mocap stream characterized frame by frame and sent on (VMC, Xsens MXTP); and
// mocha live send: a BVH replayed as a live stream, for anyone without a suit.
#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <thread>

#include "mocha/core/error.h"
#include "mocha/core/motion_ops.h"
#include "mocha/format/bvh.h"
#include "mocha/format/model_bundle.h"
#include "mocha/runtime/characterizer.h"
#include "mocha/live/mxtp.h"
#include "mocha/live/udp.h"
#include "mocha/live/vmc_rig.h"
#include "mocha/stream/session.h"
#include "characterizer_flags.h"
#include "commands.h"
#include "options.h"

namespace mocha::cli {

namespace {

struct SendArgs {
  std::string clip, to = "vmc://127.0.0.1:39539", map_file;
  double rate = 0;  // 0: the clip's own
  int character_id = 0;
  bool loop = false, quiet = false;
};

void send(const SendArgs& a) {
  std::string scheme, error;
  live::UdpAddress to;
  if (!live::parseUdpAddress(a.to, to, error, &scheme)) fail("--to: " + error);
  if (scheme != "vmc" && scheme != "mxtp") fail("--to: '" + a.to + "': the streams sent are vmc://HOST:PORT and mxtp://HOST:PORT");
  BvhClip clip = readBvh(a.clip);
  if (clip.motion.frames < 1) fail(a.clip + ": no frames");
  Motion m = a.rate > 0 ? resampleMotion(clip.motion, a.rate) : clip.motion;
  HumanoidRig rig{m.skeleton, mapHumanoid(m.skeleton, a.clip, a.map_file.empty() ? HumanoidMapOptions() : HumanoidMapOptions::load(a.map_file), &m), {}};
  if (!restStands(rig.skeleton, rig.map)) rig.standing = meanPose(m);
  // VMC: the rig's own bones. MXTP: the clip on a standard body of Xsens' 23 segments.
  std::unique_ptr<live::VmcPoser> poser;
  Motion xsens;
  if (scheme == "vmc") {
    poser = std::make_unique<live::VmcPoser>(rig);
  } else {
    const Skeleton xs = live::mxtpStandardSkeleton();
    xsens = Retarget(rig, HumanoidRig{xs, mapHumanoid(xs, "Xsens' segments"), {}}).apply(m);
  }
  live::UdpSocket socket({"0.0.0.0", 0});
  const double dt = m.frame_time;
  if (!a.quiet) std::printf("sending %s to %s: %d frames at %.3g Hz%s\n", a.clip.c_str(), a.to.c_str(), m.frames, 1 / dt, a.loop ? ", looping" : "");
  const auto t0 = std::chrono::steady_clock::now();
  long long sent = 0, refused = 0;
  for (int pass = 0; pass == 0 || a.loop; ++pass)
    for (int f = 0; f < m.frames; ++f, ++sent) {
      std::this_thread::sleep_until(t0 + std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(double(sent) * dt)));
      std::vector<std::string> datagrams;
      if (poser) {
        live::VmcFrame frame = poser->frame(m, f);
        frame.time = double(sent) * dt;
        datagrams.push_back(live::encodeVmcFrame(frame));
      } else {
        live::MxtpPose pose = live::mxtpPoseOf(xsens, f);
        pose.sample = uint32_t(sent);
        pose.time_ms = uint32_t(std::llround(double(sent) * dt * 1000));
        pose.character = a.character_id;
        datagrams = live::encodeMxtpPose(pose);
      }
      for (const std::string& d : datagrams) {
        try {
          socket.sendTo(to, d.data(), d.size());
        } catch (const Error&) {
          ++refused;  // nobody listening yet (an ICMP refusal): the stream goes on
        }
      }
    }
  if (!a.quiet) std::printf("sent %lld frames%s\n", sent, refused ? (" (" + std::to_string(refused) + " datagrams refused by the receiver's host)").c_str() : "");
}

// ---- mocha live: receive, characterize, send ---------------------------------------------------

std::atomic<bool> g_stop{false};
extern "C" void onStopSignal(int) { g_stop = true; }

struct RunArgs {
  stream::LiveSessionOptions session;
  std::string model, map_file;
  CharacterizerFlags flags;
  double duration = 0;
  int threads = 0;
  bool status = false, quiet = false;
};

void runLive(RunArgs a) {
  setRuntimeThreads(a.threads);
  const ModelBundle model = readModelBundle(a.model.empty() ? defaultModel() : a.model);
  const std::string first = a.session.characters.empty() ? std::string() : a.session.characters[0];
  a.session.performer.characterizer = characterizerOptions(a.flags, first);
  if (!a.map_file.empty()) a.session.performer.humanoid = HumanoidMapOptions::load(a.map_file);
  stream::LiveSession session(model, a.session);
  std::signal(SIGINT, onStopSignal);
  std::signal(SIGTERM, onStopSignal);
  if (!a.quiet) {
    const std::vector<int> ports = session.inputPorts();
    for (size_t k = 0; k < a.session.inputs.size(); ++k)
      std::printf("listening on %s (port %d)\n", a.session.inputs[k].c_str(), ports[k]);
    std::fflush(stdout);
  }
  session.run(g_stop, a.duration, [&](double elapsed) {
    if (!a.status) return;
    std::fprintf(stderr, "%.0f s\n%s", elapsed, session.statusText().c_str());
    std::fflush(stderr);
  });
  if (!a.quiet) {
    std::printf("live: stopped\n%s", session.statusText().c_str());
    for (const std::string& f : session.recordings()) std::printf("recorded %s\n", f.c_str());
  }
}

}  // namespace

void addLiveCommands(CLI::App& app) {
  auto* live = app.add_subcommand("live", "Live characterization: a mocap stream (VMC, Xsens MVN) in, characterized VMC out; 'live send' replays a BVH as a stream");
  auto r = std::make_shared<RunArgs>();
  stream::LiveSessionOptions& so = r->session;
  stream::PerformerOptions& po = so.performer;
  live->add_option("--in", so.inputs, "Where the stream comes in: vmc://HOST:PORT (VMC, Unity humanoid bones) or mxtp://HOST:PORT (Xsens MVN network streaming, port 9763); several --in: several performers, as are several Xsens characters on one port")
      ->capture_default_str();
  live->add_option("--out", so.outputs, "Where the characterized stream goes: vmc://HOST:PORT, once (performer k to PORT + k) or once per --in");
  live->add_option("--character", so.characters, "Target character (see 'mocha characters'): once for every performer, or once per --in");
  live->add_option("--model", r->model, "Model bundle (default: the shipped models/mocha-cpu.mocha)");
  addCharacterizerFlags(live, r->flags);
  live->add_option("--rate", po.stream_fps, "The input stream's frame rate in Hz (0: measured from its first frames)")->capture_default_str()->check(RealIn(0, 1000));
  live->add_option("--silence", po.silence, "Seconds a silent stream's last pose is held before the output stops (the next frame starts a new take)")
      ->capture_default_str()->check(RealIn(0.05, 60));
  live->add_option("--max-delay", po.max_delay, "Seconds a frame may wait for the characterizer before it is dropped (a machine too slow for the stream lags by this at most)")
      ->capture_default_str()->check(RealIn(0.01, 10));
  live->add_option("--map", r->map_file, "Humanoid roles for a stream whose bone names are not found: JSON {\"roles\": {...}}");
  live->add_option("--record", so.record_dir, "Folder for BVH recordings of each performer's input and output (complete when the command stops)");
  live->add_option("--duration", r->duration, "Stop after this many seconds (default: until Ctrl-C)")->check(RealIn(0, 1e9));
  live->add_option("--performers", so.max_performers, "At most this many performers (Xsens characters beyond them are ignored)")->capture_default_str()->check(WholeIn(1, 64));
  live->add_option("--threads", r->threads, "CPU threads for the networks (0: every core)")->capture_default_str()->check(WholeIn(0, 256));
  live->add_flag("--status", r->status, "Print each performer's counters and latency every second (standard error)");
  live->add_flag("-q,--quiet", r->quiet, "No messages");
  live->callback([live, r] {
    if (live->get_subcommands().empty()) runLive(*r);  // else: live send
  });

  auto a = std::make_shared<SendArgs>();
  auto* s = live->add_subcommand("send", "Replay a BVH file as a live stream: VMC (Unity humanoid bones, as VSeeFace or Warudo read them) or Xsens MVN's MXTP02");
  s->add_option("clip", a->clip, "BVH file: any humanoid skeleton")->required();
  s->add_option("--to", a->to, "Where to send: vmc://HOST:PORT or mxtp://HOST:PORT")->capture_default_str();
  s->add_option("--rate", a->rate, "Frames per second sent (default: the clip's own; resampled)")->check(RealIn(1, 1000));
  s->add_option("--character-id", a->character_id, "MXTP: the character (avatar) id sent")->capture_default_str()->check(WholeIn(0, 255));
  s->add_flag("--loop", a->loop, "Start again at the end, until stopped");
  s->add_option("--map", a->map_file, "Humanoid roles the names do not give: JSON {\"roles\": {...}}");
  s->add_flag("-q,--quiet", a->quiet, "No messages");
  s->callback([a] { send(*a); });
}

}  // namespace mocha::cli
