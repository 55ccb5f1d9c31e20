#include "mocha/core/profile.h"

#include <gtest/gtest.h>

#include "mocha/core/error.h"
#include "test_util.h"

namespace mocha {
namespace {

TEST(Profile, BuiltinsLoad) {
  const auto& all = builtinProfiles();
  ASSERT_EQ(all.size(), 3u);
  for (const char* n : {"bandai", "cmu31", "mocha24"}) EXPECT_EQ(findProfile(n).name, n);
  EXPECT_EQ(findProfile("mocha24").namedJoints().size(), 24u);
  EXPECT_EQ(findProfile("bandai").namedJoints().size(), 21u);
}

TEST(Profile, MochaSkeletonMapsInReferenceOrder) {
  Skeleton sk = test::mochaSkeleton();
  SkeletonMap map;
  int found = detectProfile(sk, &map);
  ASSERT_GE(found, 0);
  EXPECT_EQ(map.profile.name, "mocha24");
  ASSERT_EQ(map.joints(), 24);
  // Reference spec section 2: BVH index equals network index, parents as listed.
  const std::vector<int> parents = {-1, 0, 1, 2, 3, 0, 5, 6, 7, 8, 9, 10, 11, 8, 13, 14, 8, 16, 17, 18, 0, 20, 21, 22};
  EXPECT_EQ(map.skeleton.parents, parents);
  // Parts in the reference's order: Spine, LeftLeg, LeftArm, Neck, RightArm, RightLeg.
  const std::vector<int> part = {0, 1, 1, 1, 1, 0, 0, 0, 0, 2, 2, 2, 2, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5};
  EXPECT_EQ(map.part_of, part);
  EXPECT_EQ(map.mirror_of[1], 20);
  EXPECT_EQ(map.mirror_of[12], 19);
  EXPECT_EQ(map.mirror_of[5], 5);
  EXPECT_EQ(map.left_toe, 4);
  EXPECT_EQ(map.chest, 7);
}

TEST(Profile, MissingAndUnmappedJointsAreListed) {
  Skeleton sk = test::mochaSkeleton();
  sk.names[15] = "Skull";                  // Head renamed: missing
  sk.addJoint("Tail", 0, {0, 0, -0.1});   // extra joint: unmapped
  try {
    mapSkeleton(findProfile("mocha24"), sk, "odd.bvh");
    FAIL();
  } catch (const Error& e) {
    std::string m = e.what();
    EXPECT_NE(m.find("odd.bvh"), std::string::npos);
    EXPECT_NE(m.find("missing joints: Head"), std::string::npos) << m;
    EXPECT_NE(m.find("Skull"), std::string::npos) << m;
    EXPECT_NE(m.find("Tail"), std::string::npos) << m;
  }
}

TEST(Profile, IgnoredJointsAreFoldedExactly) {
  // Insert an animated joint between Hips and LeftUpLeg, ignore it, and check global positions.
  Skeleton sk = test::mochaSkeleton();
  Skeleton with;
  for (int j = 0; j < sk.size(); ++j) {
    if (j == 1) with.addJoint("LHipJoint", 0, {0.02, 0, 0});
    int p = sk.parents[j];
    int np = j == 1 ? 1 : (p < 0 ? -1 : (p >= 1 ? p + 1 : p));
    with.addJoint(sk.names[j], np, j == 1 ? Vec3{0.07, -0.05, 0} : sk.offsets[j]);
  }
  Motion m = test::syntheticMotion(with, 20, 30);
  SkeletonProfile prof = findProfile("mocha24");
  prof.ignore = {"L*Joint"};
  SkeletonMap map = mapSkeleton(prof, with, "x");
  ASSERT_EQ(map.joints(), 24);
  Motion net = extractMotion(m, map);
  std::vector<Vec3> g1, g2;
  std::vector<Quat> r1, r2;
  for (int f = 0; f < m.frames; f += 7) {
    forwardKinematics(m, f, g1, r1);
    forwardKinematics(net, f, g2, r2);
    for (int k = 0; k < 24; ++k) {
      EXPECT_LT(length(g1[map.source_index[k]] - g2[k]), 1e-9);
      EXPECT_LT(angleBetween(r1[map.source_index[k]], r2[k]), 1e-9);
    }
  }
  EXPECT_NEAR(map.skeleton.offsets[1].x, 0.09, 1e-12);  // folded offset
}

TEST(Profile, BadJsonNamesTheField) {
  auto err = [](const std::string& text) {
    try {
      SkeletonProfile::fromJson(text, "p.json");
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(err("{").find("not valid JSON"), std::string::npos);
  EXPECT_NE(err("[]").find("JSON object"), std::string::npos);
  // A number too large for a double is nlohmann's out_of_range, not a parse_error (found by
  // fuzz/profile_json_fuzz.cpp): refused like any invalid JSON.
  EXPECT_NE(err(R"({"format": "mocha-skeleton-profile", "version": 7E7777})").find("p.json: not valid JSON"), std::string::npos);
  std::string good = findProfile("mocha24").toJson();
  EXPECT_EQ(SkeletonProfile::fromJson(good, "rt").namedJoints().size(), 24u);
  auto edit = [&](const std::string& a, const std::string& b) {
    std::string s = good;
    size_t p = s.find(a);
    EXPECT_NE(p, std::string::npos) << a;
    return s.replace(p, a.size(), b);
  };
  EXPECT_NE(err(edit("\"version\": 1", "\"version\": 7")).find("version 7 is not supported"), std::string::npos);
  EXPECT_NE(err(edit("\"left_leg\"", "\"left_wing\"")).find("unknown part 'left_wing'"), std::string::npos);
  EXPECT_NE(err(edit("\"chest\": \"Spine2\"", "\"chest\": \"Nope\"")).find("'chest' names joint 'Nope'"), std::string::npos);
  EXPECT_NE(err(edit("\"chest\"", "\"belly\"")).find("missing field 'chest'"), std::string::npos);
}

TEST(Profile, GlobMatch) {
  EXPECT_TRUE(globMatch("*Finger*", "LeftFingerBase"));
  EXPECT_TRUE(globMatch("joint_Root", "joint_Root"));
  EXPECT_FALSE(globMatch("joint_Root", "joint_Root2"));
  EXPECT_TRUE(globMatch("L*", "LThumb"));
  EXPECT_FALSE(globMatch("*Thumb", "ThumbTip"));
}

}  // namespace
}  // namespace mocha
