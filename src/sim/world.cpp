#include "terrafe/sim/world.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numbers>

#include <fmt/format.h>

#include "terrafe/core/error.h"
#include "terrafe/core/options.h"
#include "terrafe/core/rng.h"

namespace terrafe::sim {

TerrainMap::TerrainMap(std::string default_name, const TerrainParams& default_params) {
  AddTerrain(std::move(default_name), default_params);
}

TerrainMap TerrainMap::Uniform(std::string_view name, const TerrainLibrary& library) {
  return TerrainMap(CanonicalSceneName(name), library.Get(name));
}

int TerrainMap::AddTerrain(std::string name, const TerrainParams& params) {
  std::string error;
  if (!params.IsValid(name, &error)) throw OptionsError(error);
  const int existing = FindTerrain(name);
  if (existing >= 0) {
    terrains_[existing].params = params;
    return existing;
  }
  terrains_.push_back({std::move(name), params});
  return static_cast<int>(terrains_.size()) - 1;
}

int TerrainMap::FindTerrain(std::string_view name) const {
  for (std::size_t i = 0; i < terrains_.size(); ++i) {
    if (terrains_[i].name == name) return static_cast<int>(i);
  }
  return -1;
}

void TerrainMap::CheckIndex(int terrain) const {
  if (terrain < 0 || terrain >= num_terrains()) {
    throw Error(fmt::format("TerrainMap: terrain index {} out of range [0, {})", terrain, num_terrains()));
  }
}

void TerrainMap::AddRectangle(double x_min, double y_min, double x_max, double y_max, int terrain) {
  CheckIndex(terrain);
  if (!(x_min <= x_max && y_min <= y_max)) {
    throw Error(fmt::format("TerrainMap: empty rectangle [{}, {}] x [{}, {}]", x_min, x_max, y_min, y_max));
  }
  regions_.push_back({Shape::kRectangle, x_min, y_min, x_max, y_max, terrain});
}

void TerrainMap::AddCircle(double cx, double cy, double radius, int terrain) {
  CheckIndex(terrain);
  if (!(radius > 0)) throw Error(fmt::format("TerrainMap: circle radius {} must be > 0", radius));
  regions_.push_back({Shape::kCircle, cx, cy, radius * radius, 0.0, terrain});
}

void TerrainMap::AddHalfPlane(double nx, double ny, double offset, int terrain) {
  CheckIndex(terrain);
  if (nx == 0 && ny == 0) throw Error("TerrainMap: half-plane normal must be non-zero");
  regions_.push_back({Shape::kHalfPlane, nx, ny, offset, 0.0, terrain});
}

int TerrainMap::TerrainIndexAt(double x, double y) const {
  for (auto it = regions_.rbegin(); it != regions_.rend(); ++it) {
    const Region& r = *it;
    bool inside = false;
    switch (r.shape) {
      case Shape::kRectangle:
        inside = x >= r.a && x <= r.c && y >= r.b && y <= r.d;
        break;
      case Shape::kCircle:
        inside = (x - r.a) * (x - r.a) + (y - r.b) * (y - r.b) <= r.c;
        break;
      case Shape::kHalfPlane:
        inside = r.a * x + r.b * y >= r.c;
        break;
    }
    if (inside) return r.terrain;
  }
  return 0;
}

World::World(TerrainMap terrain, std::vector<Tree> trees, std::vector<Waypoint> waypoints)
    : terrain_(std::move(terrain)), trees_(std::move(trees)), waypoints_(std::move(waypoints)) {
  for (std::size_t i = 0; i < trees_.size(); ++i) {
    const Tree& t = trees_[i];
    if (!(std::isfinite(t.x) && std::isfinite(t.y) && t.radius > 0)) {
      throw Error(fmt::format("World: tree {} at ({}, {}) radius {}: radius must be > 0 and position finite",
                              i, t.x, t.y, t.radius));
    }
  }
  for (std::size_t i = 0; i < waypoints_.size(); ++i) {
    const Waypoint& w = waypoints_[i];
    if (!(std::isfinite(w.x) && std::isfinite(w.y) && w.radius > 0)) {
      throw Error(fmt::format("World: waypoint {} radius {}: must be > 0 with a finite position", i, w.radius));
    }
  }
  if (trees_.empty()) return;
  for (const Tree& t : trees_) max_tree_radius_ = std::max(max_tree_radius_, t.radius);
  const auto [x_min, x_max, y_min, y_max] = BoundsOfTrees(trees_);
  // ~1 tree per cell on average, cells no smaller than 1 m, at most ~1e6 cells.
  const double area = std::max((x_max - x_min) * (y_max - y_min), 1.0);
  cell_size_ = std::max({1.0, std::sqrt(area / static_cast<double>(trees_.size())), std::sqrt(area / 1e6)});
  grid_x0_ = x_min;
  grid_y0_ = y_min;
  grid_nx_ = static_cast<int>(std::floor((x_max - x_min) / cell_size_)) + 1;
  grid_ny_ = static_cast<int>(std::floor((y_max - y_min) / cell_size_)) + 1;
  cells_.assign(static_cast<std::size_t>(grid_nx_) * grid_ny_, {});
  for (std::size_t i = 0; i < trees_.size(); ++i) {
    const Tree& t = trees_[i];
    const int ix0 = static_cast<int>(std::floor((t.x - t.radius - grid_x0_) / cell_size_));
    const int ix1 = static_cast<int>(std::floor((t.x + t.radius - grid_x0_) / cell_size_));
    const int iy0 = static_cast<int>(std::floor((t.y - t.radius - grid_y0_) / cell_size_));
    const int iy1 = static_cast<int>(std::floor((t.y + t.radius - grid_y0_) / cell_size_));
    for (int ix = std::max(ix0, 0); ix <= std::min(ix1, grid_nx_ - 1); ++ix) {
      for (int iy = std::max(iy0, 0); iy <= std::min(iy1, grid_ny_ - 1); ++iy) {
        cells_[static_cast<std::size_t>(iy) * grid_nx_ + ix].push_back(static_cast<int>(i));
      }
    }
  }
}

int World::FindCollision(const Pose2& pose, double length, double width, double margin) const {
  if (trees_.empty()) return -1;
  // Cells overlapping the footprint's bounding circle.
  const double reach = 0.5 * std::hypot(length, width) + margin;
  const int ix0 = std::max(static_cast<int>(std::floor((pose.x - reach - grid_x0_) / cell_size_)), 0);
  const int ix1 = std::min(static_cast<int>(std::floor((pose.x + reach - grid_x0_) / cell_size_)), grid_nx_ - 1);
  const int iy0 = std::max(static_cast<int>(std::floor((pose.y - reach - grid_y0_) / cell_size_)), 0);
  const int iy1 = std::min(static_cast<int>(std::floor((pose.y + reach - grid_y0_) / cell_size_)), grid_ny_ - 1);
  int hit = -1;
  for (int iy = iy0; iy <= iy1; ++iy) {
    for (int ix = ix0; ix <= ix1; ++ix) {
      for (int i : cells_[static_cast<std::size_t>(iy) * grid_nx_ + ix]) {
        if (hit >= 0 && i >= hit) continue;
        const Tree& t = trees_[i];
        if (FootprintIntersectsCircle(pose, length, width, t.x, t.y, t.radius, margin)) hit = i;
      }
    }
  }
  return hit;
}

bool ForestOptions::IsValid(std::string* error) const {
  OptionsChecker check("ForestOptions");
  check.Require(x_max > x_min, "x_max", x_max, "must be > x_min");
  check.Require(y_max > y_min, "y_max", y_max, "must be > y_min");
  check.Require(num_trees >= 0 && num_trees <= kMaxTrees, "num_trees", num_trees,
                "must be in [0, " + std::to_string(kMaxTrees) + "]");
  // Trees min_gap_m apart are disjoint discs of radius ρ = min_radius_m + min_gap_m / 2
  // around centres in the rectangle: no more than its grown area over π ρ² fit.
  const double rho = min_radius_m + 0.5 * min_gap_m;
  if (num_trees > 0 && rho > 0 && x_max > x_min && y_max > y_min) {
    const double fit = std::floor((x_max - x_min + 2 * rho) * (y_max - y_min + 2 * rho) / (std::numbers::pi * rho * rho));
    check.Require(num_trees <= fit, "num_trees", num_trees,
                  fmt::format("more trees than fit in the {:g} × {:g} m forest at min_radius_m {:g}, min_gap_m {:g} "
                              "(at most {:.0f})",
                              x_max - x_min, y_max - y_min, min_radius_m, min_gap_m, fit));
  }
  check.Require(min_radius_m > 0, "min_radius_m", min_radius_m, "must be > 0");
  check.Require(max_radius_m >= min_radius_m, "max_radius_m", max_radius_m, "must be >= min_radius_m");
  check.Require(min_gap_m >= 0, "min_gap_m", min_gap_m, "must be >= 0");
  check.Require(clearance_m >= 0, "clearance_m", clearance_m, "must be >= 0");
  check.Require(goal_radius_m > 0, "goal_radius_m", goal_radius_m, "must be > 0");
  return check.Finish(error);
}

World MakeForestWorld(const ForestOptions& options, TerrainMap terrain) {
  Validate(options);
  Rng rng(options.seed);
  std::vector<Tree> trees;
  const std::int64_t max_tries = 100 * static_cast<std::int64_t>(std::max(options.num_trees, 1));
  // Placed trees by grid cell, the cell as wide as the largest centre distance that can
  // conflict, so a candidate is compared with the trees of its 3 × 3 cells only.
  const double cell = std::max(2.0 * options.max_radius_m + options.min_gap_m, 1e-3);
  const auto cells_along = [&](double extent) {
    return static_cast<int>(std::min(std::ceil(extent / cell) + 1.0, 4096.0));
  };
  const int nx = cells_along(options.x_max - options.x_min), ny = cells_along(options.y_max - options.y_min);
  std::vector<std::vector<int>> placed(static_cast<std::size_t>(nx) * ny);
  const auto cell_of = [&](double v, double origin, int n) {
    return std::clamp(static_cast<int>((v - origin) / cell), 0, n - 1);
  };
  for (std::int64_t attempt = 0; attempt < max_tries && static_cast<int>(trees.size()) < options.num_trees;
       ++attempt) {
    Tree t{rng.Uniform(options.x_min, options.x_max), rng.Uniform(options.y_min, options.y_max),
           rng.Uniform(options.min_radius_m, options.max_radius_m)};
    const auto clear_of = [&](Vec2 p) { return std::hypot(t.x - p.x, t.y - p.y) >= t.radius + options.clearance_m; };
    bool ok = clear_of(options.start) && clear_of(options.goal);
    const int cx = cell_of(t.x, options.x_min, nx), cy = cell_of(t.y, options.y_min, ny);
    for (int j = std::max(cy - 1, 0); ok && j <= std::min(cy + 1, ny - 1); ++j) {
      for (int i = std::max(cx - 1, 0); ok && i <= std::min(cx + 1, nx - 1); ++i) {
        for (int index : placed[static_cast<std::size_t>(j) * nx + i]) {
          const Tree& other = trees[static_cast<std::size_t>(index)];
          ok = std::hypot(t.x - other.x, t.y - other.y) >= t.radius + other.radius + options.min_gap_m;
          if (!ok) break;
        }
      }
    }
    if (!ok) continue;
    placed[static_cast<std::size_t>(cy) * nx + cx].push_back(static_cast<int>(trees.size()));
    trees.push_back(t);
  }
  return World(std::move(terrain), std::move(trees), {Waypoint{options.goal.x, options.goal.y, options.goal_radius_m}});
}

}  // namespace terrafe::sim
