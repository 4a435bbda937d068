#include "terrafe/sim/world.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "terrafe/core/error.h"
#include "terrafe/core/rng.h"

namespace terrafe::sim {
namespace {

TEST(TerrainMap, DefaultEverywhereWithoutRegions) {
  const TerrainMap map = TerrainMap::Uniform("scene_1");
  EXPECT_TRUE(map.is_uniform());
  EXPECT_EQ(map.NameAt(1e3, -1e3), "scene1");
  EXPECT_EQ(map.ParamsAt(0, 0), Ice());
  EXPECT_THROW(TerrainMap::Uniform("lava"), Error);
}

TEST(TerrainMap, RegionsWithLastAddedWinning) {
  TerrainMap map("scene0", Pavement());
  const int ice = map.AddTerrain("scene1", Ice());
  const int mid = map.AddTerrain("scene7", SceneTerrain("scene7"));
  EXPECT_EQ(map.AddTerrain("scene1", Ice()), ice);  // same name, same index
  map.AddHalfPlane(1.0, 0.0, 20.0, ice);            // x >= 20 is ice
  map.AddRectangle(-5, -5, 5, 5, mid);
  map.AddCircle(25, 0, 2, 0);                       // a pavement island in the ice
  EXPECT_EQ(map.num_terrains(), 3);
  EXPECT_EQ(map.TerrainIndexAt(0, 0), mid);
  EXPECT_EQ(map.TerrainIndexAt(5, 5), mid);  // boundary inclusive
  EXPECT_EQ(map.TerrainIndexAt(5.01, 0), 0);
  EXPECT_EQ(map.TerrainIndexAt(19.99, 100), 0);
  EXPECT_EQ(map.TerrainIndexAt(20, 100), ice);
  EXPECT_EQ(map.TerrainIndexAt(25, 1.9), 0);
  EXPECT_EQ(map.TerrainIndexAt(25, 2.1), ice);
  EXPECT_EQ(map.NameAt(30, 0), "scene1");
  EXPECT_EQ(map.FindTerrain("scene7"), mid);
  EXPECT_EQ(map.FindTerrain("nope"), -1);
  EXPECT_THROW(map.AddCircle(0, 0, 1, 7), Error);
  EXPECT_THROW(map.AddRectangle(1, 0, 0, 1, ice), Error);
}

TEST(Footprint, AxisAlignedAgainstCircle) {
  const Pose2 pose{0, 0, 0};
  // 1.5 × 1.4 m: half extents 0.75 (x) and 0.7 (y).
  EXPECT_TRUE(FootprintIntersectsCircle(pose, 1.5, 1.4, 0, 0, 0.1));        // inside
  EXPECT_TRUE(FootprintIntersectsCircle(pose, 1.5, 1.4, 1.0, 0, 0.25));     // touching the front: inclusive
  EXPECT_FALSE(FootprintIntersectsCircle(pose, 1.5, 1.4, 1.0, 0, 0.24));
  EXPECT_TRUE(FootprintIntersectsCircle(pose, 1.5, 1.4, 0, -0.9, 0.2 + 1e-12));  // touching the right side
  EXPECT_FALSE(FootprintIntersectsCircle(pose, 1.5, 1.4, 0, -0.9, 0.2 - 1e-9));
  // Near a corner the distance is Euclidean, not per axis.
  EXPECT_FALSE(FootprintIntersectsCircle(pose, 1.5, 1.4, 0.75 + 0.2, 0.7 + 0.2, 0.25));
  EXPECT_TRUE(FootprintIntersectsCircle(pose, 1.5, 1.4, 0.75 + 0.2, 0.7 + 0.2, 0.29));
  // Margin grows the rectangle.
  EXPECT_TRUE(FootprintIntersectsCircle(pose, 1.5, 1.4, 1.0, 0, 0.2, 0.05));
}

TEST(Footprint, RotatedAgainstCircle) {
  // A tree 1.0 m away at 45°: it overlaps the axis-aligned footprint near its front-left
  // corner, but once the footprint turns to face it, it lies 0.25 m beyond the front.
  const double d = 1.0;
  const double cx = d * std::cos(std::numbers::pi / 4), cy = d * std::sin(std::numbers::pi / 4);
  // Unrotated: (0.707, 0.707) is 0.007 m outside the left side, within the radius.
  EXPECT_TRUE(FootprintIntersectsCircle({0, 0, 0}, 1.5, 1.4, cx, cy, 0.05));
  // Rotated by 45°: the tree lies on the heading axis, 1.0 m ahead, 0.25 m beyond the front.
  EXPECT_FALSE(FootprintIntersectsCircle({0, 0, std::numbers::pi / 4}, 1.5, 1.4, cx, cy, 0.2));
  EXPECT_TRUE(FootprintIntersectsCircle({0, 0, std::numbers::pi / 4}, 1.5, 1.4, cx, cy, 0.25));
  // Rotated by 90° the long axis is along y: 0.75 half-length reaches y, 0.7 half-width x.
  EXPECT_TRUE(FootprintIntersectsCircle({0, 0, std::numbers::pi / 2}, 1.5, 1.4, 0.0, 0.9, 0.16));
  EXPECT_FALSE(FootprintIntersectsCircle({0, 0, std::numbers::pi / 2}, 1.5, 1.4, 0.0, 0.9, 0.14));
  // Translation is respected.
  EXPECT_TRUE(FootprintIntersectsCircle({10, -3, std::numbers::pi / 2}, 1.5, 1.4, 10.0, -3.0 + 0.9, 0.16));
}

TEST(World, GridQueryMatchesBruteForce) {
  Rng rng(5);
  std::vector<Tree> trees;
  for (int i = 0; i < 300; ++i) trees.push_back({rng.Uniform(-40, 40), rng.Uniform(-20, 20), rng.Uniform(0.1, 0.6)});
  const World world(TerrainMap("scene0", Pavement()), trees);
  for (int k = 0; k < 5000; ++k) {
    const Pose2 pose{rng.Uniform(-45, 45), rng.Uniform(-25, 25), rng.Uniform(-4, 4)};
    int expected = -1;
    for (int i = 0; i < static_cast<int>(trees.size()) && expected < 0; ++i) {
      if (FootprintIntersectsCircle(pose, 1.52, 1.38, trees[i].x, trees[i].y, trees[i].radius, 0.05)) expected = i;
    }
    ASSERT_EQ(world.FindCollision(pose, 1.52, 1.38, 0.05), expected) << pose.x << " " << pose.y << " " << pose.psi;
  }
  EXPECT_EQ(World(TerrainMap("scene0", Pavement())).FindCollision({0, 0, 0}, 1.5, 1.4), -1);
  EXPECT_THROW(World(TerrainMap("scene0", Pavement()), {Tree{0, 0, -1}}), Error);
}

TEST(World, ForestRespectsGapsAndClearance) {
  ForestOptions options;
  options.seed = 11;
  const World world = MakeForestWorld(options, TerrainMap::Uniform("scene1"));
  ASSERT_GT(world.trees().size(), 30u);
  ASSERT_EQ(world.waypoints().size(), 1u);
  for (std::size_t i = 0; i < world.trees().size(); ++i) {
    const Tree& a = world.trees()[i];
    EXPECT_GE(std::hypot(a.x - options.start.x, a.y - options.start.y), a.radius + options.clearance_m);
    EXPECT_GE(std::hypot(a.x - options.goal.x, a.y - options.goal.y), a.radius + options.clearance_m);
    for (std::size_t j = 0; j < i; ++j) {
      const Tree& b = world.trees()[j];
      EXPECT_GE(std::hypot(a.x - b.x, a.y - b.y), a.radius + b.radius + options.min_gap_m);
    }
  }
  const World again = MakeForestWorld(options, TerrainMap::Uniform("scene1"));
  EXPECT_EQ(again.trees().size(), world.trees().size());
  EXPECT_EQ(again.trees()[3].x, world.trees()[3].x);
  options.num_trees = -1;
  EXPECT_THROW(MakeForestWorld(options, TerrainMap::Uniform("scene1")), OptionsError);
}

// More trees than can ever fit (they used to be tried 100 × num_trees times, each against
// every placed tree, and 100 × 1e9 overflowed int) are refused by validation; a dense
// forest without gaps is placed quickly through the grid of placed trees.
TEST(World, ForestTreeCountIsBoundedAndDenseForestsArePlacedQuickly) {
  ForestOptions options;
  options.num_trees = 1'000'000'000;
  std::string error;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("ForestOptions.num_trees = 1000000000: must be in [0, 100000]"), std::string::npos) << error;
  options.num_trees = 5000;  // the default 40 × 30 m forest holds at most ~228 trees 2.5 m apart
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_NE(error.find("more trees than fit in the 40 × 30 m forest"), std::string::npos) << error;
  options.min_gap_m = 0.0;
  options.max_radius_m = 0.15;
  options.num_trees = 15000;
  ASSERT_TRUE(options.IsValid(&error)) << error;
  const World world = MakeForestWorld(options, TerrainMap::Uniform("scene1"));
  EXPECT_GT(world.trees().size(), 1000u);
  EXPECT_LE(world.trees().size(), 15000u);
  // The grid finds every conflict the full scan would: no two trees overlap.
  const auto& trees = world.trees();
  for (std::size_t i = 0; i < trees.size(); i += 97) {
    for (std::size_t j = 0; j < trees.size(); ++j) {
      if (j == i) continue;
      EXPECT_GE(std::hypot(trees[i].x - trees[j].x, trees[i].y - trees[j].y), 0.3 - 1e-12);
    }
  }
}

}  // namespace
}  // namespace terrafe::sim
