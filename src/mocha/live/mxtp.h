// Xsens MVN's network stream (MVN Analyze/Animate "Network Streamer", UDP, port 9763 by default):
// the pose datagrams of message type 02, "MXTP02", segment positions and quaternions.
//
// Every number is big-endian. A datagram is a 24-byte header:
//   0  char[6]  "MXTP02"
//   6  u32      sample counter (one per pose)
//   10 u8       datagram counter: bit 7 set on the pose's last datagram, bits 0-6 its index
//   11 u8       items in this datagram
//   12 u32      time code (milliseconds)
//   16 u8       character (avatar) id
//   17 u8       body segments of the pose   18 u8 props   19 u8 finger segments
//   20 u16      reserved                    22 u16 payload bytes after the header
// then 32-byte items: i32 segment id (1-23: Pelvis, L5, L3, T12, T8, Neck, Head, the right arm
// from the shoulder to the hand, the left arm, the right leg from the upper leg to the toe, the
// left leg), f32 x y z position (cm), f32 q0 q1 q2 q3 (w first) the segment's global orientation,
// in MVN's frame: right-handed, Z up, X forward at calibration. A pose whose items do not fit
// one packet is split into several datagrams of one sample counter.
//
// The segments' orientations are the identity in MVN's calibration pose (standing, arms down),
// so the rig built here rests in that pose: each segment's local rotation is its parent's
// orientation inverted times its own, its offset its position relative to the parent's.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "mocha/core/skeleton.h"

namespace mocha::live {

constexpr int kMxtpSegments = 23;
constexpr int kMxtpDefaultPort = 9763;
const char* mxtpSegmentName(int segment);  // 0-based: "Pelvis" ... "LeftToe"
int mxtpSegmentParent(int segment);        // 0-based; -1 for the pelvis

struct MxtpSegment {
  Vec3 position{0, 0, 0};  // metres, MVN's frame
  Quat orientation;        // global
  bool present = false;
};

// One pose of one character, all of its datagrams gathered.
struct MxtpPose {
  uint32_t sample = 0;
  uint32_t time_ms = 0;
  int character = 0;
  std::array<MxtpSegment, kMxtpSegments> segments{};
  bool complete() const;  // every body segment present
};

struct MxtpCounts {
  long long datagrams = 0, malformed = 0, other_types = 0, bad_items = 0, incomplete = 0;
};

// Gathers datagrams into poses: a pose is returned when its last datagram and every datagram
// before it of the same character and sample counter have come. Truncated or malformed
// datagrams, other message types, items with a segment id outside 1-23 or non-finite numbers are
// counted and skipped; at most a few poses per character are kept waiting for their missing
// parts (older ones are dropped, counted as incomplete), so memory stays bounded.
class MxtpReader {
 public:
  // Reads one datagram; appends the poses it completes to `out`.
  void read(const void* data, size_t size, std::vector<MxtpPose>& out);
  const MxtpCounts& counts() const { return counts_; }

 private:
  struct Pending {
    MxtpPose pose;
    uint32_t have = 0;  // datagram indices seen (bit k)
    int last = -1;      // the index of the last datagram, once seen
  };
  std::vector<Pending> pending_;
  MxtpCounts counts_;
};

// A pose as MXTP02 datagrams of at most `max_payload` bytes of items each (the 23 segments fit
// in one at the default 1,400).
std::vector<std::string> encodeMxtpPose(const MxtpPose& pose, size_t max_payload = 1400);

// The rig of a stream: the 23 segments (Xsens' names, which the humanoid mapper knows), resting
// in the calibration pose with the offsets of `pose` (which must be complete).
Skeleton mxtpSkeleton(const MxtpPose& pose);
// The pose's local rotations and translations on that skeleton (the pelvis: its world position).
void mxtpLocalPose(const MxtpPose& pose, const Skeleton& s, Quat* rot, Vec3* pos);
// A standard body's 23 segments in the calibration pose (for senders: mocha live send --to mxtp).
Skeleton mxtpStandardSkeleton();
// A pose of a motion on a skeleton of the 23 segments as the sender's segments.
MxtpPose mxtpPoseOf(const Motion& m, int frame);

}  // namespace mocha::live
