#include "terrafe/control/critics.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <utility>

#include "terrafe/core/error.h"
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
const auto kPositive = [](double v) { return v > 0.0; };

inline const float* StateAt(const CriticData& d, int k, int t) {
  return d.states.data() + (static_cast<std::size_t>(k) * (d.horizon + 1) + t) * kStateDim;
}

// Remaining path length along the waypoints from a position, with the target advancing
// past each waypoint whose radius the rollout enters (shared by goal and progress).
class PathCritic : public Critic {
 public:
  void SetScene(const PlanningScene& scene) override {
    waypoints_ = scene.waypoints;
    // legs_after_[i]: length of the path from waypoint i to the last one.
    legs_after_.assign(waypoints_.size() + 1, 0.0);
    for (int i = static_cast<int>(waypoints_.size()) - 2; i >= 0; --i) {
      legs_after_[i] = legs_after_[i + 1] + std::hypot(waypoints_[i + 1].x - waypoints_[i].x,
                                                         waypoints_[i + 1].y - waypoints_[i].y);
    }
  }

 protected:
  // Calls visit(t, remaining) for t = 1..T of sample k.
  template <typename Visit>
  void Walk(const CriticData& d, int k, Visit&& visit) const {
    const int n = static_cast<int>(waypoints_.size());
    int target = std::clamp(d.next_waypoint, 0, n);
    for (int t = 1; t <= d.horizon; ++t) {
      const float* s = StateAt(d, k, t);
      double remaining = 0.0;
      while (target < n) {
        const double dist = std::hypot(s[kPx] - waypoints_[target].x, s[kPy] - waypoints_[target].y);
        if (dist <= waypoints_[target].radius) {
          ++target;
          continue;
        }
        remaining = dist + legs_after_[target];
        break;
      }
      visit(t, remaining);
    }
  }

  std::vector<sim::Waypoint> waypoints_;
  std::vector<double> legs_after_;
};

class GoalCritic final : public PathCritic {
 public:
  std::string name() const override { return "goal"; }

 protected:
  void DoScore(const CriticData& d) const override {
    for (int k = 0; k < d.num_samples; ++k) {
      double last = 0.0;
      Walk(d, k, [&](int, double remaining) { last = remaining; });
      d.costs[k] += static_cast<float>(weight_ * last);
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
      Walk(d, k, [&](int, double remaining) { sum += remaining; });
      d.costs[k] += static_cast<float>(weight_ * sum / d.horizon);
    }
  }
};

class TreeClearanceCritic final : public Critic {
 public:
  std::string name() const override { return "tree_clearance"; }

  void SetScene(const PlanningScene& scene) override {
    trees_ = scene.trees;
    length_ = scene.footprint_length_m;
    width_ = scene.footprint_width_m;
    circumradius_ = 0.5 * std::hypot(length_, width_);
    half_width_ = 0.5 * width_;
    // A distance field to the nearest tree surface (and which tree), over the trees'
    // bounding box grown by the largest distance that still costs anything.
    field_.clear();
    nearest_.clear();
    nx_ = ny_ = 0;
    if (trees_.empty()) return;
    const double reach = circumradius_ + margin_ + 2.0 * resolution_;
    double x0 = trees_[0].x, x1 = x0, y0 = trees_[0].y, y1 = y0;
    for (const auto& t : trees_) {
      x0 = std::min(x0, t.x - t.radius);
      x1 = std::max(x1, t.x + t.radius);
      y0 = std::min(y0, t.y - t.radius);
      y1 = std::max(y1, t.y + t.radius);
    }
    x0_ = x0 - reach;
    y0_ = y0 - reach;
    nx_ = static_cast<int>(std::ceil((x1 + reach - x0_) / resolution_)) + 1;
    ny_ = static_cast<int>(std::ceil((y1 + reach - y0_) / resolution_)) + 1;
    field_.assign(static_cast<std::size_t>(nx_) * ny_, std::numeric_limits<float>::max());
    nearest_.assign(field_.size(), -1);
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
            field_[c] = d;
            nearest_[c] = i;
          }
        }
      }
    }
  }

 protected:
  void DoInitialize(nlohmann::json* config) override {
    collision_cost_ = TakeNumber(config, name(), "collision_cost", collision_cost_, kNonNegative, "must be >= 0");
    margin_ = TakeNumber(config, name(), "margin_m", margin_, kNonNegative, "must be >= 0");
    resolution_ = TakeNumber(config, name(), "resolution_m", resolution_, kPositive, "must be > 0");
  }
  void DoToJson(nlohmann::json* out) const override {
    (*out)["collision_cost"] = collision_cost_;
    (*out)["margin_m"] = margin_;
    (*out)["resolution_m"] = resolution_;
  }
  void DoScore(const CriticData& d) const override {
    if (field_.empty()) return;
    for (int k = 0; k < d.num_samples; ++k) {
      double sum = 0.0;
      int colliding_steps = 0;
      for (int t = 1; t <= d.horizon; ++t) {
        const float* s = StateAt(d, k, t);
        if (!std::isfinite(s[kPx]) || !std::isfinite(s[kPy])) continue;
        // Bilinear in the distance field (smooth cost); the cell's corner tree for contact.
        const double gx = (s[kPx] - x0_) / resolution_, gy = (s[kPy] - y0_) / resolution_;
        if (gx < 0.0 || gy < 0.0 || gx >= nx_ - 1 || gy >= ny_ - 1) continue;
        const int ix = static_cast<int>(gx), iy = static_cast<int>(gy);
        const double fx = gx - ix, fy = gy - iy;
        const std::size_t c = static_cast<std::size_t>(iy) * nx_ + ix;
        const double f00 = field_[c], f10 = field_[c + 1], f01 = field_[c + nx_], f11 = field_[c + nx_ + 1];
        if (f00 > 1e30 || f10 > 1e30 || f01 > 1e30 || f11 > 1e30) continue;  // beyond every tree's reach
        const double surface = (1 - fy) * ((1 - fx) * f00 + fx * f10) + fy * ((1 - fx) * f01 + fx * f11);
        const double clearance = surface - half_width_;
        if (surface < circumradius_ && nearest_[c] >= 0) {
          const auto& tree = trees_[nearest_[c]];
          if (sim::FootprintIntersectsCircle(Pose2{s[kPx], s[kPy], s[kPsi]}, length_, width_, tree.x, tree.y,
                                             tree.radius)) {
            ++colliding_steps;
            continue;
          }
        }
        if (clearance < margin_) {
          const double short_by = margin_ - clearance;
          sum += short_by * short_by;
        }
      }
      // Proportional to the time spent in contact: equal for all samples would give no
      // direction when the robot already touches a tree; backing out then costs less.
      d.costs[k] += static_cast<float>(collision_cost_ * colliding_steps / d.horizon + weight_ * sum / d.horizon);
    }
  }

 private:
  double collision_cost_ = 1e4;
  double margin_ = 0.8;
  double resolution_ = 0.1;
  std::vector<sim::Tree> trees_;
  double length_ = 1.52, width_ = 1.38, circumradius_ = 1.03, half_width_ = 0.69;
  double x0_ = 0.0, y0_ = 0.0;
  int nx_ = 0, ny_ = 0;
  std::vector<float> field_;
  std::vector<int> nearest_;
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
      for (int t = 1; t <= d.horizon; ++t) {
        const double e = StateAt(d, k, t)[kVx] - target_;
        sum += e * e;
      }
      d.costs[k] += static_cast<float>(weight_ * sum / d.horizon);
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
      for (int t = 1; t <= d.horizon; ++t) {
        const float* s = StateAt(d, k, t);
        const double lateral = std::max(0.0, std::abs(static_cast<double>(s[kVy])) - max_lateral_);
        const double reverse = std::max(0.0, -static_cast<double>(s[kVx]));
        const double yaw = std::max(0.0, std::abs(static_cast<double>(s[kWz])) - max_yaw_rate_);
        sum += lateral * lateral + reverse * reverse + yaw * yaw;
      }
      d.costs[k] += static_cast<float>(weight_ * sum / d.horizon);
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
      for (int t = 0; t < d.horizon; ++t) {
        const double dv = (u[2 * t] - prev_v) * inv_dt, dw = (u[2 * t + 1] - prev_w) * inv_dt;
        sum += dv * dv + dw * dw;
        prev_v = u[2 * t];
        prev_w = u[2 * t + 1];
      }
      d.costs[k] += static_cast<float>(weight_ * sum / d.horizon);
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
  weight_ = static_cast<float>(TakeNumber(&rest, name(), "weight", weight_, kNonNegative, "must be >= 0"));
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
  return nlohmann::json::parse(R"({"critics": [
    {"name": "goal", "weight": 3.0},
    {"name": "waypoint_progress", "weight": 2.0},
    {"name": "tree_clearance", "weight": 10.0, "collision_cost": 10000.0, "margin_m": 0.8},
    {"name": "speed", "weight": 1.0, "target_speed_mps": 2.0},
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

void CriticSet::Score(const CriticData& data, bool record_contributions) {
  for (std::size_t i = 0; i < critics_.size(); ++i) {
    if (!record_contributions) {
      critics_[i]->Score(data);
      continue;
    }
    double before = 0.0, after = 0.0;
    for (int k = 0; k < data.num_samples; ++k) before += data.costs[k];
    critics_[i]->Score(data);
    for (int k = 0; k < data.num_samples; ++k) after += data.costs[k];
    contributions_[i] = (after - before) / std::max(1, data.num_samples);
  }
}

nlohmann::json CriticSet::ToJson() const {
  nlohmann::json list = nlohmann::json::array();
  for (const auto& critic : critics_) list.push_back(critic->ToJson());
  return {{"critics", list}};
}

}  // namespace terrafe::control
