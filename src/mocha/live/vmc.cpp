#include "mocha/live/vmc.h"

namespace mocha::live {

namespace {

constexpr size_t kMaxName = 64, kMaxBones = 256;

// A Root/Pos or Bone/Pos message's name and transform; false when the arguments do not fit.
bool transform(const OscMessage& m, VmcBone& b) {
  float v[7];
  if (!m.getString(0, b.name) || b.name.empty() || b.name.size() > kMaxName) return false;
  for (int k = 0; k < 7; ++k)
    if (!m.getFloat(size_t(1 + k), v[k]) || !std::isfinite(v[k])) return false;
  b.position = mirrorX(Vec3{v[0], v[1], v[2]});
  const Quat q{v[6], v[3], v[4], v[5]};
  const double n = std::sqrt(dot(q, q));
  if (!(n > 1e-6)) return false;
  b.rotation = mirrorX(normalize(q));
  return true;
}

OscMessage transformMessage(const char* address, const VmcBone& b) {
  const Vec3 p = mirrorX(b.position);
  const Quat q = mirrorX(b.rotation);
  OscMessage m;
  m.address = address;
  m.args = {OscArg::string(b.name), OscArg::float32(float(p.x)), OscArg::float32(float(p.y)), OscArg::float32(float(p.z)),
            OscArg::float32(float(q.x)), OscArg::float32(float(q.y)), OscArg::float32(float(q.z)), OscArg::float32(float(q.w))};
  return m;
}

}  // namespace

Vec3 mirrorX(const Vec3& p) { return {-p.x, p.y, p.z}; }
Quat mirrorX(const Quat& q) { return {q.w, q.x, -q.y, -q.z}; }

const VmcBone* VmcFrame::bone(const std::string& name) const {
  for (const VmcBone& b : bones)
    if (b.name == name) return &b;
  return nullptr;
}

bool readVmcDatagram(const void* data, size_t size, VmcFrame& frame, VmcCounts& counts) {
  ++counts.datagrams;
  std::vector<OscMessage> messages;
  std::string error;
  if (!decodeOsc(data, size, messages, error)) {
    ++counts.malformed;
    return false;
  }
  bool applied = false;
  for (const OscMessage& m : messages) {
    if (m.address == "/VMC/Ext/Bone/Pos" || m.address == "/VMC/Ext/Root/Pos") {
      VmcBone b;
      if (!transform(m, b)) {
        ++counts.bad_arguments;
        continue;
      }
      if (m.address == "/VMC/Ext/Root/Pos") {
        frame.root = b;
        frame.has_root = true;
      } else {
        VmcBone* existing = nullptr;
        for (VmcBone& x : frame.bones)
          if (x.name == b.name) existing = &x;
        if (existing) *existing = b;
        else if (frame.bones.size() < kMaxBones) frame.bones.push_back(b);
        else {
          ++counts.bad_arguments;
          continue;
        }
        ++counts.bones;
      }
      applied = true;
    } else if (m.address == "/VMC/Ext/T") {
      float t;
      if (!m.getFloat(0, t) || !std::isfinite(t)) {
        ++counts.bad_arguments;
        continue;
      }
      frame.time = t;
      applied = true;
    } else if (m.address == "/VMC/Ext/OK") {
      int32_t loaded;
      if (!m.getInt(0, loaded)) {
        ++counts.bad_arguments;
        continue;
      }
      frame.loaded = loaded != 0;
      applied = true;
    } else {
      ++counts.unknown_addresses;  // blend shapes, cameras, devices: not a body's
    }
  }
  return applied;
}

std::string encodeVmcFrame(const VmcFrame& frame) {
  std::vector<OscMessage> ms;
  if (frame.has_root) ms.push_back(transformMessage("/VMC/Ext/Root/Pos", frame.root));
  for (const VmcBone& b : frame.bones) ms.push_back(transformMessage("/VMC/Ext/Bone/Pos", b));
  OscMessage ok;
  ok.address = "/VMC/Ext/OK";
  ok.args = {OscArg::int32(frame.loaded ? 1 : 0)};
  ms.push_back(ok);
  if (std::isfinite(frame.time)) {
    OscMessage t;
    t.address = "/VMC/Ext/T";
    t.args = {OscArg::float32(float(frame.time))};
    ms.push_back(t);
  }
  return encodeOscBundle(ms);
}

}  // namespace mocha::live
