// VMC (Virtual Motion Capture protocol, OSC over UDP; the messages of its "Performer"/"Marionette"
// specification that a body stream needs):
//   /VMC/Ext/Root/Pos  s name, f px py pz, f qx qy qz qw   the root's position and rotation
//   /VMC/Ext/Bone/Pos  s name, f px py pz, f qx qy qz qw   one bone's local position and rotation,
//                                                          named by Unity's HumanBodyBones ("Hips",
//                                                          "LeftUpperLeg", ...)
//   /VMC/Ext/OK        i loaded (then optional calibration and tracking ints)
//   /VMC/Ext/T         f the sender's time, seconds
// in Unity's frame: left-handed, Y up, metres, quaternions (x, y, z, w). mocha's is right-handed,
// Y up: x is mirrored, so a position (x, y, z) is (-x, y, z) and a rotation (w, x, y, z) is
// (w, x, -y, -z) on both sides of the wire.
#pragma once

#include <cmath>
#include <string>
#include <vector>

#include "mocha/core/math.h"
#include "mocha/live/osc.h"

namespace mocha::live {

struct VmcBone {
  std::string name;
  Vec3 position{0, 0, 0};  // local, mocha's frame (metres)
  Quat rotation;           // local, mocha's frame
};

// One sender's state: each message updates it; a frame is complete at its /VMC/Ext/T or at the
// end of a bundle.
struct VmcFrame {
  bool has_root = false;
  VmcBone root;
  std::vector<VmcBone> bones;  // in the order first seen
  double time = std::nan("");  // the sender's /VMC/Ext/T, seconds
  bool loaded = false;         // /VMC/Ext/OK
  const VmcBone* bone(const std::string& name) const;
};

// What the reader skipped, by kind (counters for `mocha live --status`).
struct VmcCounts {
  long long datagrams = 0, malformed = 0, unknown_addresses = 0, bad_arguments = 0, bones = 0;
};

// Applies one datagram's messages to `frame`. Malformed datagrams, unknown addresses and messages
// whose arguments do not fit (a wrong type, a non-finite number, a name over 64 bytes, more than
// 256 bones) are counted and skipped, never thrown. Returns whether anything was applied.
bool readVmcDatagram(const void* data, size_t size, VmcFrame& frame, VmcCounts& counts);

// The messages that send `frame` (root, bones, OK, time), as one bundle.
std::string encodeVmcFrame(const VmcFrame& frame);

// Unity's frame to mocha's and back (the same mirror both ways).
Vec3 mirrorX(const Vec3& p);
Quat mirrorX(const Quat& q);

}  // namespace mocha::live
