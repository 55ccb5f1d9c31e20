// mocha live send: a BVH replayed as a live VMC stream, for anyone without a suit.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <thread>

#include "mocha/core/error.h"
#include "mocha/core/motion_ops.h"
#include "mocha/format/bvh.h"
#include "mocha/live/udp.h"
#include "mocha/live/vmc_rig.h"
#include "commands.h"
#include "options.h"

namespace mocha::cli {

namespace {

struct SendArgs {
  std::string clip, to = "vmc://127.0.0.1:39539", map_file;
  double rate = 0;  // 0: the clip's own
  bool loop = false, quiet = false;
};

void send(const SendArgs& a) {
  std::string scheme, error;
  live::UdpAddress to;
  if (!live::parseUdpAddress(a.to, to, error, &scheme)) fail("--to: " + error);
  if (scheme != "vmc") fail("--to: '" + a.to + "': only vmc://HOST:PORT streams are sent (MXTP is not written yet)");
  BvhClip clip = readBvh(a.clip);
  if (clip.motion.frames < 1) fail(a.clip + ": no frames");
  Motion m = a.rate > 0 ? resampleMotion(clip.motion, a.rate) : clip.motion;
  HumanoidRig rig{m.skeleton, mapHumanoid(m.skeleton, a.clip, a.map_file.empty() ? HumanoidMapOptions() : HumanoidMapOptions::load(a.map_file), &m), {}};
  if (!restStands(rig.skeleton, rig.map)) rig.standing = meanPose(m);
  const live::VmcPoser poser(rig);
  live::UdpSocket socket({"0.0.0.0", 0});
  const double dt = m.frame_time;
  if (!a.quiet) std::printf("sending %s to %s: %d frames at %.3g Hz%s\n", a.clip.c_str(), to.str().c_str(), m.frames, 1 / dt, a.loop ? ", looping" : "");
  const auto t0 = std::chrono::steady_clock::now();
  long long sent = 0;
  for (int pass = 0; pass == 0 || a.loop; ++pass)
    for (int f = 0; f < m.frames; ++f, ++sent) {
      std::this_thread::sleep_until(t0 + std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(double(sent) * dt)));
      live::VmcFrame frame = poser.frame(m, f);
      frame.time = double(sent) * dt;
      const std::string d = live::encodeVmcFrame(frame);
      socket.sendTo(to, d.data(), d.size());
    }
  if (!a.quiet) std::printf("sent %lld frames\n", sent);
}

}  // namespace

void addLiveCommands(CLI::App& app) {
  auto* live = app.add_subcommand("live", "Live streams: replay a BVH as a VMC stream");
  live->require_subcommand(1);
  auto a = std::make_shared<SendArgs>();
  auto* s = live->add_subcommand("send", "Replay a BVH file as a live VMC stream (Unity humanoid bones, as VSeeFace or Warudo read them)");
  s->add_option("clip", a->clip, "BVH file: any humanoid skeleton")->required();
  s->add_option("--to", a->to, "Where to send: vmc://HOST:PORT")->capture_default_str();
  s->add_option("--rate", a->rate, "Frames per second sent (default: the clip's own; resampled)")->check(RealIn(1, 1000));
  s->add_flag("--loop", a->loop, "Start again at the end, until stopped");
  s->add_option("--map", a->map_file, "Humanoid roles the names do not give: JSON {\"roles\": {...}}");
  s->add_flag("-q,--quiet", a->quiet, "No messages");
  s->callback([a] { send(*a); });
}

}  // namespace mocha::cli
