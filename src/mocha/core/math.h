// Small value types for motion maths: Vec3, Quat, Mat3 (templated on the scalar).
//
// Conventions (shared by the whole project):
// - Right-handed, Y up. A character facing its reference direction faces +Z; its left is +X.
// - Units: metres and seconds inside mocha (BVH units are converted at load time).
// - Quat stores (w, x, y, z) in that order, Hamilton product: (a * b) rotates by b first, then a.
//   Unit quaternions are assumed everywhere; the inverse is the conjugate.
// - Mat3 is row-major, acting on column vectors: v' = M v. Column c is M.m[.][c].
// - 6D rotation = the first two *columns* of the rotation matrix, flattened row-major:
//   [R00, R01, R10, R11, R20, R21] (the reference implementation's layout).
// - Angles are radians inside; BVH files store degrees.
#pragma once

#include <array>
#include <cmath>
#include <cstddef>

namespace mocha {

template <typename T>
struct Vec3T {
  T x = 0, y = 0, z = 0;
  constexpr Vec3T() = default;
  constexpr Vec3T(T x_, T y_, T z_) : x(x_), y(y_), z(z_) {}
  template <typename U>
  constexpr explicit Vec3T(const Vec3T<U>& o) : x(T(o.x)), y(T(o.y)), z(T(o.z)) {}
  T& operator[](int i) { return i == 0 ? x : (i == 1 ? y : z); }
  T operator[](int i) const { return i == 0 ? x : (i == 1 ? y : z); }
  Vec3T operator+(const Vec3T& o) const { return {x + o.x, y + o.y, z + o.z}; }
  Vec3T operator-(const Vec3T& o) const { return {x - o.x, y - o.y, z - o.z}; }
  Vec3T operator-() const { return {-x, -y, -z}; }
  Vec3T operator*(T s) const { return {x * s, y * s, z * s}; }
  Vec3T operator/(T s) const { return {x / s, y / s, z / s}; }
  Vec3T& operator+=(const Vec3T& o) { x += o.x; y += o.y; z += o.z; return *this; }
  Vec3T& operator-=(const Vec3T& o) { x -= o.x; y -= o.y; z -= o.z; return *this; }
  Vec3T& operator*=(T s) { x *= s; y *= s; z *= s; return *this; }
};
template <typename T> Vec3T<T> operator*(T s, const Vec3T<T>& v) { return v * s; }
template <typename T> T dot(const Vec3T<T>& a, const Vec3T<T>& b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
template <typename T> Vec3T<T> cross(const Vec3T<T>& a, const Vec3T<T>& b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
template <typename T> T length(const Vec3T<T>& v) { return std::sqrt(dot(v, v)); }
template <typename T> Vec3T<T> normalize(const Vec3T<T>& v, T eps = T(1e-12)) {
  T n = length(v);
  return n > eps ? v / n : Vec3T<T>{};
}
template <typename T> Vec3T<T> lerp(const Vec3T<T>& a, const Vec3T<T>& b, T t) { return a + (b - a) * t; }

template <typename T>
struct Mat3T {
  // m[row][col]
  std::array<std::array<T, 3>, 3> m{{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}};
  static Mat3T identity() { return {}; }
  static Mat3T fromColumns(const Vec3T<T>& c0, const Vec3T<T>& c1, const Vec3T<T>& c2) {
    Mat3T r;
    for (int i = 0; i < 3; ++i) { r.m[i][0] = c0[i]; r.m[i][1] = c1[i]; r.m[i][2] = c2[i]; }
    return r;
  }
  static Mat3T diagonal(T a, T b, T c) {
    Mat3T r; r.m = {{{a, 0, 0}, {0, b, 0}, {0, 0, c}}};
    return r;
  }
  Vec3T<T> column(int c) const { return {m[0][c], m[1][c], m[2][c]}; }
  Vec3T<T> operator*(const Vec3T<T>& v) const {
    return {m[0][0] * v.x + m[0][1] * v.y + m[0][2] * v.z, m[1][0] * v.x + m[1][1] * v.y + m[1][2] * v.z,
            m[2][0] * v.x + m[2][1] * v.y + m[2][2] * v.z};
  }
  Mat3T operator*(const Mat3T& o) const {
    Mat3T r;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) r.m[i][j] = m[i][0] * o.m[0][j] + m[i][1] * o.m[1][j] + m[i][2] * o.m[2][j];
    return r;
  }
  Mat3T transposed() const {
    Mat3T r;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) r.m[i][j] = m[j][i];
    return r;
  }
  T determinant() const {
    return m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) +
           m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
  }
};

template <typename T>
struct QuatT {
  T w = 1, x = 0, y = 0, z = 0;
  constexpr QuatT() = default;
  constexpr QuatT(T w_, T x_, T y_, T z_) : w(w_), x(x_), y(y_), z(z_) {}
  template <typename U>
  constexpr explicit QuatT(const QuatT<U>& o) : w(T(o.w)), x(T(o.x)), y(T(o.y)), z(T(o.z)) {}
  static QuatT identity() { return {}; }
  Vec3T<T> xyz() const { return {x, y, z}; }
  QuatT conjugate() const { return {w, -x, -y, -z}; }
  // Unit quaternions: the inverse is the conjugate.
  QuatT inverse() const { return conjugate(); }
  QuatT operator-() const { return {-w, -x, -y, -z}; }
  QuatT operator*(const QuatT& b) const {
    return {w * b.w - x * b.x - y * b.y - z * b.z, w * b.x + x * b.w + y * b.z - z * b.y,
            w * b.y - x * b.z + y * b.w + z * b.x, w * b.z + x * b.y - y * b.x + z * b.w};
  }
  // Rotates v: with t = 2 (q_xyz x v), v + w t + q_xyz x t.
  Vec3T<T> rotate(const Vec3T<T>& v) const {
    Vec3T<T> q{x, y, z};
    Vec3T<T> t = cross(q, v) * T(2);
    return v + t * w + cross(q, t);
  }
  Vec3T<T> operator*(const Vec3T<T>& v) const { return rotate(v); }
};
template <typename T> T dot(const QuatT<T>& a, const QuatT<T>& b) { return a.w * b.w + a.x * b.x + a.y * b.y + a.z * b.z; }
template <typename T> QuatT<T> normalize(const QuatT<T>& q) {
  T n = std::sqrt(dot(q, q));
  return n > T(0) ? QuatT<T>{q.w / n, q.x / n, q.y / n, q.z / n} : QuatT<T>{};
}
// The representative with w >= 0 (the reference's `abs`).
template <typename T> QuatT<T> positiveW(const QuatT<T>& q) { return q.w < 0 ? -q : q; }

using Vec3 = Vec3T<double>;
using Vec3f = Vec3T<float>;
using Quat = QuatT<double>;
using Quatf = QuatT<float>;
using Mat3 = Mat3T<double>;
using Mat3f = Mat3T<float>;

constexpr double kPi = 3.14159265358979323846;
inline double degToRad(double d) { return d * (kPi / 180.0); }
inline double radToDeg(double r) { return r * (180.0 / kPi); }

// ---- conversions (math.cpp) -------------------------------------------------------------------
Quat quatFromAxisAngle(const Vec3& axis_unit, double angle);
Quat quatFromMatrix(const Mat3& m);  // m must be a rotation; result normalised
Mat3 matrixFromQuat(const Quat& q);
// Shortest-arc rotation taking unit a onto unit b (w = |a||b| + a.b, xyz = a x b, normalised).
Quat quatBetween(const Vec3& a, const Vec3& b);
// Pure yaw about +Y that takes +Z to the horizontal direction `forward` (y ignored).
Quat yawFromForward(const Vec3& forward);
// Rotation angle (radians, in [0, pi]) between two unit quaternions.
double angleBetween(const Quat& a, const Quat& b);
Quat slerp(const Quat& a, const Quat& b, double t);  // takes the short way

// log(q) = atan2(|v|, w) / |v| * v; the scaled angle-axis is 2 log(q) (rotation vector).
Vec3 quatLog(const Quat& q);
Quat quatExp(const Vec3& v);
Vec3 toRotationVector(const Quat& q);     // 2 log(q)
Quat fromRotationVector(const Vec3& r);   // exp(r / 2)

// 6D: first two columns, row-major (R00, R01, R10, R11, R20, R21).
template <typename T> void rotationTo6D(const QuatT<T>& q, T out[6]) {
  // Columns of R(q) computed directly.
  T w = q.w, x = q.x, y = q.y, z = q.z;
  out[0] = 1 - 2 * (y * y + z * z);  // R00
  out[1] = 2 * (x * y - w * z);      // R01
  out[2] = 2 * (x * y + w * z);      // R10
  out[3] = 1 - 2 * (x * x + z * z);  // R11
  out[4] = 2 * (x * z - w * y);      // R20
  out[5] = 2 * (y * z + w * x);      // R21
}
// Gram-Schmidt as the reference: c0 as given (normalised only when normalize_first is true),
// c2 = normalise(c0 x c1), c1 = normalise(c2 x c0).
Mat3 matrixFrom6D(const double in[6], bool normalize_first = true);

// ---- Euler angles -----------------------------------------------------------------------------
// An order names the axes in the order BVH lists the channels, e.g. "ZXY" for
// "Zrotation Xrotation Yrotation": q = q_Z(a0) * q_X(a1) * q_Y(a2) (intrinsic, the BVH convention;
// the last-listed axis is applied to the vector first).
struct EulerOrder {
  std::array<int, 3> axes{2, 1, 0};  // 0 = X, 1 = Y, 2 = Z; must be a permutation
  static bool parse(const char* text, EulerOrder& out);  // "ZXY", case-insensitive
  std::array<char, 4> name() const;                       // e.g. {'Z','X','Y','\0'}
};
Quat quatFromEuler(const Vec3& angles_rad, const EulerOrder& order);  // angles in listed order
Vec3 eulerFromQuat(const Quat& q, const EulerOrder& order);            // angles in listed order

}  // namespace mocha
