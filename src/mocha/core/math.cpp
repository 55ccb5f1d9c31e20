#include "mocha/core/math.h"

#include <algorithm>
#include <cctype>

namespace mocha {

Quat quatFromAxisAngle(const Vec3& axis, double angle) {
  double s = std::sin(angle * 0.5);
  return {std::cos(angle * 0.5), axis.x * s, axis.y * s, axis.z * s};
}

Mat3 matrixFromQuat(const Quat& q) {
  double c[6];
  rotationTo6D(q, c);
  Vec3 c0{c[0], c[2], c[4]}, c1{c[1], c[3], c[5]};
  return Mat3::fromColumns(c0, c1, cross(c0, c1));
}

Quat quatFromMatrix(const Mat3& r) {
  const auto& m = r.m;
  double tr = m[0][0] + m[1][1] + m[2][2];
  Quat q;
  if (tr > 0) {
    double s = std::sqrt(tr + 1.0) * 2;
    q = {0.25 * s, (m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s};
  } else if (m[0][0] > m[1][1] && m[0][0] > m[2][2]) {
    double s = std::sqrt(1.0 + m[0][0] - m[1][1] - m[2][2]) * 2;
    q = {(m[2][1] - m[1][2]) / s, 0.25 * s, (m[0][1] + m[1][0]) / s, (m[0][2] + m[2][0]) / s};
  } else if (m[1][1] > m[2][2]) {
    double s = std::sqrt(1.0 + m[1][1] - m[0][0] - m[2][2]) * 2;
    q = {(m[0][2] - m[2][0]) / s, (m[0][1] + m[1][0]) / s, 0.25 * s, (m[1][2] + m[2][1]) / s};
  } else {
    double s = std::sqrt(1.0 + m[2][2] - m[0][0] - m[1][1]) * 2;
    q = {(m[1][0] - m[0][1]) / s, (m[0][2] + m[2][0]) / s, (m[1][2] + m[2][1]) / s, 0.25 * s};
  }
  return normalize(q);
}

Quat quatBetween(const Vec3& a, const Vec3& b) {
  Vec3 c = cross(a, b);
  Quat q{length(a) * length(b) + dot(a, b), c.x, c.y, c.z};
  double n = std::sqrt(dot(q, q));
  if (n < 1e-12) {
    // Opposite vectors: any axis orthogonal to a.
    Vec3 axis = std::abs(a.x) < 0.9 ? cross(a, Vec3{1, 0, 0}) : cross(a, Vec3{0, 1, 0});
    axis = normalize(axis);
    return {0, axis.x, axis.y, axis.z};
  }
  return {q.w / n, q.x / n, q.y / n, q.z / n};
}

Quat yawFromForward(const Vec3& forward) {
  double angle = std::atan2(forward.x, forward.z);
  return quatFromAxisAngle({0, 1, 0}, angle);
}

double angleBetween(const Quat& a, const Quat& b) {
  // atan2 form: accurate for tiny angles, where acos(dot) loses half the digits.
  Quat d = a.conjugate() * b;
  return 2.0 * std::atan2(length(d.xyz()), std::abs(d.w));
}

Quat slerp(const Quat& a, const Quat& b_in, double t) {
  Quat b = b_in;
  double d = dot(a, b);
  if (d < 0) { b = -b; d = -d; }
  if (d > 0.9995) {
    Quat r{a.w + (b.w - a.w) * t, a.x + (b.x - a.x) * t, a.y + (b.y - a.y) * t, a.z + (b.z - a.z) * t};
    return normalize(r);
  }
  double th = std::acos(d);
  double s = std::sin(th);
  double wa = std::sin((1 - t) * th) / s, wb = std::sin(t * th) / s;
  return {a.w * wa + b.w * wb, a.x * wa + b.x * wb, a.y * wa + b.y * wb, a.z * wa + b.z * wb};
}

Vec3 quatLog(const Quat& q) {
  Vec3 v = q.xyz();
  double n = length(v);
  if (n < 1e-5) return v;
  return v * (std::atan2(n, q.w) / n);
}

Quat quatExp(const Vec3& v) {
  double n = length(v);
  if (n < 1e-5) return normalize(Quat{1, v.x, v.y, v.z});
  double s = std::sin(n) / n;
  return {std::cos(n), v.x * s, v.y * s, v.z * s};
}

Vec3 toRotationVector(const Quat& q) { return quatLog(positiveW(q)) * 2.0; }
Quat fromRotationVector(const Vec3& r) { return quatExp(r * 0.5); }

Mat3 matrixFrom6D(const double in[6], bool normalize_first) {
  Vec3 c0{in[0], in[2], in[4]}, c1{in[1], in[3], in[5]};
  if (normalize_first) c0 = normalize(c0);
  Vec3 c2 = normalize(cross(c0, c1));
  c1 = normalize(cross(c2, c0));
  return Mat3::fromColumns(c0, c1, c2);
}

bool EulerOrder::parse(const char* text, EulerOrder& out) {
  int seen = 0;
  for (int i = 0; i < 3; ++i) {
    if (!text[i]) return false;
    char c = char(std::toupper(static_cast<unsigned char>(text[i])));
    if (c < 'X' || c > 'Z') return false;
    int a = c - 'X';
    if (seen & (1 << a)) return false;
    seen |= 1 << a;
    out.axes[i] = a;
  }
  return text[3] == '\0';
}

std::array<char, 4> EulerOrder::name() const {
  return {char('X' + axes[0]), char('X' + axes[1]), char('X' + axes[2]), '\0'};
}

static Quat axisQuat(int axis, double angle) {
  Vec3 a;
  a[axis] = 1;
  return quatFromAxisAngle(a, angle);
}

Quat quatFromEuler(const Vec3& e, const EulerOrder& o) {
  return axisQuat(o.axes[0], e[0]) * axisQuat(o.axes[1], e[1]) * axisQuat(o.axes[2], e[2]);
}

Vec3 eulerFromQuat(const Quat& q, const EulerOrder& o) {
  // R = R_i(e0) R_j(e1) R_k(e2); s = +1 for cyclic orders (XYZ, YZX, ZXY), -1 otherwise.
  const int i = o.axes[0], j = o.axes[1], k = o.axes[2];
  const double s = ((j - i + 3) % 3 == 1) ? 1.0 : -1.0;
  const auto m = matrixFromQuat(q).m;
  double cy = std::sqrt(m[i][i] * m[i][i] + m[i][j] * m[i][j]);
  double e1 = std::atan2(s * m[i][k], cy);
  double e0, e2;
  if (cy > 1e-9) {
    e0 = std::atan2(-s * m[j][k], m[k][k]);
    e2 = std::atan2(-s * m[i][j], m[i][i]);
  } else {  // gimbal lock: put all of the first/last twist into e0
    e2 = 0;
    e0 = std::atan2(s * m[k][j], m[j][j]);
  }
  return {e0, e1, e2};
}

}  // namespace mocha
