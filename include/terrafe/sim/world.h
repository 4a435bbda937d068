#pragma once
// The world the simulated robot drives in: a terrain map (regions of terrain over a
// default), trees (circles the robot must not touch) and waypoints. World frame, metres.

#include <cstdint>
#include <string>
#include <vector>

#include "terrafe/core/planning_geometry.h"
#include "terrafe/core/se2.h"
#include "terrafe/sim/terrain.h"

namespace terrafe::sim {

// The planning geometry lives in core (shared with control); sim uses it under its old names.
using terrafe::BoundsOfTrees;
using terrafe::FootprintIntersectsCircle;
using terrafe::Tree;
using terrafe::TreeBounds;
using terrafe::Waypoint;

// Terrain as a function of position: a default terrain plus regions, each region
// assigning one terrain; where regions overlap, the one added last wins.
class TerrainMap {
 public:
  struct Terrain {
    std::string name;
    TerrainParams params;
  };

  // The whole plane is `default_name` with `default_params`.
  TerrainMap(std::string default_name, const TerrainParams& default_params);
  // The whole plane is library terrain `name` (throws for unknown names).
  static TerrainMap Uniform(std::string_view name, const TerrainLibrary& library = TerrainLibrary::BuiltIn());

  // Registers a terrain (or replaces the params of an existing name) and returns its index.
  int AddTerrain(std::string name, const TerrainParams& params);
  // Index of a terrain by name, -1 if absent.
  int FindTerrain(std::string_view name) const;

  // Regions (terrain = an index from AddTerrain; 0 is the default terrain).
  void AddRectangle(double x_min, double y_min, double x_max, double y_max, int terrain);
  void AddCircle(double cx, double cy, double radius, int terrain);
  // The half-plane nx·x + ny·y >= offset ((nx, ny) need not be normalised).
  void AddHalfPlane(double nx, double ny, double offset, int terrain);

  int TerrainIndexAt(double x, double y) const;
  const Terrain& terrain(int index) const { return terrains_.at(index); }
  const TerrainParams& ParamsAt(double x, double y) const { return terrains_[TerrainIndexAt(x, y)].params; }
  const std::string& NameAt(double x, double y) const { return terrains_[TerrainIndexAt(x, y)].name; }
  int num_terrains() const { return static_cast<int>(terrains_.size()); }
  bool is_uniform() const { return regions_.empty(); }

 private:
  enum class Shape { kRectangle, kCircle, kHalfPlane };
  struct Region {
    Shape shape;
    double a, b, c, d;
    int terrain;
  };
  void CheckIndex(int terrain) const;

  std::vector<Terrain> terrains_;
  std::vector<Region> regions_;
};

// Recorded when the robot's footprint starts touching a tree (once per contact episode).
struct CollisionEvent {
  double time = 0.0;   // s
  double x = 0.0;      // robot pose at the contact, world frame
  double y = 0.0;
  double psi = 0.0;
  double speed = 0.0;  // |(vx, vy)| just before the contact, m/s
  int tree = -1;       // index into World::trees()
};

// Immutable after construction (share it between simulators); trees are indexed by a
// uniform grid so that collision queries cost O(trees near the robot).
class World {
 public:
  explicit World(TerrainMap terrain, std::vector<Tree> trees = {}, std::vector<Waypoint> waypoints = {});

  const TerrainMap& terrain() const { return terrain_; }
  const std::vector<Tree>& trees() const { return trees_; }
  const std::vector<Waypoint>& waypoints() const { return waypoints_; }

  // Index of a tree the footprint (see FootprintIntersectsCircle) touches, -1 if none;
  // the lowest index when several do.
  int FindCollision(const Pose2& pose, double length, double width, double margin = 0.0) const;

 private:
  TerrainMap terrain_;
  std::vector<Tree> trees_;
  std::vector<Waypoint> waypoints_;
  // Grid over the trees' bounding box; cell k lists trees whose disc overlaps it.
  double cell_size_ = 2.0;
  double grid_x0_ = 0.0, grid_y0_ = 0.0;
  int grid_nx_ = 0, grid_ny_ = 0;
  double max_tree_radius_ = 0.0;
  std::vector<std::vector<int>> cells_;
};

// A random forest for closed-loop trials: trees with centres uniform in the rectangle
// [x_min, x_max] × [y_min, y_max], radii uniform in [min_radius, max_radius], at least
// min_gap apart (surface to surface) and clear of the start and goal by clearance.
struct ForestOptions {
  static constexpr int kMaxTrees = 100'000;

  double x_min = 5.0, x_max = 45.0, y_min = -15.0, y_max = 15.0;
  // At most kMaxTrees and at most the number of discs of radius min_radius_m + min_gap_m / 2
  // that fit without overlap in the rectangle grown by that radius (more can never be placed).
  int num_trees = 60;
  double min_radius_m = 0.15, max_radius_m = 0.4;
  double min_gap_m = 2.5;
  Vec2 start{0.0, 0.0};
  Vec2 goal{50.0, 0.0};
  double clearance_m = 3.0;
  double goal_radius_m = 2.0;
  std::uint64_t seed = 0;

  bool IsValid(std::string* error) const;
};

// Trees as above (fewer than num_trees if they do not fit after many tries) and one
// waypoint at the goal, on `terrain`.
World MakeForestWorld(const ForestOptions& options, TerrainMap terrain);

}  // namespace terrafe::sim
