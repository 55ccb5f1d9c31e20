#include "mocha/data/augment.h"

#include <cassert>
#include <cmath>

#include "mocha/core/error.h"

namespace mocha {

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

}  // namespace mocha
