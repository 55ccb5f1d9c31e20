#include "mocha/live/mxtp.h"

#include <cmath>
#include <cstring>

#include "mocha/core/error.h"

namespace mocha::live {

namespace {

constexpr size_t kHeader = 24, kItem = 32, kMaxPending = 4;

const char* const kNames[kMxtpSegments] = {"Pelvis",        "L5",           "L3",           "T12",          "T8",           "Neck",
                                           "Head",          "RightShoulder", "RightUpperArm", "RightForeArm", "RightHand",    "LeftShoulder",
                                           "LeftUpperArm",  "LeftForeArm",   "LeftHand",      "RightUpperLeg", "RightLowerLeg", "RightFoot",
                                           "RightToe",      "LeftUpperLeg",  "LeftLowerLeg",  "LeftFoot",      "LeftToe"};
const int kParents[kMxtpSegments] = {-1, 0, 1, 2, 3, 4, 5, 4, 7, 8, 9, 4, 11, 12, 13, 0, 15, 16, 17, 0, 19, 20, 21};

uint32_t u32(const unsigned char* p) { return uint32_t(p[0]) << 24 | uint32_t(p[1]) << 16 | uint32_t(p[2]) << 8 | uint32_t(p[3]); }
uint16_t u16(const unsigned char* p) { return uint16_t(p[0] << 8 | p[1]); }
float f32(const unsigned char* p) {
  const uint32_t b = u32(p);
  float v;
  std::memcpy(&v, &b, 4);
  return v;
}
void put32(std::string& s, uint32_t v) {
  for (int k = 3; k >= 0; --k) s.push_back(char((v >> (8 * k)) & 0xff));
}
void putF(std::string& s, float v) {
  uint32_t b;
  std::memcpy(&b, &v, 4);
  put32(s, b);
}

}  // namespace

const char* mxtpSegmentName(int segment) { return segment >= 0 && segment < kMxtpSegments ? kNames[segment] : "?"; }
int mxtpSegmentParent(int segment) { return segment >= 0 && segment < kMxtpSegments ? kParents[segment] : -1; }

bool MxtpPose::complete() const {
  for (const MxtpSegment& s : segments)
    if (!s.present) return false;
  return true;
}

void MxtpReader::read(const void* data, size_t size, std::vector<MxtpPose>& out) {
  ++counts_.datagrams;
  const auto* p = static_cast<const unsigned char*>(data);
  if (size < kHeader || std::memcmp(p, "MXTP", 4) != 0) {
    ++counts_.malformed;
    return;
  }
  if (std::memcmp(p + 4, "02", 2) != 0) {
    ++counts_.other_types;  // Euler poses, positions only, meta data, scale, time code ...
    return;
  }
  const uint32_t sample = u32(p + 6), time = u32(p + 12);
  const int index = p[10] & 0x7f, items = p[11], character = p[16];
  const bool last = (p[10] & 0x80) != 0;
  const size_t payload = u16(p + 22);
  // The payload size must agree with the items and with what came (a cut datagram is refused).
  if (payload != size_t(items) * kItem || size < kHeader + payload || index > 31) {
    ++counts_.malformed;
    return;
  }
  Pending* slot = nullptr;
  for (Pending& q : pending_)
    if (q.pose.character == character && q.pose.sample == sample) slot = &q;
  if (!slot) {
    if (pending_.size() >= kMaxPending) {
      // The oldest waiting pose is given up for the new one.
      pending_.erase(pending_.begin());
      ++counts_.incomplete;
    }
    pending_.emplace_back();
    slot = &pending_.back();
    slot->pose.sample = sample;
    slot->pose.character = character;
  }
  slot->pose.time_ms = time;
  slot->have |= 1u << index;
  if (last) slot->last = index;
  for (int k = 0; k < items; ++k) {
    const unsigned char* it = p + kHeader + size_t(k) * kItem;
    const int32_t id = int32_t(u32(it));
    float v[7];
    bool finite = true;
    for (int c = 0; c < 7; ++c) finite = std::isfinite(v[c] = f32(it + 4 + 4 * c)) && finite;
    const Quat q{v[3], v[4], v[5], v[6]};
    if (id < 1 || id > kMxtpSegments || !finite || !(dot(q, q) > 1e-12)) {
      if (id < 1 || id > 64) ++counts_.bad_items;  // props and finger segments follow the body: not counted as bad
      continue;
    }
    MxtpSegment& s = slot->pose.segments[size_t(id - 1)];
    s.position = Vec3{v[0], v[1], v[2]} * 0.01;
    s.orientation = normalize(q);
    s.present = true;
  }
  if (slot->last >= 0 && slot->have == (slot->last == 31 ? 0xffffffffu : (1u << (slot->last + 1)) - 1)) {
    out.push_back(slot->pose);
    pending_.erase(pending_.begin() + (slot - pending_.data()));
  }
}

std::vector<std::string> encodeMxtpPose(const MxtpPose& pose, size_t max_payload) {
  const size_t per = std::max<size_t>(1, std::min<size_t>(255, max_payload / kItem));
  std::vector<int> ids;
  for (int k = 0; k < kMxtpSegments; ++k)
    if (pose.segments[size_t(k)].present) ids.push_back(k);
  std::vector<std::string> out;
  const size_t n = std::max<size_t>(1, (ids.size() + per - 1) / per);
  if (n > 32) fail("MXTP: a pose in more than 32 datagrams");
  for (size_t d = 0; d < n; ++d) {
    const size_t from = d * per, to = std::min(ids.size(), from + per);
    std::string s = "MXTP02";
    put32(s, pose.sample);
    s.push_back(char(d | (d + 1 == n ? 0x80 : 0)));
    s.push_back(char(to - from));
    put32(s, pose.time_ms);
    s.push_back(char(pose.character));
    s.push_back(char(kMxtpSegments));
    s.push_back(0);
    s.push_back(0);
    s.push_back(0);
    s.push_back(0);
    const size_t payload = (to - from) * kItem;
    s.push_back(char(payload >> 8));
    s.push_back(char(payload & 0xff));
    for (size_t i = from; i < to; ++i) {
      const MxtpSegment& g = pose.segments[size_t(ids[i])];
      put32(s, uint32_t(ids[i] + 1));
      for (double c : {g.position.x * 100, g.position.y * 100, g.position.z * 100}) putF(s, float(c));
      for (double c : {g.orientation.w, g.orientation.x, g.orientation.y, g.orientation.z}) putF(s, float(c));
    }
    out.push_back(std::move(s));
  }
  return out;
}

Skeleton mxtpSkeleton(const MxtpPose& pose) {
  if (!pose.complete()) fail("MXTP: the pose lacks body segments (a humanoid needs all 23)");
  Skeleton s;
  for (int k = 0; k < kMxtpSegments; ++k) {
    const int p = kParents[k];
    Vec3 off{0, 0, 0};
    if (p >= 0) off = pose.segments[size_t(p)].orientation.conjugate().rotate(pose.segments[size_t(k)].position - pose.segments[size_t(p)].position);
    s.addJoint(kNames[k], p, off);
  }
  return s;
}

void mxtpLocalPose(const MxtpPose& pose, const Skeleton& s, Quat* rot, Vec3* pos) {
  for (int k = 0; k < kMxtpSegments; ++k) {
    const int p = kParents[k];
    const MxtpSegment& g = pose.segments[size_t(k)];
    rot[k] = p < 0 ? g.orientation : normalize(pose.segments[size_t(p)].orientation.conjugate() * g.orientation);
    pos[k] = p < 0 ? g.position : s.offsets[size_t(k)];
  }
}

Skeleton mxtpStandardSkeleton() {
  // A 1.75 m body standing in the calibration pose (arms down), Z up, facing +X, left +Y.
  const Vec3 offsets[kMxtpSegments] = {
      {0, 0, 0.95},      {0, 0, 0.09},     {0, 0, 0.10},     {0, 0, 0.10},     {0, 0, 0.10},      {0, 0, 0.17},
      {0, 0, 0.09},      {0, -0.04, 0.12}, {0, -0.15, 0},    {0, 0, -0.29},    {0, 0, -0.26},     {0, 0.04, 0.12},
      {0, 0.15, 0},      {0, 0, -0.29},    {0, 0, -0.26},    {0, -0.09, 0},    {0, 0, -0.43},     {0, 0, -0.43},
      {0.14, 0, -0.08},  {0, 0.09, 0},     {0, 0, -0.43},    {0, 0, -0.43},    {0.14, 0, -0.08}};
  Skeleton s;
  for (int k = 0; k < kMxtpSegments; ++k) s.addJoint(kNames[k], kParents[k], offsets[k]);
  return s;
}

MxtpPose mxtpPoseOf(const Motion& m, int frame) {
  if (m.joints() != kMxtpSegments) fail("MXTP: the motion is not on the 23 segments");
  std::vector<Vec3> p;
  std::vector<Quat> g;
  forwardKinematics(m, frame, p, g);
  MxtpPose out;
  for (int k = 0; k < kMxtpSegments; ++k) out.segments[size_t(k)] = {p[size_t(k)], g[size_t(k)], true};
  return out;
}

}  // namespace mocha::live
