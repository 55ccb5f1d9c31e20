#include "mocha/eval/metrics.h"

#include <torch/torch.h>

#include <algorithm>
#include <cmath>

#include "mocha/core/error.h"

namespace mocha::eval {

namespace {

torch::Tensor rows(const std::vector<float>& v, int dim, const char* which) {
  if (dim <= 0 || v.size() % size_t(dim) != 0) fail(std::string("frechet distance: the ") + which + " set is not a whole number of rows");
  const int64_t n = int64_t(v.size()) / dim;
  if (n < 2) fail(std::string("frechet distance: the ") + which + " set needs at least 2 samples");
  return torch::from_blob(const_cast<float*>(v.data()), {n, dim}, torch::kFloat32).to(torch::kFloat64);
}

torch::Tensor covariance(const torch::Tensor& x, const torch::Tensor& mean) {
  auto c = x - mean;
  return torch::matmul(c.t(), c) / double(x.size(0) - 1);
}

// Square root of a symmetric positive semi-definite matrix.
torch::Tensor sqrtSymmetric(const torch::Tensor& s) {
  auto [values, vectors] = torch::linalg_eigh(s);
  return torch::matmul(vectors * values.clamp_min(0).sqrt().unsqueeze(0), vectors.t());
}

}  // namespace

double frechetDistance(const std::vector<float>& a, const std::vector<float>& b, int dim) {
  torch::NoGradGuard ng;
  auto xa = rows(a, dim, "first"), xb = rows(b, dim, "second");
  auto ma = xa.mean(0), mb = xb.mean(0);
  auto sa = covariance(xa, ma), sb = covariance(xb, mb);
  auto ra = sqrtSymmetric(sa);
  auto m = torch::matmul(torch::matmul(ra, sb), ra);
  m = 0.5 * (m + m.t());  // symmetric up to rounding
  auto cross = torch::linalg_eigvalsh(m).clamp_min(0).sqrt().sum();
  const double d = (ma - mb).pow(2).sum().item<double>() + (sa.trace() + sb.trace() - 2.0 * cross).item<double>();
  return std::max(0.0, d);
}

Plausibility plausibility(const Motion& m, const SkeletonMap& map, const PlausibilityOptions& o, const Skeleton* target,
                          const Motion* reference) {
  Plausibility out;
  const int n = m.frames, J = m.joints();
  if (n < 1) return out;
  const double fps = m.fps();
  std::vector<std::vector<Vec3>> g(static_cast<size_t>(n));
  std::vector<Quat> gr;
  for (int f = 0; f < n; ++f) forwardKinematics(m, f, g[f], gr);
  // Foot skating.
  const int toes[2] = {map.left_toe, map.right_toe};
  // The floor: the median over the frames of the lower toe's height (the planted toe's, in a
  // walk). Not the lowest: a single frame whose toe dips below the floor would raise the
  // threshold for every other frame's.
  std::vector<double> lower(static_cast<size_t>(n));
  for (int f = 0; f < n; ++f) lower[size_t(f)] = std::min(g[f][toes[0]].y, g[f][toes[1]].y);
  std::nth_element(lower.begin(), lower.begin() + n / 2, lower.end());
  const double ground = lower[size_t(n / 2)];
  int skating = 0;
  for (int f = 1; f < n; ++f) {
    bool slide = false;
    for (int t : toes) {
      const Vec3 d = g[f][t] - g[f - 1][t];
      const double speed = std::sqrt(d.x * d.x + d.z * d.z) * fps;
      if (g[f][t].y - ground < o.contact_height && speed > o.skate_speed) slide = true;
    }
    skating += slide;
  }
  out.skate_ratio = n > 1 ? double(skating) / double(n - 1) : 0.0;
  // Jerk: third finite differences.
  if (n >= 4) {
    double sum = 0;
    for (int f = 3; f < n; ++f)
      for (int j = 0; j < J; ++j) sum += length(g[f][j] - g[f - 1][j] * 3.0 + g[f - 2][j] * 3.0 - g[f - 3][j]);
    out.jerk = sum * fps * fps * fps / double((n - 3) * J);
  }
  if (target) {
    if (target->size() != J) fail("plausibility: the target skeleton has " + std::to_string(target->size()) + " joints, the motion " + std::to_string(J));
    double sum = 0;
    long long count = 0;
    for (int f = 0; f < n; ++f)
      for (int j = 1; j < J; ++j, ++count) sum += std::abs(length(g[f][j] - g[f][m.skeleton.parents[j]]) - length(target->offsets[j]));
    out.bone_length_cm = count ? 100.0 * sum / double(count) : 0.0;
  }
  if (reference) {
    if (reference->frames != n || reference->joints() != J) fail("plausibility: the reference motion has another frame or joint count");
    const Vec3 a0 = m.position(0, 0), b0 = reference->position(0, 0);
    double sum = 0;
    for (int f = 0; f < n; ++f) {
      const Vec3 d = (m.position(f, 0) - a0) - (reference->position(f, 0) - b0);
      sum += std::sqrt(d.x * d.x + d.z * d.z);
    }
    out.root_deviation_cm = 100.0 * sum / double(n);
  }
  return out;
}

double rotationSpread(const Motion& m, int window, int stride, const std::vector<char>* skip) {
  if (m.frames < 1 || m.joints() < 2) return 0;
  const int T = std::min(window, m.frames);
  auto skipped = [&](int j) { return skip && size_t(j) < skip->size() && (*skip)[size_t(j)]; };
  int joints = 0;
  for (int j = 1; j < m.joints(); ++j) joints += !skipped(j);
  if (joints == 0) return 0;
  double sum = 0;
  int count = 0;
  for (int start = 0; start + T <= m.frames; start += std::max(1, stride)) {
    double windows_sum = 0;
    for (int j = 1; j < m.joints(); ++j) {
      if (skipped(j)) continue;
      // Mean rotation: sign-aligned quaternions averaged and normalised (close to the Karcher mean
      // for the spreads of a second of motion).
      const Quat first = m.rotation(start, j);
      Quat mean{0, 0, 0, 0};
      for (int f = start; f < start + T; ++f) {
        Quat q = m.rotation(f, j);
        if (dot(q, first) < 0) q = Quat{-q.w, -q.x, -q.y, -q.z};
        mean = Quat{mean.w + q.w, mean.x + q.x, mean.y + q.y, mean.z + q.z};
      }
      mean = normalize(mean);
      double sq = 0;
      for (int f = start; f < start + T; ++f) {
        const double a = angleBetween(m.rotation(f, j), mean);
        sq += a * a;
      }
      windows_sum += std::sqrt(sq / T);
    }
    sum += windows_sum / joints;
    ++count;
  }
  return count ? sum / count : 0;
}

}  // namespace mocha::eval
