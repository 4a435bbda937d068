#include "terrafe/control/critics.h"

#include <algorithm>
#include <cstdint>
#include <cmath>
#include <functional>
#include <limits>
#include <queue>
#include <stdexcept>
#include <string>
#include <utility>

#include <fmt/format.h>

#include "terrafe/core/error.h"
#include "terrafe/core/memory.h"
#include "terrafe/core/se2.h"

namespace terrafe::control {
namespace {

// Reads an optional number from *config, erasing it; throws OptionsError on a bad type
// or a value outside the rule.
double TakeNumber(nlohmann::json* config, const std::string& critic, const char* key, double fallback,
                  const std::function<bool(double)>& ok, const char* rule) {
  const auto it = config->find(key);
  if (it == config->end()) return fallback;
  if (!it->is_number()) {
    throw OptionsError("critic " + critic + ": " + key + " = " + it->dump() + ": must be a number");
  }
  const double value = it->get<double>();
  if (!std::isfinite(value) || !ok(value)) {
    throw OptionsError("critic " + critic + ": " + key + " = " + nlohmann::json(value).dump() + ": " + rule);
  }
  config->erase(it);
  return value;
}

const auto kNonNegative = [](double v) { return v >= 0.0; };
constexpr double kMaxCriticWeight = 1e6;
const auto kPositive = [](double v) { return v > 0.0; };

// The cells of a grid of `resolution` over [x0, x1] × [y0, y1] (both axes + 1), refused
// before anything is allocated when there are more than max_cells or when its
// bytes_per_cell do not fit in memory: the error names the critic and the key to raise.
std::size_t CheckedGridCells(const std::string& critic, const char* key, double resolution, double x0, double x1,
                             double y0, double y1, double max_cells, std::uint64_t bytes_per_cell) {
  const double nx = std::ceil((x1 - x0) / resolution) + 1, ny = std::ceil((y1 - y0) / resolution) + 1;
  const double cells = nx * ny;
  const std::string detail = fmt::format("{} = {:g}: a {:.0f} × {:.0f} grid over the scene's {:.0f} × {:.0f} m", key,
                                         resolution, nx, ny, x1 - x0, y1 - y0);
  if (!(cells <= max_cells)) {
    throw OptionsError(fmt::format("critic {}: {} has {:.3g} cells, at most {:.3g}: raise {}", critic, detail, cells,
                                   max_cells, key));
  }
  const auto count = static_cast<std::uint64_t>(cells);
  RequireMemory(SaturatingProduct({count, bytes_per_cell}), "critic " + critic, detail);
  return static_cast<std::size_t>(count);
}

inline const float* StateAt(const CriticData& d, int k, int t) {
  return d.states.data() + (static_cast<std::size_t>(k) * (d.horizon + 1) + t) * kStateDim;
}

inline bool FiniteState(const float* s) {
  bool finite = true;
  for (int i = 0; i < kStateDim; ++i) finite = finite && std::isfinite(s[i]);
  return finite;
}

constexpr float kInfiniteCost = std::numeric_limits<float>::infinity();

// A critic's term as a float cost: NaN and anything beyond float's range become +∞
// (a double above FLT_MAX has no float value to convert to).
inline float ToCost(double term) {
  return term <= std::numeric_limits<float>::max() ? static_cast<float>(term) : kInfiniteCost;
}

// Remaining path length along the waypoints from a position, with the target advancing
// past each waypoint whose radius the rollout enters (shared by goal and progress).
// Geodesic mode: the distance to a waypoint is read from a grid distance field that
// goes around the trees (each grown by the footprint's half width plus inflation_m):
// cells inside a grown tree cost obstacle_factor times as much to cross, so the field
// stays finite and smooth, and a rollout behind a tree sees the way round it instead
// of a local minimum. Euclidean mode: straight-line distances.
class PathCritic : public Critic {
 public:
  void SetScene(const PlanningScene& scene) override {
    waypoints_ = scene.waypoints;
    fields_.clear();
    if (geodesic_ && !waypoints_.empty()) BuildFields(scene);
    // legs_after_[i]: length of the path from waypoint i to the last one.
    legs_after_.assign(waypoints_.size() + 1, 0.0);
    for (int i = static_cast<int>(waypoints_.size()) - 2; i >= 0; --i) {
      legs_after_[i] = legs_after_[i + 1] + Distance(i + 1, waypoints_[i].x, waypoints_[i].y);
    }
  }

 protected:
  void DoInitialize(nlohmann::json* config) override {
    if (const auto it = config->find("geodesic"); it != config->end()) {
      if (!it->is_boolean()) throw OptionsError("critic " + name() + ": geodesic = " + it->dump() + ": must be true or false");
      geodesic_ = it->get<bool>();
      config->erase(it);
    }
    resolution_ = TakeNumber(config, name(), "grid_resolution_m", resolution_, [](double v) { return v >= 0.05; },
                             "must be >= 0.05 (a finer field takes minutes to build)");
    inflation_ = TakeNumber(config, name(), "inflation_m", inflation_, kNonNegative, "must be >= 0");
    obstacle_factor_ = TakeNumber(config, name(), "obstacle_factor", obstacle_factor_,
                                  [](double v) { return v >= 1.0; }, "must be >= 1");
  }
  void DoToJson(nlohmann::json* out) const override {
    (*out)["geodesic"] = geodesic_;
    (*out)["grid_resolution_m"] = resolution_;
    (*out)["inflation_m"] = inflation_;
    (*out)["obstacle_factor"] = obstacle_factor_;
  }

  // Path length from (x, y) to waypoint i: geodesic field (bilinear; outside the grid,
  // the straight line to the grid's edge is added) or the straight line.
  double Distance(int i, double x, double y) const {
    const auto& w = waypoints_[static_cast<std::size_t>(i)];
    // NaN would survive the clamps below and reach the int conversion (an index anywhere).
    if (!std::isfinite(x) || !std::isfinite(y)) return std::numeric_limits<double>::infinity();
    if (fields_.empty()) return std::hypot(x - w.x, y - w.y);
    const double cx = std::clamp(x, x0_, x0_ + (nx_ - 1) * resolution_);
    const double cy = std::clamp(y, y0_, y0_ + (ny_ - 1) * resolution_);
    const double gx = std::min((cx - x0_) / resolution_, nx_ - 1.000001);
    const double gy = std::min((cy - y0_) / resolution_, ny_ - 1.000001);
    const int ix = static_cast<int>(gx), iy = static_cast<int>(gy);
    const double fx = gx - ix, fy = gy - iy;
    const float* f = fields_[static_cast<std::size_t>(i)].data();
    const std::size_t c = static_cast<std::size_t>(iy) * nx_ + ix;
    const double d = (1 - fy) * ((1 - fx) * f[c] + fx * f[c + 1]) + fy * ((1 - fx) * f[c + nx_] + fx * f[c + nx_ + 1]);
    return d + std::hypot(x - cx, y - cy);
  }

  // Calls visit(t, remaining) for t = 1..T of sample k; stops and returns false at the
  // first step whose state is not finite (the sample then costs +∞).
  template <typename Visit>
  bool Walk(const CriticData& d, int k, Visit&& visit) const {
    const int n = static_cast<int>(waypoints_.size());
    int target = std::clamp(d.next_waypoint, 0, n);
    for (int t = 1; t <= d.horizon; ++t) {
      const float* s = StateAt(d, k, t);
      if (!FiniteState(s)) return false;
      double remaining = 0.0;
      while (target < n) {
        const double straight = std::hypot(s[kPx] - waypoints_[target].x, s[kPy] - waypoints_[target].y);
        if (straight <= waypoints_[target].radius) {
          ++target;
          continue;
        }
        remaining = (fields_.empty() ? straight : Distance(target, s[kPx], s[kPy])) + legs_after_[target];
        break;
      }
      visit(t, remaining);
    }
    return true;
  }

  std::vector<Waypoint> waypoints_;
  std::vector<double> legs_after_;

 private:
  // One Dijkstra per waypoint over a 16-connected grid (≤ 2.7 % longer than the straight
  // line in free space).
  void BuildFields(const PlanningScene& scene) {
    constexpr double kBorder = 8.0;
    double xa = 0.0, xb = 0.0, ya = 0.0, yb = 0.0;  // the origin (a typical start) is inside
    for (const auto& w : waypoints_) {
      xa = std::min(xa, w.x), xb = std::max(xb, w.x), ya = std::min(ya, w.y), yb = std::max(yb, w.y);
    }
    for (const auto& t : scene.trees) {
      xa = std::min(xa, t.x), xb = std::max(xb, t.x), ya = std::min(ya, t.y), yb = std::max(yb, t.y);
    }
    x0_ = xa - kBorder;
    y0_ = ya - kBorder;
    // step_cost and dist per cell, one distance field per waypoint and the open list.
    const std::uint64_t bytes_per_cell = 4 * (waypoints_.size() + 1) + 16;
    const std::size_t cells =
        CheckedGridCells(name(), "grid_resolution_m", resolution_, x0_, xb + kBorder, y0_, yb + kBorder, kMaxCells,
                         bytes_per_cell);
    nx_ = static_cast<int>(std::ceil((xb + kBorder - x0_) / resolution_)) + 1;
    ny_ = static_cast<int>(std::ceil((yb + kBorder - y0_) / resolution_)) + 1;
    std::vector<float> step_cost(cells, 1.0f);
    const double grow = 0.5 * scene.footprint_width_m + inflation_;
    for (const auto& t : scene.trees) {
      const double r = t.radius + grow;
      const int ia = std::max(0, static_cast<int>(std::floor((t.x - r - x0_) / resolution_)));
      const int ib = std::min(nx_ - 1, static_cast<int>(std::ceil((t.x + r - x0_) / resolution_)));
      const int ja = std::max(0, static_cast<int>(std::floor((t.y - r - y0_) / resolution_)));
      const int jb = std::min(ny_ - 1, static_cast<int>(std::ceil((t.y + r - y0_) / resolution_)));
      for (int j = ja; j <= jb; ++j) {
        for (int i = ia; i <= ib; ++i) {
          if (std::hypot(x0_ + i * resolution_ - t.x, y0_ + j * resolution_ - t.y) <= r) {
            step_cost[static_cast<std::size_t>(j) * nx_ + i] = static_cast<float>(obstacle_factor_);
          }
        }
      }
    }
    static constexpr int kMoves[16][2] = {{1, 0},  {-1, 0}, {0, 1},  {0, -1}, {1, 1},  {1, -1}, {-1, 1}, {-1, -1},
                                          {2, 1},  {2, -1}, {-2, 1}, {-2, -1}, {1, 2}, {1, -2}, {-1, 2}, {-1, -2}};
    for (const auto& w : waypoints_) {
      std::vector<float> dist(cells, std::numeric_limits<float>::infinity());
      using Entry = std::pair<float, std::size_t>;
      std::priority_queue<Entry, std::vector<Entry>, std::greater<>> open;
      // Seed the cells around the waypoint with their straight-line distances.
      const int wi = static_cast<int>(std::round((w.x - x0_) / resolution_));
      const int wj = static_cast<int>(std::round((w.y - y0_) / resolution_));
      for (int j = std::max(0, wj - 1); j <= std::min(ny_ - 1, wj + 1); ++j) {
        for (int i = std::max(0, wi - 1); i <= std::min(nx_ - 1, wi + 1); ++i) {
          const std::size_t c = static_cast<std::size_t>(j) * nx_ + i;
          dist[c] = static_cast<float>(std::hypot(x0_ + i * resolution_ - w.x, y0_ + j * resolution_ - w.y));
          open.push({dist[c], c});
        }
      }
      while (!open.empty()) {
        const auto [d, c] = open.top();
        open.pop();
        if (d > dist[c]) continue;
        const int i = static_cast<int>(c % nx_), j = static_cast<int>(c / nx_);
        for (const auto& m : kMoves) {
          const int a = i + m[0], b = j + m[1];
          if (a < 0 || b < 0 || a >= nx_ || b >= ny_) continue;
          const std::size_t n = static_cast<std::size_t>(b) * nx_ + a;
          const float length = static_cast<float>(resolution_ * std::hypot(m[0], m[1]));
          const float nd = d + length * 0.5f * (step_cost[c] + step_cost[n]);
          if (nd < dist[n]) {
            dist[n] = nd;
            open.push({nd, n});
          }
        }
      }
      fields_.push_back(std::move(dist));
    }
  }

  // Dijkstra over 4 M cells per waypoint: about a second.
  static constexpr double kMaxCells = 4e6;

  bool geodesic_ = true;
  double resolution_ = 0.2;
  double inflation_ = 0.2;
  double obstacle_factor_ = 4.0;
  double x0_ = 0.0, y0_ = 0.0;
  int nx_ = 0, ny_ = 0;
  std::vector<std::vector<float>> fields_;  // [waypoint][ny][nx]
};

class GoalCritic final : public PathCritic {
 public:
  std::string name() const override { return "goal"; }

 protected:
  void DoScore(const CriticData& d) const override {
    for (int k = 0; k < d.num_samples; ++k) {
      double last = 0.0;
      const bool finite = Walk(d, k, [&](int, double remaining) { last = remaining; });
      d.costs[k] += finite ? ToCost(weight_ * last) : kInfiniteCost;
    }
  }
};

class WaypointProgressCritic final : public PathCritic {
 public:
  std::string name() const override { return "waypoint_progress"; }

 protected:
  void DoScore(const CriticData& d) const override {
    for (int k = 0; k < d.num_samples; ++k) {
      double sum = 0.0;
      const bool finite = Walk(d, k, [&](int, double remaining) { sum += remaining; });
      d.costs[k] += finite ? ToCost(weight_ * sum / d.horizon) : kInfiniteCost;
    }
  }
};

// Signed distance from the footprint rectangle (length along the heading) at (x, y, psi)
// to the disc of a tree: <= 0 when they touch or overlap.
inline double FootprintToTree(double x, double y, double psi, double half_length, double half_width,
                              const Tree& tree) {
  const double c = std::cos(psi), s = std::sin(psi);
  const double dx = tree.x - x, dy = tree.y - y;
  const double lx = std::abs(c * dx + s * dy), ly = std::abs(-s * dx + c * dy);
  const double qx = std::max(lx - half_length, 0.0), qy = std::max(ly - half_width, 0.0);
  return std::hypot(qx, qy) - tree.radius;
}

class TreeClearanceCritic final : public Critic {
 public:
  std::string name() const override { return "tree_clearance"; }

  void SetScene(const PlanningScene& scene) override {
    trees_ = scene.trees;
    half_length_ = 0.5 * scene.footprint_length_m;
    half_width_ = 0.5 * scene.footprint_width_m;
    circumradius_ = std::hypot(half_length_, half_width_);
    BuildField();
  }
  void SetMaxClearanceInflation(double meters) override {
    const double m = std::isfinite(meters) ? std::max(meters, 0.0) : 0.0;
    if (m == max_inflation_) return;
    max_inflation_ = m;
    BuildField();
  }

 private:
  void BuildField() {
    // A distance field to the nearest tree surface from the robot's centre, with the two
    // nearest trees per cell, over the trees' bounding box grown by the largest distance
    // that still costs anything.
    field_.clear();
    nearest_.clear();
    nx_ = ny_ = 0;
    if (trees_.empty()) return;
    const double reach =
        circumradius_ + margin_ + margin_per_speed_ * kMaxSpeedMps + max_inflation_ + 2.0 * resolution_;
    const auto [x0, x1, y0, y1] = BoundsOfTrees(trees_);
    x0_ = x0 - reach;
    y0_ = y0 - reach;
    // field_, second and nearest_ (two ints) per cell.
    const std::size_t cells =
        CheckedGridCells(name(), "resolution_m", resolution_, x0_, x1 + reach, y0_, y1 + reach, kMaxCells, 16);
    nx_ = static_cast<int>(std::ceil((x1 + reach - x0_) / resolution_)) + 1;
    ny_ = static_cast<int>(std::ceil((y1 + reach - y0_) / resolution_)) + 1;
    field_.assign(cells, std::numeric_limits<float>::max());
    std::vector<float> second(field_.size(), std::numeric_limits<float>::max());
    nearest_.assign(2 * field_.size(), -1);
    // Each tree stamps only the cells within `reach` of its surface.
    const int span = static_cast<int>(std::ceil(reach / resolution_)) + 1;
    for (int i = 0; i < static_cast<int>(trees_.size()); ++i) {
      const auto& tree = trees_[i];
      const int cx = static_cast<int>(std::floor((tree.x - x0_) / resolution_));
      const int cy = static_cast<int>(std::floor((tree.y - y0_) / resolution_));
      const int r = span + static_cast<int>(std::ceil(tree.radius / resolution_));
      for (int iy = std::max(0, cy - r); iy <= std::min(ny_ - 1, cy + r); ++iy) {
        for (int ix = std::max(0, cx - r); ix <= std::min(nx_ - 1, cx + r); ++ix) {
          const double px = x0_ + ix * resolution_, py = y0_ + iy * resolution_;
          const float d = static_cast<float>(std::hypot(px - tree.x, py - tree.y) - tree.radius);
          const std::size_t c = static_cast<std::size_t>(iy) * nx_ + ix;
          if (d < field_[c]) {
            second[c] = field_[c];
            nearest_[2 * c + 1] = nearest_[2 * c];
            field_[c] = d;
            nearest_[2 * c] = i;
          } else if (d < second[c]) {
            second[c] = d;
            nearest_[2 * c + 1] = i;
          }
        }
      }
    }
  }

 protected:
  void DoInitialize(nlohmann::json* config) override {
    collision_cost_ = TakeNumber(config, name(), "collision_cost", collision_cost_, kNonNegative, "must be >= 0");
    margin_ = TakeNumber(config, name(), "margin_m", margin_, kNonNegative, "must be >= 0");
    margin_per_speed_ =
        TakeNumber(config, name(), "margin_per_speed_s", margin_per_speed_, kNonNegative, "must be >= 0");
    resolution_ = TakeNumber(config, name(), "resolution_m", resolution_, [](double v) { return v >= 0.01; },
                             "must be >= 0.01");
  }
  void DoToJson(nlohmann::json* out) const override {
    (*out)["collision_cost"] = collision_cost_;
    (*out)["margin_m"] = margin_;
    (*out)["margin_per_speed_s"] = margin_per_speed_;
    (*out)["resolution_m"] = resolution_;
  }
  void DoScore(const CriticData& d) const override {
    if (field_.empty()) return;
    for (int k = 0; k < d.num_samples; ++k) {
      double sum = 0.0;
      int contact_steps = 0;
      int first_contact = 0;  // 0: none
      bool finite = true;
      for (int t = 1; t <= d.horizon; ++t) {
        const float* s = StateAt(d, k, t);
        finite = FiniteState(s);
        if (!finite) break;
        // Outside the field (huge coordinates included) is compared before any index is made.
        const double gx = (s[kPx] - x0_) / resolution_, gy = (s[kPy] - y0_) / resolution_;
        if (gx < 0.0 || gy < 0.0 || gx >= nx_ - 1 || gy >= ny_ - 1) continue;
        const std::size_t c = static_cast<std::size_t>(gy) * nx_ + static_cast<std::size_t>(gx);
        const double speed = std::hypot(static_cast<double>(s[kVx]), static_cast<double>(s[kVy]));
        double margin = margin_ + margin_per_speed_ * std::min(speed, kMaxSpeedMps);
        if (!d.clearance_inflation.empty()) margin += std::min(d.clearance_inflation[t], max_inflation_);
        // Quick reject: the footprint reaches at most the circumradius from its centre,
        // and the centre is within 1.5 cells of the cell's corner.
        if (nearest_[2 * c] < 0 || field_[c] - circumradius_ - 1.5 * resolution_ > margin) continue;
        double clearance = std::numeric_limits<double>::infinity();
        for (int n = 0; n < 2; ++n) {
          const int tree = nearest_[2 * c + n];
          if (tree < 0) continue;
          clearance = std::min(clearance, FootprintToTree(s[kPx], s[kPy], s[kPsi], half_length_, half_width_,
                                                          trees_[static_cast<std::size_t>(tree)]));
        }
        if (clearance <= 0.0) {
          ++contact_steps;
          if (first_contact == 0) first_contact = t;
          continue;
        }
        if (clearance < margin) sum += (margin - clearance) * (margin - clearance);
      }
      // A real robot stops dead at the first contact, so every step after it is lost:
      // (steps in contact + steps from the first contact to the end) / 2T. An earlier hit
      // costs more; when the robot already touches a tree, leaving contact sooner does.
      double collision = 0.0;
      if (first_contact > 0) {
        collision = collision_cost_ * (contact_steps + (d.horizon - first_contact + 1)) / (2.0 * d.horizon);
      }
      d.costs[k] += finite ? ToCost(collision + weight_ * sum / d.horizon) : kInfiniteCost;
    }
  }

 private:
  static constexpr double kMaxSpeedMps = 5.0;  // speeds above count as this (bounds the field)
  static constexpr double kMaxCells = 16.8e6;   // 268 MB of field
  double collision_cost_ = 1e4;
  double margin_ = 0.5;
  double margin_per_speed_ = 0.3;
  double resolution_ = 0.1;
  double max_inflation_ = 0.0;  // SetMaxClearanceInflation: the field's extra reach, m
  std::vector<Tree> trees_;
  double half_length_ = 0.76, half_width_ = 0.69, circumradius_ = 1.03;
  double x0_ = 0.0, y0_ = 0.0;
  int nx_ = 0, ny_ = 0;
  std::vector<float> field_;   // centre to the nearest tree surface, m
  std::vector<int> nearest_;   // [cell][2]: the two nearest trees (-1: none)
};

class SpeedCritic final : public Critic {
 public:
  std::string name() const override { return "speed"; }

 protected:
  void DoInitialize(nlohmann::json* config) override {
    target_ = TakeNumber(config, name(), "target_speed_mps", target_, kNonNegative, "must be >= 0");
  }
  void DoToJson(nlohmann::json* out) const override { (*out)["target_speed_mps"] = target_; }
  void DoScore(const CriticData& d) const override {
    for (int k = 0; k < d.num_samples; ++k) {
      double sum = 0.0;
      bool finite = true;
      for (int t = 1; t <= d.horizon && finite; ++t) {
        const float* s = StateAt(d, k, t);
        finite = FiniteState(s);
        const double e = s[kVx] - target_;
        sum += e * e;
      }
      d.costs[k] += finite ? ToCost(weight_ * sum / d.horizon) : kInfiniteCost;
    }
  }

 private:
  double target_ = 2.0;
};

class LimitsCritic final : public Critic {
 public:
  std::string name() const override { return "limits"; }

 protected:
  void DoInitialize(nlohmann::json* config) override {
    max_lateral_ = TakeNumber(config, name(), "max_lateral_mps", max_lateral_, kNonNegative, "must be >= 0");
    max_yaw_rate_ =
        TakeNumber(config, name(), "max_yaw_rate_radps", max_yaw_rate_, kNonNegative, "must be >= 0");
  }
  void DoToJson(nlohmann::json* out) const override {
    (*out)["max_lateral_mps"] = max_lateral_;
    (*out)["max_yaw_rate_radps"] = max_yaw_rate_;
  }
  void DoScore(const CriticData& d) const override {
    for (int k = 0; k < d.num_samples; ++k) {
      double sum = 0.0;
      bool finite = true;
      for (int t = 1; t <= d.horizon && finite; ++t) {
        const float* s = StateAt(d, k, t);
        // max(0, NaN) is 0: a NaN must be caught here, not in the sum.
        finite = FiniteState(s);
        const double lateral = std::max(0.0, std::abs(static_cast<double>(s[kVy])) - max_lateral_);
        const double reverse = std::max(0.0, -static_cast<double>(s[kVx]));
        const double yaw = std::max(0.0, std::abs(static_cast<double>(s[kWz])) - max_yaw_rate_);
        sum += lateral * lateral + reverse * reverse + yaw * yaw;
      }
      d.costs[k] += finite ? ToCost(weight_ * sum / d.horizon) : kInfiniteCost;
    }
  }

 private:
  double max_lateral_ = 0.3;
  double max_yaw_rate_ = 1.0;
};

class SmoothnessCritic final : public Critic {
 public:
  std::string name() const override { return "smoothness"; }

 protected:
  void DoScore(const CriticData& d) const override {
    const double inv_dt = 1.0 / d.dt;
    for (int k = 0; k < d.num_samples; ++k) {
      const float* u = d.controls.data() + static_cast<std::size_t>(k) * d.horizon * kCommandDim;
      double prev_v = d.previous_command[kVCmd], prev_w = d.previous_command[kWCmd];
      double sum = 0.0;
      bool finite = std::isfinite(prev_v) && std::isfinite(prev_w);
      for (int t = 0; t < d.horizon && finite; ++t) {
        finite = std::isfinite(u[2 * t]) && std::isfinite(u[2 * t + 1]);
        const double dv = (u[2 * t] - prev_v) * inv_dt, dw = (u[2 * t + 1] - prev_w) * inv_dt;
        sum += dv * dv + dw * dw;
        prev_v = u[2 * t];
        prev_w = u[2 * t + 1];
      }
      d.costs[k] += finite ? ToCost(weight_ * sum / d.horizon) : kInfiniteCost;
    }
  }
};

using Factory = std::unique_ptr<Critic> (*)();
const std::vector<std::pair<std::string, Factory>>& Registry() {
  static const std::vector<std::pair<std::string, Factory>> registry = {
      {"goal", [] { return std::unique_ptr<Critic>(new GoalCritic); }},
      {"waypoint_progress", [] { return std::unique_ptr<Critic>(new WaypointProgressCritic); }},
      {"tree_clearance", [] { return std::unique_ptr<Critic>(new TreeClearanceCritic); }},
      {"speed", [] { return std::unique_ptr<Critic>(new SpeedCritic); }},
      {"limits", [] { return std::unique_ptr<Critic>(new LimitsCritic); }},
      {"smoothness", [] { return std::unique_ptr<Critic>(new SmoothnessCritic); }},
  };
  return registry;
}

}  // namespace

void Critic::Initialize(const nlohmann::json& config) {
  if (!config.is_object()) throw OptionsError("critic " + name() + ": config must be an object");
  nlohmann::json rest = config;
  rest.erase("name");
  // Costs are float: a weight beyond this would make every sample's cost +inf (found by the
  // controller YAML fuzzer: 2.4e55 became inf, and the effective config did not read back).
  weight_ = static_cast<float>(TakeNumber(
      &rest, name(), "weight", weight_, [](double v) { return v >= 0.0 && v <= kMaxCriticWeight; },
      "must be in [0, 1e6]"));
  if (const auto it = rest.find("enabled"); it != rest.end()) {
    if (!it->is_boolean()) {
      throw OptionsError("critic " + name() + ": enabled = " + it->dump() + ": must be true or false");
    }
    enabled_ = it->get<bool>();
    rest.erase(it);
  }
  DoInitialize(&rest);
  if (!rest.empty()) {
    throw OptionsError("critic " + name() + ": unknown key '" + rest.begin().key() + "'");
  }
}

nlohmann::json Critic::ToJson() const {
  nlohmann::json out = {{"name", name()}, {"weight", weight_}, {"enabled", enabled_}};
  DoToJson(&out);
  return out;
}

const std::vector<std::string>& CriticNames() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> out;
    for (const auto& entry : Registry()) out.push_back(entry.first);
    return out;
  }();
  return names;
}

std::unique_ptr<Critic> MakeCritic(std::string_view name) {
  for (const auto& [known, factory] : Registry()) {
    if (known == name) return factory();
  }
  std::string known;
  for (const auto& n : CriticNames()) known += (known.empty() ? "" : ", ") + n;
  throw OptionsError("unknown critic '" + std::string(name) + "'; known: " + known);
}

CriticSet CriticSet::FromJson(const nlohmann::json& config) {
  if (!config.is_object() || !config.contains("critics") || !config["critics"].is_array()) {
    throw OptionsError("critic config: must be an object {\"critics\": [ ... ]}");
  }
  for (const auto& [key, value] : config.items()) {
    if (key != "critics") throw OptionsError("critic config: unknown key '" + key + "'");
  }
  CriticSet set;
  for (const auto& entry : config["critics"]) {
    if (!entry.is_object() || !entry.contains("name") || !entry["name"].is_string()) {
      throw OptionsError("critic config: entry " + entry.dump() + " needs a string \"name\"");
    }
    auto critic = MakeCritic(entry["name"].get<std::string>());
    critic->Initialize(entry);
    set.Add(std::move(critic));
  }
  return set;
}

nlohmann::json CriticSet::DefaultConfig() {
  // Tuned in closed loop on ice (seeds 0–9, not the evaluation seeds): a wide, speed-
  // growing clearance and a moderate target speed keep the learned models, whose errors
  // on unseen low-grip terrain are largest when sliding, off the trees.
  return nlohmann::json::parse(R"({"critics": [
    {"name": "goal", "weight": 3.0},
    {"name": "waypoint_progress", "weight": 2.0},
    {"name": "tree_clearance", "weight": 20.0, "collision_cost": 10000.0, "margin_m": 0.6, "margin_per_speed_s": 0.5},
    {"name": "speed", "weight": 1.0, "target_speed_mps": 1.5},
    {"name": "limits", "weight": 20.0, "max_lateral_mps": 0.3, "max_yaw_rate_radps": 1.0},
    {"name": "smoothness", "weight": 0.2}
  ]})");
}

void CriticSet::Add(std::unique_ptr<Critic> critic) {
  critics_.push_back(std::move(critic));
  contributions_.assign(critics_.size(), 0.0);
}

void CriticSet::SetScene(const PlanningScene& scene) {
  for (auto& critic : critics_) critic->SetScene(scene);
}

void CriticSet::SetMaxClearanceInflation(double meters) {
  for (auto& critic : critics_) critic->SetMaxClearanceInflation(meters);
}

void CriticSet::Score(const CriticData& data, bool record_contributions) {
  if (!data.clearance_inflation.empty() &&
      data.clearance_inflation.size() != static_cast<std::size_t>(data.horizon) + 1) {
    throw std::invalid_argument("CriticSet::Score: clearance_inflation has " +
                                std::to_string(data.clearance_inflation.size()) + " values, expected T + 1 = " +
                                std::to_string(data.horizon + 1));
  }
  if (record_contributions && before_.size() < static_cast<std::size_t>(data.num_samples)) {
    before_.resize(static_cast<std::size_t>(data.num_samples));
  }
  for (std::size_t i = 0; i < critics_.size(); ++i) {
    if (!record_contributions) {
      critics_[i]->Score(data);
      continue;
    }
    std::copy(data.costs.begin(), data.costs.begin() + data.num_samples, before_.begin());
    critics_[i]->Score(data);
    // Over the samples still finite: one +∞ sample would make every mean ∞ or NaN.
    double added = 0.0;
    int finite = 0;
    for (int k = 0; k < data.num_samples; ++k) {
      if (!std::isfinite(data.costs[k])) continue;
      added += static_cast<double>(data.costs[k]) - before_[static_cast<std::size_t>(k)];
      ++finite;
    }
    contributions_[i] = finite > 0 ? added / finite : 0.0;
  }
}

nlohmann::json CriticSet::ToJson() const {
  nlohmann::json list = nlohmann::json::array();
  for (const auto& critic : critics_) list.push_back(critic->ToJson());
  return {{"critics", list}};
}

}  // namespace terrafe::control
