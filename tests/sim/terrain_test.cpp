#include "terrafe/sim/terrain.h"
#include "test_support.h"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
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

// Terrain names name run folders: only identifiers are accepted.
TEST_F(TerrainFile, NamesMustBeIdentifiers) {
  for (const std::string& bad :
       std::vector<std::string>{"/../../../escaped", "..", ".hidden", "a/b", "-flag", "with space", "tab\there",
                                "new\nline", "", std::string(65, 'a'), "caf\xc3\xa9", "a\\b"}) {
    const auto path = Write(nlohmann::json{{bad, {{"iciness", 0.5}}}}.dump());
    try {
      LoadTerrainLibrary(path);
      ADD_FAILURE() << "accepted the name '" << bad << "'";
    } catch (const InputError& e) {
      EXPECT_EQ(e.file(), path.string());
      EXPECT_NE(e.reason().find("not a terrain name"), std::string::npos) << e.what();
      EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos) << "shown unescaped: " << e.what();
    }
    EXPECT_THROW(TerrainLibrary().Add(bad, Pavement()), OptionsError) << bad;
  }
  for (const std::string& good : std::vector<std::string>{"gravel", "wet_grass", "mud-2", "v1.5", "_x", "scene_3",
                                                          "9lives", std::string(64, 'a')}) {
    EXPECT_EQ(TerrainNameProblem(good), "") << good;
    const auto path = Write(nlohmann::json{{good, {{"iciness", 0.5}}}}.dump());
    EXPECT_TRUE(LoadTerrainLibrary(path).Contains(good)) << good;
  }
}

// The off-line user terrain of issue 13 (configs/terrains/wide_slip.json): mid-range grip
// on wider slip curves, off the pavement–ice line that the 8 scenes lie on.
struct CurveShape {
  double peak = 0.0;          // largest coefficient over slip
  double slip_at_peak = 0.0;  // where it is reached
};

CurveShape ShapeOf(const FrictionCurve& curve) {
  CurveShape shape;
  for (int i = 1; i <= 3000; ++i) {  // slip 0.001 .. 3 (κ ≤ 2, slip angle ≤ π/2)
    const double s = 1e-3 * i;
    const double value = curve.Evaluate(s);
    if (value > shape.peak) shape = {value, s};
  }
  return shape;
}

// Largest |a(s) − b(s)| over slip 0 .. 1.5.
double SupDistance(const FrictionCurve& a, const FrictionCurve& b) {
  double d = 0.0;
  for (int i = 0; i <= 1500; ++i) d = std::max(d, std::abs(a.Evaluate(1e-3 * i) - b.Evaluate(1e-3 * i)));
  return d;
}

TEST(Terrain, OffLineTerrainFileLiesOutsideTheScenesFamily) {
  const TerrainLibrary library =
      LoadTerrainLibrary(std::filesystem::path(TERRAFE_SOURCE_DIR) / "configs" / "terrains" / "wide_slip.json");
  ASSERT_TRUE(library.Contains("wide_slip"));
  EXPECT_EQ(library.size(), TerrainLibrary::BuiltIn().size() + 1);
  const TerrainParams wide = library.Get("wide_slip");
  const CurveShape wide_forward = ShapeOf(wide.forward);
  const CurveShape wide_sideways = ShapeOf(wide.sideways);
  // The file's values: peak at the extremum knot.
  EXPECT_NEAR(wide_forward.peak, 0.5, 1e-9);
  EXPECT_NEAR(wide_forward.slip_at_peak, 0.8, 1e-9);
  EXPECT_NEAR(wide_sideways.peak, 0.45, 1e-9);
  EXPECT_NEAR(wide_sideways.slip_at_peak, 0.6, 1e-9);

  for (const auto& name : PaperSceneNames()) {
    SCOPED_TRACE(name);
    const TerrainParams scene = SceneTerrain(name);
    const CurveShape forward = ShapeOf(scene.forward);
    const CurveShape sideways = ShapeOf(scene.sideways);
    // Wider: the grip peaks at 1.6× (forward) and 2× (sideways) the slip of every scene.
    EXPECT_GE(wide_forward.slip_at_peak, 1.6 * forward.slip_at_peak - 1e-9);
    EXPECT_GE(wide_sideways.slip_at_peak, 2.0 * sideways.slip_at_peak - 1e-9);
    // Softer: the initial slope (3·peak/slip at peak) is below that of every scene of at
    // least as much grip.
    if (forward.peak >= wide_forward.peak) {
      EXPECT_LT(wide_forward.peak / wide_forward.slip_at_peak, 0.6 * forward.peak / forward.slip_at_peak);
    }
    if (sideways.peak >= wide_sideways.peak) {
      EXPECT_LT(wide_sideways.peak / wide_sideways.slip_at_peak, 0.5 * sideways.peak / sideways.slip_at_peak);
    }
  }
  // Mid-range grip: between scene2 (θ = .75) and scene7 (θ = .5), both curves.
  EXPECT_GT(wide_forward.peak, ShapeOf(SceneTerrain("scene2").forward).peak);
  EXPECT_LT(wide_forward.peak, ShapeOf(SceneTerrain("scene7").forward).peak);
  EXPECT_GT(wide_sideways.peak, ShapeOf(SceneTerrain("scene2").sideways).peak);
  EXPECT_LT(wide_sideways.peak, ShapeOf(SceneTerrain("scene7").sideways).peak);
  // Off the whole pavement–ice line, not only off its 8 points: no blend θ ∈ [0, 1] comes
  // within 0.1 of either curve (the grip coefficient, sup over slip 0 .. 1.5; the closest are
  // 0.20 forward, 0.14 sideways).
  double closest_forward = 1e9, closest_sideways = 1e9;
  for (int i = 0; i <= 1000; ++i) {
    const TerrainParams blend = Blend(Pavement(), Ice(), 1e-3 * i);
    closest_forward = std::min(closest_forward, SupDistance(wide.forward, blend.forward));
    closest_sideways = std::min(closest_sideways, SupDistance(wide.sideways, blend.sideways));
  }
  EXPECT_GT(closest_forward, 0.1);
  EXPECT_GT(closest_sideways, 0.1);
}

// A file of more terrains than any robot has would take minutes to add one by one.
TEST_F(TerrainFile, RefusesFilesOfMoreThanAThousandTerrains) {
  std::string content = "{";
  for (int i = 0; i < 1001; ++i) content += (i ? "," : "") + std::string("\"t") + std::to_string(i) + "\": {\"iciness\": 0.5}";
  const auto path = Write(content + "}");
  try {
    LoadTerrainLibrary(path);
    FAIL() << "accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), path.string());
    EXPECT_NE(std::string(e.what()).find("defines 1001 terrains; a terrain file holds at most 1000"), std::string::npos)
        << e.what();
  }
}

}  // namespace
}  // namespace terrafe::sim
