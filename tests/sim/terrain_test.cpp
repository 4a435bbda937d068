#include "terrafe/sim/terrain.h"
#include "test_support.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "terrafe/core/error.h"

namespace terrafe::sim {
namespace {

void ExpectCurveNear(const FrictionCurve& a, const FrictionCurve& b, double tol = 1e-12) {
  EXPECT_NEAR(a.extremum_slip, b.extremum_slip, tol);
  EXPECT_NEAR(a.extremum_value, b.extremum_value, tol);
  EXPECT_NEAR(a.asymptote_slip, b.asymptote_slip, tol);
  EXPECT_NEAR(a.asymptote_value, b.asymptote_value, tol);
  EXPECT_NEAR(a.stiffness, b.stiffness, tol);
}

TEST(Terrain, PavementIsUnityDefaults) {
  const TerrainParams p = Pavement();
  EXPECT_EQ(p.forward, (FrictionCurve{0.4, 1.0, 0.8, 0.5, 1.0}));
  EXPECT_EQ(p.sideways, (FrictionCurve{0.2, 1.0, 0.5, 0.75, 1.0}));
}

TEST(Terrain, IceIsMuchSlipperierThanPavement) {
  const TerrainParams ice = Ice();
  std::string error;
  EXPECT_TRUE(ice.IsValid(&error)) << error;
  for (double s = 0.01; s < 2.0; s += 0.01) {
    EXPECT_LT(ice.forward.Evaluate(s), 0.2 * Pavement().forward.Evaluate(s));
    EXPECT_LT(ice.sideways.Evaluate(s), 0.2 * Pavement().sideways.Evaluate(s));
  }
}

TEST(Terrain, BlendEndpointsAndLinearInBetween) {
  const TerrainParams p = Pavement();
  const TerrainParams i = Ice();
  EXPECT_EQ(Blend(p, i, 0.0), p);
  EXPECT_EQ(Blend(p, i, 1.0), i);
  const TerrainParams quarter = Blend(p, i, 0.25);
  const TerrainParams half = Blend(p, i, 0.5);
  const TerrainParams three_quarters = Blend(p, i, 0.75);
  // Parameters move linearly: the midpoint of 1/4 and 3/4 is 1/2.
  ExpectCurveNear(Blend(quarter, three_quarters, 0.5).forward, half.forward);
  ExpectCurveNear(Blend(quarter, three_quarters, 0.5).sideways, half.sideways);
  EXPECT_NEAR(half.forward.extremum_value, 0.5 * (p.forward.extremum_value + i.forward.extremum_value), 1e-15);
  EXPECT_NEAR(quarter.sideways.asymptote_slip, 0.75 * p.sideways.asymptote_slip + 0.25 * i.sideways.asymptote_slip,
              1e-15);
}

TEST(Terrain, PaperScenesHaveThePapersIciness) {
  const std::vector<std::pair<std::string, double>> expected{{"scene0", 0.0},   {"scene6", 0.25}, {"scene7", 0.5},
                                                             {"scene2", 0.75},  {"scene5", 0.812},
                                                             {"scene3", 0.875}, {"scene4", 0.939}, {"scene1", 1.0}};
  EXPECT_EQ(PaperSceneNames().size(), 8u);
  for (const auto& [name, theta] : expected) {
    EXPECT_DOUBLE_EQ(SceneIciness(name), theta) << name;
    EXPECT_EQ(SceneTerrain(name), Blend(Pavement(), Ice(), theta)) << name;
  }
  EXPECT_EQ(SceneTerrain("scene0"), Pavement());
  EXPECT_EQ(SceneTerrain("scene1"), Ice());
}

TEST(Terrain, AcceptsUnderscoreAliases) {
  EXPECT_EQ(CanonicalSceneName("scene_1"), "scene1");
  EXPECT_EQ(SceneTerrain("scene_1"), SceneTerrain("scene1"));
  EXPECT_DOUBLE_EQ(SceneIciness("scene_5"), 0.812);
  EXPECT_TRUE(TerrainLibrary::BuiltIn().Contains("scene_0"));
}

TEST(Terrain, UnknownSceneListsKnownOnes) {
  try {
    SceneTerrain("scene9");
    FAIL() << "expected an error";
  } catch (const Error& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find("scene9"), std::string::npos) << message;
    EXPECT_NE(message.find("scene0, scene1, scene2"), std::string::npos) << message;
  }
  try {
    TerrainLibrary::BuiltIn().Get("mud");
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("known: scene0"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("ice"), std::string::npos) << e.what();
  }
}

class TerrainFile : public ::testing::Test {
 protected:
  std::filesystem::path Write(const std::string& content) {
    const auto dir = terrafe::testing::TempRoot() /
                     ("terrafe_sim_terrain_" + std::to_string(::testing::UnitTest::GetInstance()->random_seed()) +
                      "_" + ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::create_directories(dir);
    const auto path = dir / "terrains.json";
    std::ofstream(path) << content;
    dirs_.push_back(dir);
    return path;
  }
  void TearDown() override {
    for (const auto& dir : dirs_) std::filesystem::remove_all(dir);
  }
  std::vector<std::filesystem::path> dirs_;
};

TEST_F(TerrainFile, LoadsUserTerrains) {
  const auto path = Write(R"({
    "mud": {"forward":  {"extremum_slip": 0.5, "extremum_value": 0.6, "asymptote_slip": 1.0,
                         "asymptote_value": 0.4, "stiffness": 1.0},
            "sideways": {"extremum_slip": 0.3, "extremum_value": 0.5, "asymptote_slip": 0.6,
                         "asymptote_value": 0.45, "stiffness": 0.9}},
    "slush": {"iciness": 0.6}
  })");
  const TerrainLibrary library = LoadTerrainLibrary(path);
  EXPECT_TRUE(library.Contains("scene3"));  // built-ins stay
  EXPECT_EQ(library.Get("mud").forward, (FrictionCurve{0.5, 0.6, 1.0, 0.4, 1.0}));
  EXPECT_EQ(library.Get("mud").sideways, (FrictionCurve{0.3, 0.5, 0.6, 0.45, 0.9}));
  EXPECT_EQ(library.Get("slush"), Blend(Pavement(), Ice(), 0.6));
}

TEST_F(TerrainFile, RejectsBadFilesNamingTheFile) {
  const std::vector<std::pair<std::string, std::string>> cases{
      {"{ not json", "invalid JSON"},
      {R"({"mud": {"iciness": 1e999}})", "invalid JSON"},  // found by fuzz_terrain: a number out of range
      {R"({"mud": {"forward": {"extremum_slip": 0.5}, "sideways": {}}})", "mud.forward.extremum_value"},
      {R"({"mud": {"forward": {"extremum_slip": 0.5, "extremum_value": 1, "asymptote_slip": 0.2,
          "asymptote_value": 0.5, "stiffness": 1}, "sideways": {"extremum_slip": 0.2, "extremum_value": 1,
          "asymptote_slip": 0.5, "asymptote_value": 0.75, "stiffness": 1}}})",
       "asymptote_slip"},
      {R"({"mud": {"iciness": 2}})", "mud.iciness"},
      {R"({"mud": {"grip": 1}})", "mud.grip"},
      {R"([1, 2])", "must be a JSON object"},
  };
  for (const auto& [content, needle] : cases) {
    const auto path = Write(content);
    try {
      LoadTerrainLibrary(path);
      ADD_FAILURE() << "accepted: " << content;
    } catch (const InputError& e) {
      EXPECT_EQ(e.file(), path.string());
      EXPECT_NE(std::string(e.what()).find(path.string()), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  }
  EXPECT_THROW(LoadTerrainLibrary("/nonexistent/terrains.json"), IoError);
}

}  // namespace
}  // namespace terrafe::sim
