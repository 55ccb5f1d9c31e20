#include "mocha/eval/tsne.h"

#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <sstream>

#include "mocha/core/error.h"
#include "mocha/core/file.h"

namespace mocha::eval {

namespace {

// Rows projected on their `k` leading principal axes (scaled by the axis' standard deviation),
// through the n x n Gram matrix: cheap when the rows are long (context features: N * C values).
std::vector<double> principalComponents(const std::vector<float>& points, int n, int dims, int k) {
  // One thread: with two, the threaded BLAS/LAPACK gave run-to-run differences in the last bits,
  // which t-SNE's iterations amplify into a different picture.
  struct OneThread {
    int before = at::get_num_threads();
    OneThread() { at::set_num_threads(1); }
    ~OneThread() { at::set_num_threads(before); }
  } one_thread;
  auto x = torch::from_blob(const_cast<float*>(points.data()), {n, dims}, torch::kFloat32).to(torch::kFloat64);
  x = x - x.mean(0, true);
  auto gram = torch::mm(x, x.t());
  auto [values, vectors] = torch::linalg::eigh(gram, "L");  // ascending
  k = std::min(k, n);
  auto top = vectors.narrow(1, n - k, k).flip({1}) * values.narrow(0, n - k, k).flip({0}).clamp_min(0).sqrt().unsqueeze(0);
  top = top.contiguous();
  return std::vector<double>(top.data_ptr<double>(), top.data_ptr<double>() + top.numel());
}

// Conditional probabilities p_{j|i} with the bandwidth of each row searched so that the row's
// entropy is log(perplexity); returns the symmetrised joint P (n x n, sums to 1).
std::vector<double> jointProbabilities(const std::vector<double>& y, int n, int d, double perplexity) {
  std::vector<double> dist(size_t(n) * n, 0.0);
  for (int i = 0; i < n; ++i)
    for (int j = i + 1; j < n; ++j) {
      double s = 0;
      for (int c = 0; c < d; ++c) {
        const double t = y[size_t(i) * d + c] - y[size_t(j) * d + c];
        s += t * t;
      }
      dist[size_t(i) * n + j] = dist[size_t(j) * n + i] = s;
    }
  std::vector<double> p(size_t(n) * n, 0.0), row(n);
  const double target = std::log(perplexity);
  for (int i = 0; i < n; ++i) {
    const double* di = dist.data() + size_t(i) * n;
    double lo = 0, hi = INFINITY, beta = 1.0;
    // Scale-free start: beta relative to the row's mean distance.
    double mean = 0;
    for (int j = 0; j < n; ++j) mean += di[j];
    mean /= std::max(1, n - 1);
    if (mean > 0) beta = 1.0 / mean;
    for (int it = 0; it < 100; ++it) {
      double sum = 0, dmin = INFINITY;
      for (int j = 0; j < n; ++j)
        if (j != i) dmin = std::min(dmin, di[j]);
      for (int j = 0; j < n; ++j) {
        row[j] = j == i ? 0.0 : std::exp(-beta * (di[j] - dmin));
        sum += row[j];
      }
      double h = 0;
      for (int j = 0; j < n; ++j)
        if (row[j] > 0) h += beta * (di[j] - dmin) * row[j];
      h = h / sum + std::log(sum);  // entropy of the normalised row
      if (std::abs(h - target) < 1e-5) break;
      if (h > target) {
        lo = beta;
        beta = std::isinf(hi) ? beta * 2 : (beta + hi) / 2;
      } else {
        hi = beta;
        beta = (beta + lo) / 2;
      }
    }
    double sum = 0;
    for (int j = 0; j < n; ++j) sum += row[j];
    for (int j = 0; j < n; ++j) p[size_t(i) * n + j] = row[j] / sum;
  }
  for (int i = 0; i < n; ++i)
    for (int j = i + 1; j < n; ++j) {
      const double v = (p[size_t(i) * n + j] + p[size_t(j) * n + i]) / (2.0 * n);
      p[size_t(i) * n + j] = p[size_t(j) * n + i] = std::max(v, 1e-12);
    }
  return p;
}

}  // namespace

std::vector<double> tsne(const std::vector<float>& points, int dims, const TsneOptions& o) {
  if (dims < 1 || points.size() % size_t(dims) != 0) fail("t-SNE: " + std::to_string(points.size()) + " values are not rows of " + std::to_string(dims));
  const int n = int(points.size() / size_t(dims));
  if (n < 4) fail("t-SNE: needs at least 4 points, got " + std::to_string(n));
  for (float v : points)
    if (!std::isfinite(v)) fail("t-SNE: a point has a non-finite value");
  const int d = std::min({o.pca_dims, dims, n});
  const std::vector<double> reduced = principalComponents(points, n, dims, d);
  const double perplexity = std::min(o.perplexity, (n - 1) / 3.0);
  std::vector<double> P = jointProbabilities(reduced, n, d, perplexity);

  // Initialisation: the two leading principal components, scaled to a standard deviation of 1e-4,
  // with a tiny seeded jitter so that identical points can separate.
  std::vector<double> y(size_t(n) * 2), update(size_t(n) * 2, 0.0), gains(size_t(n) * 2, 1.0), grad(size_t(n) * 2);
  {
    double sd = 0;
    for (int i = 0; i < n; ++i) sd += reduced[size_t(i) * d] * reduced[size_t(i) * d];
    sd = std::sqrt(sd / n);
    std::mt19937_64 rng(o.seed);
    std::normal_distribution<double> jitter(0.0, 1e-6);
    for (int i = 0; i < n; ++i)
      for (int c = 0; c < 2; ++c) {
        const double v = c < d ? reduced[size_t(i) * d + c] : 0.0;
        y[size_t(i) * 2 + c] = (sd > 0 ? v / sd * 1e-4 : 0.0) + jitter(rng);
      }
  }
  const double lr = o.learning_rate > 0 ? o.learning_rate : std::max(n / o.exaggeration / 4.0, 50.0);
  std::vector<double> q(size_t(n) * n);
  for (int it = 0; it < o.iterations; ++it) {
    const double exag = it < o.exaggeration_iterations ? o.exaggeration : 1.0;
    const double momentum = it < o.exaggeration_iterations ? 0.5 : 0.8;
    // Student-t affinities.
    double qsum = 0;
    for (int i = 0; i < n; ++i)
      for (int j = i + 1; j < n; ++j) {
        const double dx = y[size_t(i) * 2] - y[size_t(j) * 2], dy = y[size_t(i) * 2 + 1] - y[size_t(j) * 2 + 1];
        const double w = 1.0 / (1.0 + dx * dx + dy * dy);
        q[size_t(i) * n + j] = w;
        qsum += 2 * w;
      }
    std::fill(grad.begin(), grad.end(), 0.0);
    for (int i = 0; i < n; ++i)
      for (int j = i + 1; j < n; ++j) {
        const double w = q[size_t(i) * n + j];
        const double f = 4.0 * (exag * P[size_t(i) * n + j] - w / qsum) * w;
        const double dx = y[size_t(i) * 2] - y[size_t(j) * 2], dy = y[size_t(i) * 2 + 1] - y[size_t(j) * 2 + 1];
        grad[size_t(i) * 2] += f * dx;
        grad[size_t(i) * 2 + 1] += f * dy;
        grad[size_t(j) * 2] -= f * dx;
        grad[size_t(j) * 2 + 1] -= f * dy;
      }
    double mx = 0, my = 0;
    for (size_t k = 0; k < y.size(); ++k) {
      const bool same = (grad[k] > 0) == (update[k] > 0);
      gains[k] = std::max(0.01, same ? gains[k] * 0.8 : gains[k] + 0.2);
      update[k] = momentum * update[k] - lr * gains[k] * grad[k];
      y[k] += update[k];
    }
    for (int i = 0; i < n; ++i) {
      mx += y[size_t(i) * 2];
      my += y[size_t(i) * 2 + 1];
    }
    for (int i = 0; i < n; ++i) {
      y[size_t(i) * 2] -= mx / n;
      y[size_t(i) * 2 + 1] -= my / n;
    }
  }
  return y;
}

void writeScatterSvg(const std::string& path, const std::vector<double>& xy, const std::vector<int>& group,
                     const std::vector<std::string>& names, const std::vector<ScatterHighlight>& highlights, const std::string& title) {
  const size_t n = xy.size() / 2;
  if (group.size() != n) fail("scatter plot: " + std::to_string(group.size()) + " groups for " + std::to_string(n) + " points");
  // Colour-blind-friendly qualitative palette (Okabe-Ito, then Tableau), cycled.
  static const char* palette[] = {"#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00", "#F0E442",
                                  "#4E79A7", "#B07AA1", "#9C755F", "#76B7B2", "#FF9DA7"};
  const int W = 760, H = 600, plot = 520, left = 20, top = 40;
  double x0 = INFINITY, x1 = -INFINITY, y0 = INFINITY, y1 = -INFINITY;
  for (size_t i = 0; i < n; ++i) {
    x0 = std::min(x0, xy[2 * i]);
    x1 = std::max(x1, xy[2 * i]);
    y0 = std::min(y0, xy[2 * i + 1]);
    y1 = std::max(y1, xy[2 * i + 1]);
  }
  const double span = std::max({x1 - x0, y1 - y0, 1e-12});
  auto px = [&](size_t i) { return left + 10 + (xy[2 * i] - x0) / span * (plot - 20); };
  auto py = [&](size_t i) { return top + 10 + (y1 - xy[2 * i + 1]) / span * (plot - 20); };
  auto esc = [](const std::string& s) {
    std::string o;
    for (char c : s) o += c == '<' ? std::string("&lt;") : c == '>' ? std::string("&gt;") : c == '&' ? std::string("&amp;") : std::string(1, c);
    return o;
  };
  std::ostringstream s;
  s << "<svg xmlns='http://www.w3.org/2000/svg' width='" << W << "' height='" << H << "' font-family='sans-serif' font-size='12'>\n";
  s << "<rect width='100%' height='100%' fill='white'/>\n";
  s << "<text x='" << left << "' y='24' font-size='15'>" << esc(title) << "</text>\n";
  s << "<rect x='" << left << "' y='" << top << "' width='" << plot << "' height='" << plot << "' fill='none' stroke='#bbb'/>\n";
  char buf[160];
  for (size_t i = 0; i < n; ++i) {
    std::snprintf(buf, sizeof buf, "<circle cx='%.1f' cy='%.1f' r='2.6' fill='%s' fill-opacity='0.65'/>\n", px(i), py(i),
                  palette[size_t(std::max(0, group[i])) % (sizeof palette / sizeof *palette)]);
    s << buf;
  }
  std::vector<std::pair<double, double>> placed;  // label anchors so far: labels must not overlap
  for (const ScatterHighlight& h : highlights) {
    if (h.index < 0 || size_t(h.index) >= n) fail("scatter plot: highlighted point " + std::to_string(h.index) + " does not exist");
    const double cx = px(size_t(h.index)), cy = py(size_t(h.index));
    std::snprintf(buf, sizeof buf, "<circle cx='%.1f' cy='%.1f' r='7' fill='none' stroke='black' stroke-width='2'/>\n", cx, cy);
    s << buf;
    double lx = cx + 9, ly = cy - 6;
    for (bool moved = true; moved;) {
      moved = false;
      for (const auto& [ox, oy] : placed)
        if (std::abs(ox - lx) < 110 && std::abs(oy - ly) < 14) {
          ly = oy + 15;
          moved = true;
        }
    }
    placed.emplace_back(lx, ly);
    std::snprintf(buf, sizeof buf, "<text x='%.1f' y='%.1f'>", lx, ly);
    s << buf << esc(h.label) << "</text>\n";
  }
  for (size_t g = 0; g < names.size(); ++g) {
    const int ly = top + 10 + int(g) * 20;
    s << "<circle cx='" << left + plot + 24 << "' cy='" << ly << "' r='5' fill='" << palette[g % (sizeof palette / sizeof *palette)] << "'/>\n";
    s << "<text x='" << left + plot + 36 << "' y='" << ly + 4 << "'>" << esc(names[g]) << "</text>\n";
  }
  s << "</svg>\n";
  writeFileAtomic(path, s.str());
}

}  // namespace mocha::eval
