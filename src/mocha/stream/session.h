// A live session: the sockets of `mocha live`, each input's protocol decoded (VMC bones, Xsens
// MXTP segments), a Performer per sender (a VMC input is one performer; an MXTP input one per
// character id it carries), their slots characterized together (batched through the networks)
// and sent as VMC bones on the character's rig, optionally recorded as BVH.
//
// Hostile by default: every datagram goes through the bounded readers (live/osc.h, live/mxtp.h);
// whatever is refused is counted (statusText()); memory is bounded (a pose waits at most
// PerformerOptions::max_delay, recordings stream to disk).
#pragma once

#include <atomic>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "mocha/format/model_bundle.h"
#include "mocha/stream/performer.h"

namespace mocha::stream {

struct LiveSessionOptions {
  // "vmc://HOST:PORT" or "mxtp://HOST:PORT" (0.0.0.0: every interface; port 0: any free one,
  // inputPorts() says which).
  std::vector<std::string> inputs{"vmc://0.0.0.0:39539"};
  // "vmc://HOST:PORT": one (performer k goes to PORT + k) or one per input.
  std::vector<std::string> outputs;
  // The target character: one for every performer, or one per input.
  std::vector<std::string> characters;
  PerformerOptions performer;   // characterizer settings (its `character` is set per performer)
  std::string record_dir;       // "": no recordings; else PERFORMER-input.bvh, PERFORMER-output.bvh
  int max_performers = 8;       // Xsens characters beyond this many performers are ignored
  size_t receive_buffer = 4 << 20;  // bytes of socket buffer per input (bursts while characterizing)
};

class LiveSession {
 public:
  // Binds the inputs and loads every performer's characterizer; throws mocha::Error naming the
  // option that is wrong (an address, an unknown character, a folder that cannot be written).
  LiveSession(const ModelBundle& model, const LiveSessionOptions& options);
  ~LiveSession();
  LiveSession(const LiveSession&) = delete;
  LiveSession& operator=(const LiveSession&) = delete;

  // Receives, characterizes and sends until `stop` is set or `seconds` have passed (0: no limit);
  // `on_second` (if given) is called about once a second. Then closes the recordings.
  void run(const std::atomic<bool>& stop, double seconds = 0, const std::function<void(double elapsed)>& on_second = {});
  // One turn of the loop: waits at most `timeout` seconds for datagrams, reads what came, holds
  // overdue slots, characterizes one slot per performer and sends it.
  void step(double timeout);
  void closeRecordings();

  // The bound input ports, in order (the real ones where port 0 was asked for).
  std::vector<int> inputPorts() const;
  size_t performers() const;
  const Performer& performer(size_t k) const;
  // Every performer's counters and latency, and each input's refusals, one line each.
  std::string statusText() const;
  std::vector<std::string> recordings() const;  // files written so far

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mocha::stream
