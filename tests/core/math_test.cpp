#include "mocha/core/math.h"

#include <gtest/gtest.h>

#include <random>

#include "test_util.h"

namespace mocha {
namespace {

void expectSameRotation(const Quat& a, const Quat& b, double tol) { EXPECT_LT(angleBetween(a, b), tol); }

TEST(Math, QuatRotateMatchesMatrix) {
  std::mt19937 rng(3);
  for (int i = 0; i < 100; ++i) {
    Quat q = test::randomQuat(rng);
    Vec3 v{0.3, -1.2, 2.0};
    Vec3 a = q.rotate(v), b = matrixFromQuat(q) * v;
    EXPECT_NEAR(a.x, b.x, 1e-12);
    EXPECT_NEAR(a.y, b.y, 1e-12);
    EXPECT_NEAR(a.z, b.z, 1e-12);
  }
}

TEST(Math, HamiltonProductComposesRotations) {
  std::mt19937 rng(4);
  Quat a = test::randomQuat(rng), b = test::randomQuat(rng);
  Vec3 v{1, 2, 3};
  Vec3 lhs = (a * b).rotate(v), rhs = a.rotate(b.rotate(v));
  EXPECT_NEAR(lhs.x, rhs.x, 1e-12);
  EXPECT_NEAR(lhs.y, rhs.y, 1e-12);
  EXPECT_NEAR(lhs.z, rhs.z, 1e-12);
  // 90 degrees about +Y takes +Z to +X.
  Vec3 r = quatFromAxisAngle({0, 1, 0}, kPi / 2).rotate(Vec3{0, 0, 1});
  EXPECT_NEAR(r.x, 1, 1e-12);
  EXPECT_NEAR(r.z, 0, 1e-12);
}

TEST(Math, MatrixQuatSixDRoundTrip) {
  std::mt19937 rng(5);
  for (int i = 0; i < 500; ++i) {
    Quat q = test::randomQuat(rng);
    expectSameRotation(quatFromMatrix(matrixFromQuat(q)), q, 1e-9);
    double six[6];
    rotationTo6D(q, six);
    Mat3 m = matrixFrom6D(six);
    expectSameRotation(quatFromMatrix(m), q, 1e-9);
    // Layout: first two columns, row-major.
    Mat3 r = matrixFromQuat(q);
    EXPECT_NEAR(six[0], r.m[0][0], 1e-12);
    EXPECT_NEAR(six[1], r.m[0][1], 1e-12);
    EXPECT_NEAR(six[4], r.m[2][0], 1e-12);
    EXPECT_NEAR(six[5], r.m[2][1], 1e-12);
  }
}

TEST(Math, EulerRoundTripEveryOrder) {
  std::mt19937 rng(6);
  std::uniform_real_distribution<double> U(-kPi, kPi);
  for (const char* name : {"XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"}) {
    EulerOrder o;
    ASSERT_TRUE(EulerOrder::parse(name, o));
    EXPECT_STREQ(o.name().data(), name);
    for (int i = 0; i < 300; ++i) {
      Vec3 e{U(rng), U(rng) * 0.5, U(rng)};
      Quat q = quatFromEuler(e, o);
      Vec3 back = eulerFromQuat(q, o);
      expectSameRotation(quatFromEuler(back, o), q, 1e-9);
    }
    // Gimbal lock: middle angle at +-90 degrees.
    for (double mid : {kPi / 2, -kPi / 2}) {
      Quat q = quatFromEuler({0.3, mid, -0.7}, o);
      expectSameRotation(quatFromEuler(eulerFromQuat(q, o), o), q, 1e-7);
    }
  }
}

TEST(Math, EulerOrderMatchesChannelConvention) {
  // "Zrotation Xrotation Yrotation" = q_Z * q_X * q_Y.
  EulerOrder o;
  ASSERT_TRUE(EulerOrder::parse("zxy", o));
  Vec3 e{0.2, -0.4, 0.9};
  Quat expect = quatFromAxisAngle({0, 0, 1}, 0.2) * quatFromAxisAngle({1, 0, 0}, -0.4) * quatFromAxisAngle({0, 1, 0}, 0.9);
  expectSameRotation(quatFromEuler(e, o), expect, 1e-12);
  EXPECT_FALSE(EulerOrder::parse("XXY", o));
  EXPECT_FALSE(EulerOrder::parse("XY", o));
  EXPECT_FALSE(EulerOrder::parse("XYZW", o));
}

TEST(Math, LogExpAndRotationVector) {
  std::mt19937 rng(7);
  for (int i = 0; i < 200; ++i) {
    Quat q = positiveW(test::randomQuat(rng));
    expectSameRotation(quatExp(quatLog(q)), q, 1e-9);
    expectSameRotation(fromRotationVector(toRotationVector(q)), q, 1e-9);
  }
  Vec3 r = toRotationVector(quatFromAxisAngle({0, 1, 0}, 0.5));
  EXPECT_NEAR(r.y, 0.5, 1e-12);
  // Small-angle branch.
  Vec3 tiny{1e-7, 0, 0};
  EXPECT_NEAR(quatExp(tiny).x, 1e-7, 1e-12);
}

TEST(Math, SlerpEndpointsAndMidpoint) {
  Quat a{}, b = quatFromAxisAngle({0, 0, 1}, 1.0);
  expectSameRotation(slerp(a, b, 0), a, 1e-12);
  expectSameRotation(slerp(a, b, 1), b, 1e-12);
  expectSameRotation(slerp(a, b, 0.5), quatFromAxisAngle({0, 0, 1}, 0.5), 1e-12);
  // Takes the short way even when b is given with the other sign.
  expectSameRotation(slerp(a, -b, 0.5), quatFromAxisAngle({0, 0, 1}, 0.5), 1e-12);
}

TEST(Math, YawFromForwardAndBetween) {
  Quat y = yawFromForward({1, 0, 0});
  Vec3 f = y.rotate(Vec3{0, 0, 1});
  EXPECT_NEAR(f.x, 1, 1e-12);
  Quat b = quatBetween({0, 0, 1}, {0, 0, -1});
  Vec3 g = b.rotate(Vec3{0, 0, 1});
  EXPECT_NEAR(g.z, -1, 1e-12);
}

}  // namespace
}  // namespace mocha
