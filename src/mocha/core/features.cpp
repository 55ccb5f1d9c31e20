#include "mocha/core/features.h"

#include <algorithm>
#include <cassert>
#include <cmath>

#include "mocha/core/json.h"

namespace mocha {

namespace {

void put15(float* dst, const Vec3& p, const Quat& q, const Vec3& v, const Vec3& w) {
  dst[0] = float(p.x);
  dst[1] = float(p.y);
  dst[2] = float(p.z);
  double six[6];
  rotationTo6D(q, six);
  for (int i = 0; i < 6; ++i) dst[3 + i] = float(six[i]);
  dst[9] = float(v.x);
  dst[10] = float(v.y);
  dst[11] = float(v.z);
  dst[12] = float(w.x);
  dst[13] = float(w.y);
  dst[14] = float(w.z);
}

// Global pose and velocities of clip frame f (FK with velocities over the clip's bones).
struct FrameFk {
  std::vector<Vec3> lp, lv, la;
  std::vector<Quat> lr;
  PoseVel g;
  void run(const ClipFrames& c, int f) {
    const int B = c.bones;
    lp.resize(B); lv.resize(B); la.resize(B); lr.resize(B);
    for (int b = 0; b < B; ++b) {
      lp[b] = Vec3(c.pos[c.at(f, b)]);
      lr[b] = Quat(c.rot[c.at(f, b)]);
      lv[b] = Vec3(c.vel[c.at(f, b)]);
      la[b] = Vec3(c.ang[c.at(f, b)]);
    }
    forwardKinematicsVel(c.parents, lp.data(), lr.data(), lv.data(), la.data(), g);
  }
};

}  // namespace

std::vector<int> networkParents(const ClipFrames& clip) {
  std::vector<int> p(size_t(clip.bones - 1));
  for (int b = 1; b < clip.bones; ++b) p[b - 1] = clip.parents[b] - 1;
  return p;
}

ClipFrames buildClipFrames(const Motion& m, const SkeletonMap& map, const FeatureOptions& opt) {
  assert(m.joints() == map.joints());
  ClipFrames c;
  c.frames = m.frames;
  c.bones = m.joints() + 1;
  // The motion is at options.fps (1 / frame_time may differ from it in the last bit).
  c.fps = std::abs(m.fps() - opt.fps) < 1e-6 * opt.fps ? opt.fps : m.fps();
  c.parents.resize(c.bones);
  c.parents[0] = -1;
  for (int j = 0; j < m.joints(); ++j) c.parents[j + 1] = m.skeleton.parents[j] + 1;
  c.pos.resize(size_t(c.frames) * c.bones);
  c.rot.resize(size_t(c.frames) * c.bones);
  RootTrack root = computeReferenceFrames(m, map, opt.reference);
  for (int f = 0; f < c.frames; ++f) {
    const Quat inv = root.rot[f].conjugate();
    c.pos[c.at(f, 0)] = Vec3f(root.pos[f]);
    c.rot[c.at(f, 0)] = Quatf(root.rot[f]);
    c.pos[c.at(f, 1)] = Vec3f(inv.rotate(m.position(f, 0) - root.pos[f]));
    c.rot[c.at(f, 1)] = Quatf(normalize(inv * m.rotation(f, 0)));
    for (int j = 1; j < m.joints(); ++j) {
      c.pos[c.at(f, j + 1)] = Vec3f(m.position(f, j));
      c.rot[c.at(f, j + 1)] = Quatf(m.rotation(f, j));
    }
  }
  completeClipFrames(c, map, opt);
  return c;
}

void completeClipFrames(ClipFrames& c, const SkeletonMap& map, const FeatureOptions& opt) {
  computeClipVelocities(c);
  computeClipContacts(c, map, opt);
}

void computeClipVelocities(ClipFrames& c) {
  const int n = c.frames, B = c.bones;
  const double dt = 1.0 / c.fps;
  c.vel.assign(size_t(n) * B, {});
  c.ang.assign(size_t(n) * B, {});
  std::vector<Vec3> p(n), v(n);
  std::vector<Quat> q(n);
  for (int b = 0; b < B; ++b) {
    for (int f = 0; f < n; ++f) {
      p[f] = Vec3(c.pos[c.at(f, b)]);
      Quat r = Quat(c.rot[c.at(f, b)]);
      // Unroll: keep consecutive quaternions in the same hemisphere.
      if (f > 0 && dot(r, q[f - 1]) < 0) r = -r;
      q[f] = r;
    }
    centralVelocities(p.data(), n, 1, dt, v.data());
    for (int f = 0; f < n; ++f) c.vel[c.at(f, b)] = Vec3f(v[f]);
    centralAngularVelocities(q.data(), n, 1, dt, v.data());
    for (int f = 0; f < n; ++f) c.ang[c.at(f, b)] = Vec3f(v[f]);
  }
}

void computeClipContacts(ClipFrames& c, const SkeletonMap& map, const FeatureOptions& opt) {
  const int n = c.frames;
  // Contacts from global toe speeds.
  c.contacts.assign(size_t(n) * 2, 0);
  std::vector<uint8_t> raw(size_t(n) * 2, 0);
  FrameFk fk;
  const int toes[2] = {map.left_toe + 1, map.right_toe + 1};
  for (int f = 0; f < n; ++f) {
    fk.run(c, f);
    for (int s = 0; s < 2; ++s) raw[size_t(f) * 2 + s] = length(fk.g.vel[toes[s]]) < opt.contact_speed;
  }
  // Median filter over offsets -k/2 .. k-1-k/2, edges repeat ('nearest'): in contact when at
  // least k - k/2 of the k frames are.
  const int k = std::max(1, opt.contact_filter);
  const int lo = -(k / 2), hi = k - 1 - k / 2, need = k - k / 2;
  for (int s = 0; s < 2; ++s)
    for (int f = 0; f < n; ++f) {
      int count = 0;
      for (int o = lo; o <= hi; ++o) count += raw[size_t(std::clamp(f + o, 0, n - 1)) * 2 + s];
      c.contacts[size_t(f) * 2 + s] = count >= need;
    }
}

void computeWindow(const ClipFrames& c, int end, int T, WindowFeatures& out) {
  assert(end >= 0 && end < c.frames && T >= 1);
  const int B = c.bones, J = B - 1;
  out.frames = T;
  out.joints = J;
  out.X.resize(size_t(T) * J * kJointChannels);
  out.Y.resize(size_t(T) * J * kJointChannels);
  out.root.resize(size_t(T) * kRootChannels);
  out.contacts.resize(size_t(T) * 2);

  // Reference frame: the root at the current (last) frame.
  const Vec3 rp = Vec3(c.pos[c.at(end, 0)]);
  const Quat rq = Quat(c.rot[c.at(end, 0)]);
  const Quat rinv = rq.conjugate();

  std::vector<Vec3> ypos(size_t(T) * J);
  std::vector<Quat> yrot(size_t(T) * J);
  std::vector<Quat> xr(B);
  std::vector<Vec3> xp(B);
  FrameFk fk;
  const PoseVel& g = fk.g;
  for (int t = 0; t < T; ++t) {
    const int f = std::max(0, end - (T - 1) + t);
    fk.run(c, f);
    float* X = out.X.data() + size_t(t) * J * kJointChannels;
    for (int b = 1; b < B; ++b) {
      xp[b] = rinv.rotate(g.pos[b] - rp);
      xr[b] = normalize(rinv * g.rot[b]);
      put15(X + size_t(b - 1) * kJointChannels, xp[b], xr[b], rinv.rotate(g.vel[b]), rinv.rotate(g.ang[b]));
    }
    // Y: inverse kinematics of X; the hips' parent is the reference frame itself.
    for (int b = 1; b < B; ++b) {
      const int p = c.parents[b];
      Vec3 yp;
      Quat yr;
      if (p == 0) {
        yp = xp[b];
        yr = xr[b];
      } else {
        Quat pinv = xr[p].conjugate();
        yp = pinv.rotate(xp[b] - xp[p]);
        yr = normalize(pinv * xr[b]);
      }
      ypos[size_t(t) * J + b - 1] = yp;
      yrot[size_t(t) * J + b - 1] = yr;
    }
    // Root velocities in the root's own frame.
    const Quat qinv = Quat(c.rot[c.at(f, 0)]).conjugate();
    Vec3 rv = qinv.rotate(Vec3(c.vel[c.at(f, 0)])), rw = qinv.rotate(Vec3(c.ang[c.at(f, 0)]));
    float* R = out.root.data() + size_t(t) * kRootChannels;
    R[0] = float(rv.x); R[1] = float(rv.y); R[2] = float(rv.z);
    R[3] = float(rw.x); R[4] = float(rw.y); R[5] = float(rw.z);
    out.contacts[size_t(t) * 2] = c.contacts[size_t(f) * 2];
    out.contacts[size_t(t) * 2 + 1] = c.contacts[size_t(f) * 2 + 1];
  }
  // Y velocities inside the window.
  const double dt = 1.0 / c.fps;
  std::vector<Vec3> yv(size_t(T) * J), yw(size_t(T) * J);
  for (int j = 0; j < J; ++j) {
    // Unroll rotations in time before differencing.
    for (int t = 1; t < T; ++t)
      if (dot(yrot[size_t(t) * J + j], yrot[size_t(t - 1) * J + j]) < 0) yrot[size_t(t) * J + j] = -yrot[size_t(t) * J + j];
    centralVelocities(ypos.data() + j, T, J, dt, yv.data() + j);
    centralAngularVelocities(yrot.data() + j, T, J, dt, yw.data() + j);
  }
  for (size_t i = 0; i < size_t(T) * J; ++i) put15(out.Y.data() + i * kJointChannels, ypos[i], yrot[i], yv[i], yw[i]);
}

void xFromY(const float* Y, int T, const std::vector<int>& parents, float* X) {
  const int J = int(parents.size());
  std::vector<Mat3> gr(J);
  std::vector<Vec3> gp(J);
  for (int t = 0; t < T; ++t) {
    for (int j = 0; j < J; ++j) {
      const float* y = Y + (size_t(t) * J + j) * kJointChannels;
      double six[6];
      for (int i = 0; i < 6; ++i) six[i] = y[3 + i];
      Mat3 r = matrixFrom6D(six);
      Vec3 p{y[0], y[1], y[2]};
      const int par = parents[j];
      if (par < 0) {
        gr[j] = r;
        gp[j] = p;
      } else {
        gr[j] = gr[par] * r;
        gp[j] = gr[par] * p + gp[par];
      }
      float* x = X + (size_t(t) * J + j) * kJointChannels;
      x[0] = float(gp[j].x);
      x[1] = float(gp[j].y);
      x[2] = float(gp[j].z);
      x[3] = float(gr[j].m[0][0]);
      x[4] = float(gr[j].m[0][1]);
      x[5] = float(gr[j].m[1][0]);
      x[6] = float(gr[j].m[1][1]);
      x[7] = float(gr[j].m[2][0]);
      x[8] = float(gr[j].m[2][1]);
      for (int i = 9; i < kJointChannels; ++i) x[i] = 0.f;
    }
  }
}

std::string FeatureOptions::toJson() const {
  const nlohmann::json j = {{"fps", fps},
                            {"window", window},
                            {"reference", reference.mode == ReferenceMode::Pelvis ? "pelvis" : "smoothed"},
                            {"position_window_s", reference.position_window_s},
                            {"facing_window_s", reference.facing_window_s},
                            {"order", reference.order},
                            {"causal", reference.causal},
                            {"contact_speed", contact_speed},
                            {"contact_filter", contact_filter}};
  return j.dump();
}

FeatureOptions FeatureOptions::fromJson(const std::string& text, const std::string& source) {
  const nlohmann::json j = parseJson(text, source);
  return readJsonFields(source, "feature options", [&] {
    FeatureOptions f;
    f.fps = j.at("fps");
    f.window = j.at("window");
    const std::string mode = j.at("reference");
    if (mode != "pelvis" && mode != "smoothed") fail(source + ": unknown reference mode '" + mode + "' (pelvis, smoothed)");
    f.reference.mode = mode == "pelvis" ? ReferenceMode::Pelvis : ReferenceMode::Smoothed;
    f.reference.position_window_s = j.at("position_window_s");
    f.reference.facing_window_s = j.at("facing_window_s");
    f.reference.order = j.at("order");
    f.reference.causal = j.value("causal", false);
    f.contact_speed = j.at("contact_speed");
    f.contact_filter = j.at("contact_filter");
    return f;
  });
}

}  // namespace mocha
