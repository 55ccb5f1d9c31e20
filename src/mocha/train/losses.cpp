#include "mocha/train/losses.h"

#include "mocha/core/error.h"

namespace mocha::train {

namespace F = torch::nn::functional;
using torch::indexing::Slice;

namespace {

torch::Tensor normalizeLast(const torch::Tensor& x, double eps = 1e-8) { return x / (x.norm(2, -1, true) + eps); }

torch::Tensor ch(const torch::Tensor& x, int64_t from, int64_t to) { return x.index({"...", Slice(from, to)}); }

}  // namespace

torch::Tensor matrixFrom6D(const torch::Tensor& six, bool normalize_first) {
  auto c0 = torch::stack({six.select(-1, 0), six.select(-1, 2), six.select(-1, 4)}, -1);
  auto c1 = torch::stack({six.select(-1, 1), six.select(-1, 3), six.select(-1, 5)}, -1);
  if (normalize_first) c0 = normalizeLast(c0);
  auto c2 = normalizeLast(torch::cross(c0, c1, -1));
  c1 = normalizeLast(torch::cross(c2, c0, -1));
  return torch::stack({c0, c1, c2}, -1);  // columns
}

torch::Tensor sixDFromMatrix(const torch::Tensor& m) {
  auto two = m.index({"...", Slice(), Slice(0, 2)});  // (..., 3, 2)
  auto sizes = m.sizes().vec();
  sizes.pop_back();
  sizes.back() = 6;
  return two.reshape(sizes);
}

torch::Tensor quatFromMatrix(const torch::Tensor& t) {
  auto e = [&](int i, int j) { return t.select(-1, j).select(-1, i); };
  auto m00 = e(0, 0), m01 = e(0, 1), m02 = e(0, 2), m10 = e(1, 0), m11 = e(1, 1), m12 = e(1, 2), m20 = e(2, 0), m21 = e(2, 1),
       m22 = e(2, 2);
  auto a = torch::stack({m21 - m12, 1.0 + m00 - m11 - m22, m10 + m01, m02 + m20}, -1);
  auto b = torch::stack({m02 - m20, m10 + m01, 1.0 - m00 + m11 - m22, m21 + m12}, -1);
  auto c = torch::stack({m10 - m01, m02 + m20, m21 + m12, 1.0 - m00 - m11 + m22}, -1);
  auto d = torch::stack({1.0 + m00 + m11 + m22, m21 - m12, m02 - m20, m10 - m01}, -1);
  auto q = torch::where((m22 < 0).unsqueeze(-1), torch::where((m00 > m11).unsqueeze(-1), a, b),
                        torch::where((m00 < -m11).unsqueeze(-1), c, d));
  return normalizeLast(q);
}

torch::Tensor matrixFromQuat(const torch::Tensor& q) {
  auto w = q.select(-1, 0), x = q.select(-1, 1), y = q.select(-1, 2), z = q.select(-1, 3);
  auto r0 = torch::stack({1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)}, -1);
  auto r1 = torch::stack({2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)}, -1);
  auto r2 = torch::stack({2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)}, -1);
  return torch::stack({r0, r1, r2}, -2);  // rows
}

torch::Tensor quatMul(const torch::Tensor& a, const torch::Tensor& b) {
  auto aw = a.select(-1, 0), ax = a.select(-1, 1), ay = a.select(-1, 2), az = a.select(-1, 3);
  auto bw = b.select(-1, 0), bx = b.select(-1, 1), by = b.select(-1, 2), bz = b.select(-1, 3);
  return torch::stack({aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                       aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw},
                      -1);
}

torch::Tensor quatRotate(const torch::Tensor& q, const torch::Tensor& v) {
  auto w = q.index({"...", Slice(0, 1)});
  auto u = q.index({"...", Slice(1, 4)});
  auto t = 2.0 * torch::cross(u, v, -1);
  return v + w * t + torch::cross(u, t, -1);
}

torch::Tensor xFromY(const torch::Tensor& y, const std::vector<int>& parents, bool normalize_6d) {
  const int B = int(parents.size());
  if (y.size(-2) != B) fail("xFromY: " + std::to_string(y.size(-2)) + " bones but " + std::to_string(B) + " parents");
  auto pos = ch(y, 0, 3), vel = ch(y, 9, 12), ang = ch(y, 12, 15);
  auto q = quatFromMatrix(matrixFrom6D(ch(y, 3, 9), normalize_6d));
  std::vector<torch::Tensor> gp(B), gq(B), gv(B), ga(B);
  for (int j = 0; j < B; ++j) {
    auto lp = pos.select(-2, j), lq = q.select(-2, j), lv = vel.select(-2, j), la = ang.select(-2, j);
    const int p = parents[j];
    if (p < 0) {
      gp[j] = lp; gq[j] = lq; gv[j] = lv; ga[j] = la;
      continue;
    }
    auto off = quatRotate(gq[p], lp);
    gp[j] = off + gp[p];
    gq[j] = quatMul(gq[p], lq);
    gv[j] = quatRotate(gq[p], lv) + torch::cross(ga[p], off, -1) + gv[p];
    ga[j] = quatRotate(gq[p], la) + ga[p];
  }
  auto Gp = torch::stack(gp, -2), Gq = torch::stack(gq, -2), Gv = torch::stack(gv, -2), Ga = torch::stack(ga, -2);
  auto inv = (Gq.index({"...", Slice(0, 1), Slice()}) * torch::tensor({1.f, -1.f, -1.f, -1.f}, y.options())).expand_as(Gq);
  auto Xp = quatRotate(inv, Gp - Gp.index({"...", Slice(0, 1), Slice()}));
  auto Xq = quatMul(inv, Gq);
  auto Xv = quatRotate(inv, Gv), Xa = quatRotate(inv, Ga);
  return torch::cat({Xp, sixDFromMatrix(matrixFromQuat(Xq)), Xv, Xa}, -1);
}

torch::Tensor momentsLoss(const torch::Tensor& y_pred, const torch::Tensor& y_target) {
  if (y_pred.dim() != 4 || y_pred.sizes() != y_target.sizes())
    fail("momentsLoss: prediction and target must be (B, T, J, C) of one shape");
  // Population variances; the small floor keeps the deviation's gradient finite on a still channel.
  auto [var_p, mean_p] = torch::var_mean(y_pred, {1}, /*unbiased=*/false);
  auto [var_t, mean_t] = torch::var_mean(y_target, {1}, /*unbiased=*/false);
  return (mean_p - mean_t).abs().mean() + ((var_p + 1e-6).sqrt() - (var_t + 1e-6).sqrt()).abs().mean();
}

torch::Tensor reconstructionLoss(const torch::Tensor& y_pred, const torch::Tensor& y_true, const std::vector<int>& parents, double fps,
                                 const ReconstructionWeights& w, bool normalize_6d, std::map<std::string, torch::Tensor>* terms) {
  auto yp = torch::cat({y_true.index({Slice(), Slice(), Slice(0, 1)}), y_pred}, 2);
  const int B = int(parents.size());
  if (yp.size(2) != B || y_true.size(2) != B) fail("reconstructionLoss: bone counts disagree with the parents");
  // Matrix forward kinematics with velocities, relative to bone 0.
  auto fk = [&](const torch::Tensor& y, torch::Tensor& Qp, torch::Tensor& Qr, torch::Tensor& Qv, torch::Tensor& Qa) {
    auto pos = ch(y, 0, 3).unsqueeze(-1), vel = ch(y, 9, 12).unsqueeze(-1), ang = ch(y, 12, 15);
    auto R = matrixFrom6D(ch(y, 3, 9), normalize_6d);
    std::vector<torch::Tensor> gp(B), gr(B), gv(B), ga(B);
    for (int j = 0; j < B; ++j) {
      auto lp = pos.select(2, j), lr = R.select(2, j), lv = vel.select(2, j), la = ang.select(2, j);
      const int p = parents[j];
      if (p < 0) {
        gp[j] = lp; gr[j] = lr; gv[j] = lv; ga[j] = la;
        continue;
      }
      auto off = torch::matmul(gr[p], lp);
      gp[j] = off + gp[p];
      gr[j] = torch::matmul(gr[p], lr);
      gv[j] = torch::matmul(gr[p], lv) + torch::cross(ga[p], off.squeeze(-1), -1).unsqueeze(-1) + gv[p];
      ga[j] = torch::matmul(gr[p], la.unsqueeze(-1)).squeeze(-1) + ga[p];
    }
    auto Gp = torch::stack(gp, 2), Gr = torch::stack(gr, 2), Gv = torch::stack(gv, 2), Ga = torch::stack(ga, 2).unsqueeze(-1);
    auto inv = Gr.index({Slice(), Slice(), Slice(0, 1)}).transpose(-1, -2);
    Qp = torch::matmul(inv, Gp - Gp.index({Slice(), Slice(), Slice(0, 1)})).squeeze(-1);
    Qr = torch::matmul(inv, Gr);
    Qv = torch::matmul(inv, Gv).squeeze(-1);
    Qa = torch::matmul(inv, Ga).squeeze(-1);
  };
  torch::Tensor pQp, pQr, pQv, pQa, tQp, tQr, tQv, tQa;
  fk(yp, pQp, pQr, pQv, pQa);
  fk(y_true, tQp, tQr, tQv, tQa);
  auto mae = [](const torch::Tensor& a, const torch::Tensor& b) { return (a - b).abs().mean(); };
  auto diff = [&](const torch::Tensor& x) {
    const int64_t T = x.size(1);
    return (x.index({Slice(), Slice(1, T)}) - x.index({Slice(), Slice(0, T - 1)})) * fps;
  };
  const std::pair<const char*, torch::Tensor> parts[] = {
      {"y_pos", w.y_pos * mae(ch(yp, 0, 3), ch(y_true, 0, 3))},
      {"y_rot", w.y_rot * mae(ch(yp, 3, 9), ch(y_true, 3, 9))},
      {"y_vel", w.y_vel * mae(ch(yp, 9, 12), ch(y_true, 9, 12))},
      {"y_ang", w.y_ang * mae(ch(yp, 12, 15), ch(y_true, 12, 15))},
      {"x_pos", w.x_pos * mae(pQp, tQp)},
      {"x_rot", w.x_rot * mae(pQr, tQr)},
      {"x_vel", w.x_vel * mae(pQv, tQv)},
      {"x_ang", w.x_ang * mae(pQa, tQa)},
      {"dy_pos", w.dy_pos * mae(diff(ch(yp, 0, 3)), diff(ch(y_true, 0, 3)))},
      {"dy_rot", w.dy_rot * mae(diff(ch(yp, 3, 9)), diff(ch(y_true, 3, 9)))},
      {"dx_pos", w.dx_pos * mae(diff(pQp), diff(tQp))},
      {"dx_rot", w.dx_rot * mae(diff(pQr), diff(tQr))}};
  torch::Tensor loss = parts[0].second;
  for (size_t i = 1; i < std::size(parts); ++i) loss = loss + parts[i].second;
  if (terms)
    for (const auto& [name, t] : parts) (*terms)[name] = t.detach();
  return loss;
}

ProjectorImpl::ProjectorImpl(int channels, int hidden, int out) {
  fc1 = register_module("fc1", torch::nn::Linear(channels, hidden));
  fc2 = register_module("fc2", torch::nn::Linear(hidden, out));
}

torch::Tensor ProjectorImpl::forward(const torch::Tensor& features, const torch::Tensor& patch_ids) {
  auto x = features.index_select(1, patch_ids);
  x = x.reshape({-1, x.size(2)});
  return fc2->forward(torch::relu(fc1->forward(x)));
}

torch::Tensor patchNceLoss(const torch::Tensor& q_in, const torch::Tensor& k_in, double temperature, NceNegatives negatives,
                           int patches_per_sample, const torch::Tensor& all_keys, int64_t first_row) {
  // Rows are L2-normalised here (the projector's output is not), keys detached.
  auto unit = [](const torch::Tensor& t) { return t / (t.norm(2, 1, true) + 1e-7); };
  auto q = unit(q_in);
  auto k = unit(k_in.detach());
  const int64_t M = q.size(0), D = q.size(1);
  auto l_pos = (q * k).sum(1, true);  // (M, 1)
  auto target = torch::zeros({M}, torch::TensorOptions().dtype(torch::kLong).device(q.device()));
  if (negatives == NceNegatives::Minibatch && all_keys.defined()) {
    auto l_neg = torch::mm(q, unit(all_keys.detach()).t());  // (M, every rank's rows)
    auto own = (torch::arange(M, target.options()) + first_row).unsqueeze(1);
    auto mask = torch::zeros_like(l_neg, torch::TensorOptions().dtype(torch::kBool)).scatter_(1, own, true);
    return F::cross_entropy(torch::cat({l_pos, l_neg.masked_fill(mask, -10.0)}, 1) / temperature, target);
  }
  const int64_t groups = negatives == NceNegatives::Minibatch ? 1 : M / patches_per_sample;
  auto qg = q.view({groups, -1, D}), kg = k.view({groups, -1, D});
  const int64_t n = qg.size(1);
  auto l_neg = torch::bmm(qg, kg.transpose(2, 1));
  auto diagonal = torch::eye(n, torch::TensorOptions().dtype(torch::kBool).device(q.device())).unsqueeze(0);
  l_neg = l_neg.masked_fill(diagonal, -10.0).view({-1, n});
  auto logits = torch::cat({l_pos, l_neg}, 1) / temperature;
  return F::cross_entropy(logits, target);
}

}  // namespace mocha::train
