#include "mocha/runtime/motion_ops.h"

#include <algorithm>
#include <cassert>
#include <cmath>

#include "mocha/runtime/bvh.h"
#include "mocha/runtime/error.h"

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

// ---- mirroring --------------------------------------------------------------------------------

namespace {

// The 24 signed permutation matrices with determinant -1.
const std::vector<Mat3>& reflections() {
  static const std::vector<Mat3> all = [] {
    std::vector<Mat3> v;
    const int perms[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
    for (const auto& p : perms)
      for (int signs = 0; signs < 8; ++signs) {
        Mat3 m = Mat3::diagonal(0, 0, 0);
        for (int r = 0; r < 3; ++r) m.m[r][p[r]] = (signs >> r) & 1 ? -1.0 : 1.0;
        if (m.determinant() < 0) v.push_back(m);
      }
    return v;
  }();
  return all;
}

double frobenius(const Mat3& a, const Mat3& b) {
  double s = 0;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) s += (a.m[i][j] - b.m[i][j]) * (a.m[i][j] - b.m[i][j]);
  return std::sqrt(s);
}

bool symmetric(const Mat3& a) { return frobenius(a, a.transposed()) < 1e-12; }

}  // namespace

std::string MirrorFrames::describe(const Skeleton& sk) const {
  std::string s;
  for (int j = 0; j < int(A.size()); ++j) {
    if (j) s += ", ";
    s += sk.names[j] + ":";
    for (int c = 0; c < 3; ++c) {
      Vec3 col = A[j].column(c);
      for (int r = 0; r < 3; ++r)
        if (col[r] != 0) s += std::string(" ") + (col[r] < 0 ? "-" : "") + char('x' + r);
    }
  }
  return s;
}

MirrorFrames detectMirrorFrames(const SkeletonMap& map, const std::vector<const Motion*>& motions) {
  const Skeleton& sk = map.skeleton;
  const int J = sk.size();
  const auto children = sk.children();
  // Mean local rotation matrix of every joint over all frames given.
  std::vector<Mat3> mean(size_t(J), Mat3::diagonal(0, 0, 0));
  long long count = 0;
  for (const Motion* m : motions) {
    assert(m->joints() == J);
    for (int f = 0; f < m->frames; ++f, ++count)
      for (int j = 0; j < J; ++j) {
        Mat3 r = matrixFromQuat(m->rotation(f, j));
        for (int a = 0; a < 3; ++a)
          for (int b = 0; b < 3; ++b) mean[j].m[a][b] += r.m[a][b];
      }
  }
  if (count > 0)
    for (auto& mj : mean)
      for (auto& row : mj.m)
        for (auto& x : row) x /= double(count);
  double scale = 0;
  for (const auto& o : sk.offsets) scale = std::max(scale, length(o));
  const double tol = 1e-3 * std::max(scale, 1e-9);

  MirrorFrames out;
  out.A.assign(size_t(J), Mat3::diagonal(-1, 1, 1));
  std::vector<char> done(size_t(J), 0);
  for (int j = 0; j < J; ++j) {
    if (done[j]) continue;
    const int k = map.mirror_of[j];
    const bool self = k == j;
    // Offsets that A must carry from j's frame to k's: children and the End Site.
    auto posError = [&](const Mat3& A) {
      double e = 0;
      for (int c : children[j]) e += length(A * sk.offsets[c] - sk.offsets[map.mirror_of[c]]);
      if (sk.has_end_site[j] && sk.has_end_site[k]) e += length(A * sk.end_sites[j] - sk.end_sites[k]);
      return e;
    };
    double best_pos = 1e300;
    for (const Mat3& A : reflections())
      if (!self || symmetric(A)) best_pos = std::min(best_pos, posError(A));
    const int p = sk.parents[j], pk = sk.parents[k];
    double best = 1e300;
    Mat3 chosen = out.A[j];
    for (const Mat3& A : reflections()) {
      if (self && !symmetric(A)) continue;
      if (posError(A) > best_pos + tol) continue;
      double e = 0;
      if (p >= 0 && count > 0) {
        // lrot'_j = A_p^T lrot_k A_j should look like lrot_j (and the same for k).
        e += frobenius(out.A[p].transposed() * mean[k] * A, mean[j]);
        if (!self) e += frobenius(out.A[pk].transposed() * mean[j] * A.transposed(), mean[k]);
      }
      if (e < best - 1e-9) {
        best = e;
        chosen = A;
      }
    }
    out.A[j] = chosen;
    out.A[k] = chosen.transposed();
    done[j] = done[k] = 1;
  }
  return out;
}

Motion mirrorMotion(const Motion& m, const SkeletonMap& map, const MirrorFrames& fr) {
  assert(m.joints() == map.joints() && int(fr.A.size()) == map.joints());
  Motion out = m;
  const int J = m.joints();
  const Mat3 Mw = Mat3::diagonal(-1, 1, 1);
  std::vector<Mat3> At(static_cast<size_t>(J));
  for (int j = 0; j < J; ++j) At[j] = fr.A[j].transposed();
  for (int j = 0; j < J; ++j) {
    const int k = map.mirror_of[j], p = m.skeleton.parents[j];
    out.skeleton.offsets[j] = p < 0 ? Mw * m.skeleton.offsets[0] : At[p] * m.skeleton.offsets[k];
    out.skeleton.end_sites[j] = At[j] * m.skeleton.end_sites[k];
    out.skeleton.has_end_site[j] = m.skeleton.has_end_site[k];
  }
  for (int f = 0; f < m.frames; ++f)
    for (int j = 0; j < J; ++j) {
      const int k = map.mirror_of[j], p = m.skeleton.parents[j];
      const Mat3 r = matrixFromQuat(m.rotation(f, k));
      if (p < 0) {
        out.position(f, j) = Mw * m.position(f, k);
        out.rotation(f, j) = quatFromMatrix(Mw * r * fr.A[j]);
      } else {
        out.position(f, j) = At[p] * m.position(f, k);
        out.rotation(f, j) = quatFromMatrix(At[p] * r * fr.A[j]);
      }
    }
  return out;
}

// ---- resampling and scaling -------------------------------------------------------------------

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

Motion scaleBones(const Motion& m, const SkeletonMap& map, const BoneScale& scale) {
  const int J = m.joints();
  if (!scale.per_joint.empty() && int(scale.per_joint.size()) != J)
    fail("bone scale: " + std::to_string(scale.per_joint.size()) + " factors for " + std::to_string(J) + " joints");
  auto factor = [&](int j) { return scale.global * (scale.per_joint.empty() ? 1.0 : scale.per_joint[j]); };
  for (int j = 0; j < J; ++j)
    if (!(factor(j) > 0) || !std::isfinite(factor(j))) fail("bone scale: factor for joint '" + m.skeleton.names[j] + "' must be positive");
  Motion out = m;
  for (int j = 0; j < J; ++j) out.skeleton.end_sites[j] = m.skeleton.end_sites[j] * factor(j);
  for (int j = 1; j < J; ++j) out.skeleton.offsets[j] = m.skeleton.offsets[j] * factor(m.skeleton.parents[j]);
  const double old_leg = legLength(m.skeleton, map);
  const double root_ratio = old_leg > 0 ? legLength(out.skeleton, map) / old_leg : scale.global;
  out.skeleton.offsets[0] = m.skeleton.offsets[0] * root_ratio;
  for (int f = 0; f < m.frames; ++f) {
    out.position(f, 0) = m.position(f, 0) * root_ratio;
    for (int j = 1; j < J; ++j) out.position(f, j) = m.position(f, j) * factor(m.skeleton.parents[j]);
  }
  return out;
}

Motion loadNetworkMotion(const std::string& path, const SkeletonProfile& profile, double fps, SkeletonMap& map,
                         double metres_per_unit) {
  BvhReadOptions ro;
  BvhUnits units;
  ro.metres_per_unit = metres_per_unit;
  if (ro.metres_per_unit == 0 && !profile.units.empty() && parseUnits(profile.units, units)) ro.metres_per_unit = units.metres_per_unit;
  BvhClip bvh = readBvh(path, ro);
  if (bvh.motion.frames < 2) fail(path + ": the clip has " + std::to_string(bvh.motion.frames) + " frame(s); at least 2 are needed");
  if (!(bvh.motion.fps() >= 1.0 && bvh.motion.fps() <= 1000.0))
    fail(path + ": frame rate " + std::to_string(bvh.motion.fps()) + " fps cannot be resampled (1 to 1000 fps supported)");
  map = mapSkeleton(profile, bvh.motion.skeleton, path);
  Motion net = extractMotion(bvh.motion, map);
  return fps > 0 ? resampleMotion(net, fps) : net;
}

}  // namespace mocha
