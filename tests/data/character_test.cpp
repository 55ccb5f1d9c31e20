#include "mocha/data/character.h"

#include <gtest/gtest.h>

#include "mocha/core/error.h"
#include "mocha/data/augment.h"
#include "test_util.h"

namespace mocha {
namespace {

std::string errorOf(const std::string& json) {
  try {
    Character::fromJson(json, "c.json");
  } catch (const Error& e) {
    return e.what();
  }
  return "no error";
}

TEST(Character, BuiltinsCoverTheDatasetsAndAProportionChangedOne) {
  const auto& all = builtinCharacters();
  int bn2 = 0, scaled = 0;
  for (const auto& c : all) {
    bn2 += c.dataset == "bandai-namco-2" && !c.hasProportions();
    scaled += c.hasProportions();
  }
  EXPECT_EQ(bn2, 7);
  EXPECT_GE(scaled, 1);
  const Character* ogre = nullptr;
  for (const auto& c : all)
    if (c.name == "ogre") ogre = &c;
  ASSERT_NE(ogre, nullptr);
  EXPECT_DOUBLE_EQ(ogre->joint_scale.at("LowerArm_L"), 2.0);
}

TEST(Character, JsonRoundTripAndSelection) {
  Character c = Character::fromJson(
      R"({"format": "mocha-character", "version": 1, "name": "tall", "clips": {"dataset": "d", "style": "s", "contents": ["walk"]},
          "bone_scale": {"global": 1.2, "joints": {"LeftLeg": 1.5}}})",
      "x");
  Character back = Character::fromJson(c.toJson(), "y");
  EXPECT_EQ(back.name, "tall");
  EXPECT_DOUBLE_EQ(back.global_scale, 1.2);
  EXPECT_DOUBLE_EQ(back.joint_scale.at("LeftLeg"), 1.5);
  ClipInfo clip{"p", "n", "d", "walk", "s", 1, Split::Train};
  EXPECT_TRUE(back.selects(clip));
  clip.content = "run";
  EXPECT_FALSE(back.selects(clip));
  SkeletonMap map = mapSkeleton(findProfile("mocha24"), test::mochaSkeleton(), "t");
  BoneScale s = back.boneScale(map);
  EXPECT_DOUBLE_EQ(s.per_joint[map.skeleton.find("LeftLeg")], 1.5);
  back.joint_scale["Tentacle"] = 2;
  EXPECT_THROW(back.boneScale(map), Error);
}

TEST(Character, BadJsonNamesTheField) {
  EXPECT_NE(errorOf("{").find("c.json: not valid JSON"), std::string::npos);
  EXPECT_NE(errorOf(R"({"format": "x"})").find("'format'"), std::string::npos);
  // Numbers beyond a double (fuzz/character_json_fuzz.cpp found them escaping as another exception).
  EXPECT_NE(errorOf(R"({"format": "mocha-character", "version": 1e400})").find("c.json: not valid JSON"), std::string::npos);
  const std::string base = R"({"format": "mocha-character", "version": 1, "name": "a", "clips": {"dataset": "d", "style": "s"})";
  EXPECT_EQ(errorOf(base + "}"), "no error");
  EXPECT_NE(errorOf(R"({"format": "mocha-character", "version": 2, "name": "a"})").find("'version'"), std::string::npos);
  EXPECT_NE(errorOf(R"({"format": "mocha-character", "version": 1, "name": "a b", "clips": {}})").find("'name'"), std::string::npos);
  EXPECT_NE(errorOf(R"({"format": "mocha-character", "version": 1, "name": "a", "clips": {"style": "s"}})").find("clips.dataset"), std::string::npos);
  EXPECT_NE(errorOf(base + R"(, "bone_scale": {"global": -1}})").find("bone_scale.global"), std::string::npos);
  EXPECT_NE(errorOf(base + R"(, "bone_scale": {"joints": {"Hand": "big"}}})").find("bone_scale.joints.Hand"), std::string::npos);
}

}  // namespace
}  // namespace mocha
