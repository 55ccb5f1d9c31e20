#include "mocha/nn/graph.h"

#include <gtest/gtest.h>

#include <numeric>

#include "test_util.h"

namespace mocha::nn {
namespace {

SkeletonMap mocha24() { return mapSkeleton(findProfile("mocha24"), test::mochaSkeleton(), "test"); }

TEST(Graph, JointGraphDegreesMatchTheReference) {
  GraphSlices g = jointGraph(mocha24());
  ASSERT_EQ(g.slices, 3);
  ASSERT_EQ(g.nodes, 24);
  // Reference spec 5.1: deg2 per joint; column w of every slice sums to 1 over its 2-hop set.
  const int deg2[24] = {7, 6, 5, 4, 3, 6, 5, 7, 9, 7, 5, 4, 3, 7, 4, 3, 7, 5, 4, 3, 6, 5, 4, 3};
  for (int w = 0; w < 24; ++w) {
    double col = 0;
    int nonzero = 0;
    for (int k = 0; k < 3; ++k)
      for (int v = 0; v < 24; ++v) {
        col += g.at(k, v, w);
        nonzero += g.at(k, v, w) > 0;
      }
    EXPECT_NEAR(col, 1.0, 1e-6);
    EXPECT_EQ(nonzero, deg2[w]) << w;
    EXPECT_NEAR(g.at(0, w, w), 1.0 / deg2[w], 1e-7);
  }
  EXPECT_GT(g.at(1, 1, 0), 0);   // LeftUpLeg-Hips: one hop
  EXPECT_GT(g.at(2, 2, 0), 0);   // LeftLeg-Hips: two hops
  EXPECT_EQ(g.at(1, 2, 0), 0);
}

TEST(Graph, BodyGraphIsAStarAroundTheSpine) {
  SkeletonMap map = mocha24();
  EXPECT_EQ(bodyPartParents(map), (std::vector<int>{-1, 0, 0, 0, 0, 0}));
  GraphSlices b = bodyGraph(map);
  ASSERT_EQ(b.slices, 2);
  EXPECT_NEAR(b.at(0, 0, 0), 1.0 / 6, 1e-7);
  EXPECT_NEAR(b.at(0, 3, 3), 0.5, 1e-7);
  EXPECT_NEAR(b.at(1, 0, 3), 0.5, 1e-7);
  EXPECT_EQ(b.at(1, 2, 3), 0.f);
}

TEST(Graph, PoolingAveragesAndUnpoolingCopies) {
  SkeletonMap map = mocha24();
  auto P = poolMatrix(map);
  auto U = unpoolMatrix(map);
  for (int p = 0; p < 6; ++p) {
    double col = 0;
    for (int j = 0; j < 24; ++j) col += P[j * 6 + p];
    EXPECT_NEAR(col, 1.0, 1e-6);
  }
  for (int j = 0; j < 24; ++j) {
    double s = 0;
    for (int p = 0; p < 6; ++p) s += U[p * 24 + j];
    EXPECT_EQ(s, 1.0);
  }
  EXPECT_NEAR(P[0 * 6 + 0], 0.2, 1e-7);  // Hips is one of the 5 spine joints
}

TEST(Graph, BandaiProfileBuildsToo) {
  // The Bandai part order differs (spine, neck, arms, legs): still a star around part 0.
  Skeleton sk;
  const char* names[] = {"Hips", "Spine", "Chest", "Neck", "Head", "Shoulder_L", "UpperArm_L", "LowerArm_L", "Hand_L",
                         "Shoulder_R", "UpperArm_R", "LowerArm_R", "Hand_R", "UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L",
                         "UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R"};
  const int parents[] = {-1, 0, 1, 2, 3, 2, 5, 6, 7, 2, 9, 10, 11, 0, 13, 14, 15, 0, 17, 18, 19};
  for (int j = 0; j < 21; ++j) sk.addJoint(names[j], parents[j], {0.1, 0, 0});
  SkeletonMap map = mapSkeleton(findProfile("bandai"), sk, "bandai");
  EXPECT_EQ(bodyPartParents(map), (std::vector<int>{-1, 0, 0, 0, 0, 0}));
  EXPECT_EQ(jointGraph(map).nodes, 21);
}

}  // namespace
}  // namespace mocha::nn
