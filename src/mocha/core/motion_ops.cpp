#include "mocha/core/motion_ops.h"

#include <algorithm>
#include <cassert>
#include <cmath>

#include "mocha/core/error.h"

namespace mocha {

// ---- FK with velocities -----------------------------------------------------------------------

void forwardKinematicsVel(const std::vector<int>& parents, const Vec3* lpos, const Quat* lrot, const Vec3* lvel,
                          const Vec3* lang, PoseVel& out) {
  const int n = int(parents.size());
  out.resize(n);
  for (int j = 0; j < n; ++j) {
    const int p = parents[j];
    if (p < 0) {
      out.pos[j] = lpos[j];
      out.rot[j] = lrot[j];
      out.vel[j] = lvel[j];
      out.ang[j] = lang[j];
      continue;
    }
    const Quat& gr = out.rot[p];
    Vec3 off = gr.rotate(lpos[j]);
    out.pos[j] = off + out.pos[p];
    out.rot[j] = gr * lrot[j];
    out.vel[j] = gr.rotate(lvel[j]) + cross(out.ang[p], off) + out.vel[p];
    out.ang[j] = gr.rotate(lang[j]) + out.ang[p];
  }
}

namespace {
template <typename V>
void extrapolateEnds(V* v, int n, int stride) {
  if (n >= 4) {
    v[0] = v[stride] - (v[3 * stride] - v[2 * stride]);
    v[size_t(n - 1) * stride] = v[size_t(n - 2) * stride] + (v[size_t(n - 2) * stride] - v[size_t(n - 3) * stride]);
  } else if (n >= 3) {
    v[0] = v[stride];
    v[size_t(n - 1) * stride] = v[size_t(n - 2) * stride];
  }
}
}  // namespace

void centralVelocities(const Vec3* p, int n, int stride, double dt, Vec3* v) {
  if (n <= 0) return;
  if (n == 1) { v[0] = {}; return; }
  if (n == 2) {
    v[0] = v[stride] = (p[stride] - p[0]) / dt;
    return;
  }
  const double k = 0.5 / dt;
  for (int t = 1; t + 1 < n; ++t) v[size_t(t) * stride] = (p[size_t(t + 1) * stride] - p[size_t(t - 1) * stride]) * k;
  extrapolateEnds(v, n, stride);
}

void centralAngularVelocities(const Quat* q, int n, int stride, double dt, Vec3* w) {
  if (n <= 0) return;
  if (n == 1) { w[0] = {}; return; }
  auto rate = [&](int a, int b) { return toRotationVector(q[size_t(b) * stride] * q[size_t(a) * stride].conjugate()) / dt; };
  if (n == 2) {
    w[0] = w[stride] = rate(0, 1);
    return;
  }
  for (int t = 1; t + 1 < n; ++t) w[size_t(t) * stride] = (rate(t, t + 1) + rate(t - 1, t)) * 0.5;
  extrapolateEnds(w, n, stride);
}

// ---- Savitzky-Golay ---------------------------------------------------------------------------

std::vector<double> savgolWeights(int window, int order, int at) {
  assert(window >= 1 && at >= 0 && at < window);
  order = std::min(order, window - 1);
  const int m = order + 1;
  // Normal equations of the fit in x = (i - at) / window; the value at `at` is coefficient 0.
  std::vector<double> ata(size_t(m * m), 0.0);
  auto xpow = [&](int i, int k) { return std::pow(double(i - at) / window, k); };
  for (int i = 0; i < window; ++i)
    for (int a = 0; a < m; ++a)
      for (int b = 0; b < m; ++b) ata[a * m + b] += xpow(i, a) * xpow(i, b);
  // Solve ata * c = e0 (Gauss-Jordan with partial pivoting); weights_i = sum_k c_k x_i^k.
  std::vector<double> aug(size_t(m * (m + 1)));
  for (int a = 0; a < m; ++a) {
    for (int b = 0; b < m; ++b) aug[a * (m + 1) + b] = ata[a * m + b];
    aug[a * (m + 1) + m] = a == 0 ? 1.0 : 0.0;
  }
  for (int c = 0; c < m; ++c) {
    int piv = c;
    for (int r = c + 1; r < m; ++r)
      if (std::abs(aug[r * (m + 1) + c]) > std::abs(aug[piv * (m + 1) + c])) piv = r;
    for (int k = 0; k <= m; ++k) std::swap(aug[c * (m + 1) + k], aug[piv * (m + 1) + k]);
    double d = aug[c * (m + 1) + c];
    for (int k = 0; k <= m; ++k) aug[c * (m + 1) + k] /= d;
    for (int r = 0; r < m; ++r) {
      if (r == c) continue;
      double f = aug[r * (m + 1) + c];
      for (int k = 0; k <= m; ++k) aug[r * (m + 1) + k] -= f * aug[c * (m + 1) + k];
    }
  }
  std::vector<double> w(size_t(window), 0.0);
  for (int i = 0; i < window; ++i)
    for (int k = 0; k < m; ++k) w[i] += aug[k * (m + 1) + m] * xpow(i, k);
  return w;
}

void savgolFilter(std::vector<Vec3>& v, int window, int order) {
  const int n = int(v.size());
  if (window > n) window = (n % 2 == 1) ? n : n - 1;
  if (window < 3 || window <= 1) return;
  order = std::min(order, window - 1);
  const int half = window / 2;
  std::vector<Vec3> out(v.size());
  const std::vector<double> centre = savgolWeights(window, order, half);
  for (int t = half; t < n - half; ++t) {
    Vec3 s;
    for (int i = 0; i < window; ++i) s += v[t - half + i] * centre[i];
    out[t] = s;
  }
  for (int t = 0; t < half; ++t) {
    const std::vector<double> wl = savgolWeights(window, order, t);
    const std::vector<double> wr = savgolWeights(window, order, window - 1 - t);
    Vec3 sl, sr;
    for (int i = 0; i < window; ++i) {
      sl += v[i] * wl[i];
      sr += v[n - window + i] * wr[i];
    }
    out[t] = sl;
    out[n - 1 - t] = sr;
  }
  v.swap(out);
}

// ---- reference frame ----------------------------------------------------------------------------

int oddWindow(double seconds, double fps) {
  int w = int(std::lround(seconds * fps));
  if (w < 1) w = 1;
  if (w % 2 == 0) ++w;
  return w;
}

namespace {

// Raw (unsmoothed) position and facing for one frame of global positions.
void rawRoot(const std::vector<Vec3>& g, const SkeletonMap& map, ReferenceMode mode, Vec3& pos, Vec3& fwd) {
  const Vec3 up{0, 1, 0};
  Vec3 across = g[map.left_hip] - g[map.right_hip];
  if (mode == ReferenceMode::Smoothed) {
    across += g[map.left_shoulder] - g[map.right_shoulder];
    pos = g[map.chest];
  } else {
    pos = g[0];
  }
  pos.y = 0;
  fwd = cross(across, up);
  fwd.y = 0;
  fwd = normalize(fwd);
}

Quat facingRotation(Vec3 fwd, const Quat& previous) {
  fwd.y = 0;
  if (length(fwd) < 1e-9) return previous;  // degenerate: keep the last facing
  return yawFromForward(fwd);
}

// Evaluates at the newest sample the fit over the trailing (at most `window`) samples of hist.
Vec3 trailingFit(const std::vector<Vec3>& hist, int window, int order) {
  const int n = std::min<int>(int(hist.size()), window);
  if (n <= 1) return hist.back();
  const std::vector<double> w = savgolWeights(n, std::min(order, n - 1), n - 1);
  Vec3 s;
  const size_t base = hist.size() - size_t(n);
  for (int i = 0; i < n; ++i) s += hist[base + i] * w[i];
  return s;
}

}  // namespace

RootTrack computeReferenceFrames(const Motion& m, const SkeletonMap& map, const ReferenceOptions& opt) {
  RootTrack r;
  const int n = m.frames;
  if (opt.causal) {
    CausalReferenceFrame c(map, opt, m.fps());
    std::vector<Vec3> gp;
    std::vector<Quat> gr;
    r.pos.resize(n);
    r.rot.resize(n);
    for (int f = 0; f < n; ++f) {
      forwardKinematics(m, f, gp, gr);
      c.push(gp, r.pos[f], r.rot[f]);
    }
    return r;
  }
  std::vector<Vec3> pos(n), fwd(n), gp;
  std::vector<Quat> gr;
  for (int f = 0; f < n; ++f) {
    forwardKinematics(m, f, gp, gr);
    rawRoot(gp, map, opt.mode, pos[f], fwd[f]);
  }
  if (opt.mode == ReferenceMode::Smoothed) {
    savgolFilter(pos, oddWindow(opt.position_window_s, m.fps()), opt.order);
    savgolFilter(fwd, oddWindow(opt.facing_window_s, m.fps()), opt.order);
    for (auto& p : pos) p.y = 0;
  }
  r.pos = pos;
  r.rot.resize(n);
  Quat prev;
  for (int f = 0; f < n; ++f) prev = r.rot[f] = facingRotation(normalize(fwd[f]), prev);
  return r;
}

CausalReferenceFrame::CausalReferenceFrame(const SkeletonMap& map, const ReferenceOptions& options, double fps)
    : map_(&map), opt_(options), pos_window_(oddWindow(options.position_window_s, fps)),
      fwd_window_(oddWindow(options.facing_window_s, fps)) {}

void CausalReferenceFrame::reset() {
  pos_hist_.clear();
  fwd_hist_.clear();
  last_rot_ = Quat{};
}

void CausalReferenceFrame::push(const std::vector<Vec3>& g, Vec3& root_pos, Quat& root_rot) {
  Vec3 pos, fwd;
  rawRoot(g, *map_, opt_.mode, pos, fwd);
  if (opt_.mode == ReferenceMode::Smoothed) {
    pos_hist_.push_back(pos);
    fwd_hist_.push_back(fwd);
    const size_t keep = size_t(std::max(pos_window_, fwd_window_));
    if (pos_hist_.size() > keep) {
      pos_hist_.erase(pos_hist_.begin());
      fwd_hist_.erase(fwd_hist_.begin());
    }
    pos = trailingFit(pos_hist_, pos_window_, opt_.order);
    fwd = trailingFit(fwd_hist_, fwd_window_, opt_.order);
    pos.y = 0;
  }
  root_pos = pos;
  root_rot = last_rot_ = facingRotation(normalize(fwd), last_rot_);
}

// ---- resampling and leg length -------------------------------------------------------------------

Motion resampleMotion(const Motion& m, double fps, int frames) {
  if (!(fps > 0) || !std::isfinite(fps)) fail("resample: frame rate must be positive, got " + std::to_string(fps));
  if (m.frames == 0) fail("resample: the motion has no frames");
  const double dt = 1.0 / fps;
  if (std::abs(dt - m.frame_time) < 1e-9 && (frames <= 0 || frames == m.frames)) return m;
  const int n = frames > 0 ? frames : int(std::floor(m.duration() * fps + 1e-6)) + 1;
  if (n > 100000000) fail("resample: " + std::to_string(n) + " frames is too many");
  Motion out;
  out.skeleton = m.skeleton;
  out.frame_time = dt;
  out.resize(n);
  const int J = m.joints();
  for (int f = 0; f < n; ++f) {
    double s = f * dt / m.frame_time;
    int a = std::min(int(std::floor(s)), m.frames - 1);
    int b = std::min(a + 1, m.frames - 1);
    double t = a == b ? 0.0 : s - a;  // past the end: hold the last frame
    for (int j = 0; j < J; ++j) {
      out.position(f, j) = lerp(m.position(a, j), m.position(b, j), t);
      out.rotation(f, j) = slerp(m.rotation(a, j), m.rotation(b, j), t);
    }
  }
  return out;
}

double legLength(const Skeleton& sk, const SkeletonMap& map) {
  double len = 0;
  for (int j = map.left_toe; j > 0; j = sk.parents[j]) len += length(sk.offsets[j]);
  return len;
}

double floorHeight(const Motion& m, int left, int right, const Vec3& up) {
  std::vector<double> lowest;
  std::vector<Vec3> p;
  std::vector<Quat> q;
  for (int f = 0; f < m.frames; ++f) {
    forwardKinematics(m, f, p, q);
    lowest.push_back(std::min(dot(p[size_t(left)], up), dot(p[size_t(right)], up)));
  }
  if (lowest.empty()) return 0;
  std::nth_element(lowest.begin(), lowest.begin() + long(lowest.size() / 2), lowest.end());
  return lowest[lowest.size() / 2];
}

}  // namespace mocha
