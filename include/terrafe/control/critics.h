#pragma once
// MPPI cost terms as Nav2-style critics. Each critic is built by name, configured from a
// JSON object, and adds its weighted cost for every sample into one shared float array
// costs[K]; samples are scored vectorised over K, looping over time.
//
// Config (CriticSet::FromJson):
//   {"critics": [{"name": "goal", "weight": 2.0},
//                {"name": "tree_clearance", "weight": 20, "collision_cost": 10000},
//                {"name": "speed", "enabled": false}, ...]}
// Every critic accepts "name", "weight" (>= 0) and "enabled" (bool) plus its own keys
// (below); an unknown critic name or key throws OptionsError naming it.
//
// Critics (per-step terms are averaged over the T steps, so weights do not scale with T):
//   goal              weight · remaining path length at the end of the rollout (m)
//   waypoint_progress weight · mean over t of the remaining path length (m): prefers
//                     getting ahead early. "Remaining path length" = distance to the
//                     rollout's current target waypoint + the lengths of the legs after it;
//                     a rollout that passes within a waypoint's radius targets the next.
//                     Distances are geodesic by default: read from a grid distance field
//                     (Dijkstra, 16-connected) around the trees grown by half the footprint
//                     width + inflation_m, whose cells cost obstacle_factor times as much to
//                     cross, so that a rollout behind a tree sees the way round it.
//                     Keys (both): geodesic (true; false: straight lines),
//                     grid_resolution_m (0.2, >= 0.05), inflation_m (0.2), obstacle_factor (4, >= 1).
//                     A field of more than 4 M cells over the scene is refused by SetScene
//                     (OptionsError naming grid_resolution_m), as is one that does not fit in memory.
//   tree_clearance    clearance = the exact distance from the footprint rectangle (at the
//                     rollout's pose and heading) to the nearer of the two trees nearest
//                     its centre; margin(t) = margin_m + margin_per_speed_s · |v_t| (sliding
//                     on low grip needs more room at speed). Cost:
//                       collision_cost · (n_contact + T − t_first + 1) / 2T
//                       + weight · mean_t max(0, margin(t) − clearance)² over steps without contact,
//                     where n_contact counts the steps in contact and t_first (1-based) is the
//                     first: a robot stops dead at a contact, so an earlier hit costs more,
//                     and when it already touches a tree, leaving contact sooner costs less.
//                     Keys: collision_cost (1e4), margin_m (0.5), margin_per_speed_s (0.3),
//                     resolution_m (0.1, >= 0.01; a field of more than 16.8 M cells over the
//                     trees, or one that does not fit in memory, is refused by SetScene).
//                     Uncertainty (uncertainty.h): with CriticData::clearance_inflation,
//                     margin(t) also gains clearance_inflation[t] (c·σ_t, the predicted
//                     position spread; capped at SetMaxClearanceInflation's value, which
//                     also grows the distance field's reach). Contact stays geometric.
//   speed             weight · mean_t (vx − target_speed_mps)². Keys: target_speed_mps (2.0).
//   limits            weight · mean_t [max(0,|vy|−max_lateral_mps)² + max(0,−vx)² +
//                     max(0,|wz|−max_yaw_rate_radps)²]. Keys: max_lateral_mps (0.3),
//                     max_yaw_rate_radps (1.0).
//   smoothness        weight · mean_t Σ_c ((u_t,c − u_{t−1},c)/dt)², u_{−1} = the last
//                     command applied.
//
// Non-finite input: a sample with any non-finite state at t = 1..T (or, for smoothness,
// a non-finite control) costs +∞ in every critic, and a term too large for a float
// (e.g. states of 1e30) is +∞ as well; no critic turns a NaN or an out-of-range
// coordinate into a grid index. Costs are never NaN.

#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "terrafe/core/types.h"
#include "terrafe/core/planning_geometry.h"

namespace terrafe::control {

// The static part of the planning problem: set once per world (may allocate).
struct PlanningScene {
  std::vector<Waypoint> waypoints;  // visited in order
  std::vector<Tree> trees;
  double footprint_length_m = 1.52;  // collision rectangle centred on the robot, along its heading
  double footprint_width_m = 1.38;
};

// What a critic scores (flat row-major float arrays, see rollout_model.h). Not owning.
struct CriticData {
  std::span<const float> states;    // [K][T+1][6]
  std::span<const float> controls;  // [K][T][2]
  std::span<float> costs;           // [K], critics add into it
  int num_samples = 0;              // K
  int horizon = 0;                  // T
  float dt = 0.1f;                  // s
  CommandArray previous_command{};  // applied before controls[k][0]
  int next_waypoint = 0;            // index of the waypoint the robot is heading for
  // [T+1], m: how much more room step t wants from obstacles because the predicted
  // position is uncertain (uncertainty.h: c·σ_t); empty: none (the mean-only planner).
  std::span<const double> clearance_inflation;
};

class Critic {
 public:
  virtual ~Critic() = default;

  virtual std::string name() const = 0;
  // Reads "weight", "enabled" and the critic's own keys; throws OptionsError naming any
  // unknown key or invalid value.
  void Initialize(const nlohmann::json& config);
  virtual void SetScene(const PlanningScene& /*scene*/) {}
  // The largest CriticData::clearance_inflation a critic will be given (m, >= 0; 0: none),
  // for critics that size a field by their margins. May allocate.
  virtual void SetMaxClearanceInflation(double /*meters*/) {}
  // Adds weight · term into data.costs; does nothing when disabled. Must not allocate.
  void Score(const CriticData& data) const {
    if (enabled_ && weight_ != 0.0f) DoScore(data);
  }

  float weight() const { return weight_; }
  bool enabled() const { return enabled_; }
  // The effective config (for writing next to results).
  nlohmann::json ToJson() const;

 protected:
  // Consumes the critic's own keys from *config (erasing them); leftovers are rejected.
  virtual void DoInitialize(nlohmann::json* /*config*/) {}
  virtual void DoToJson(nlohmann::json* /*out*/) const {}
  virtual void DoScore(const CriticData& data) const = 0;

  float weight_ = 1.0f;
  bool enabled_ = true;
};

// Names MakeCritic accepts.
const std::vector<std::string>& CriticNames();
// A default-configured critic; throws OptionsError "unknown critic 'x'; known: ...".
std::unique_ptr<Critic> MakeCritic(std::string_view name);

// An ordered list of critics scored into one cost array.
class CriticSet {
 public:
  CriticSet() = default;
  // {"critics": [...]} as above; throws OptionsError.
  static CriticSet FromJson(const nlohmann::json& config);
  // The configuration terrafe navigate uses unless told otherwise.
  static nlohmann::json DefaultConfig();

  void Add(std::unique_ptr<Critic> critic);
  void SetScene(const PlanningScene& scene);
  void SetMaxClearanceInflation(double meters);
  // Scores every enabled critic. With record_contributions, also stores each critic's
  // mean added cost over the samples whose cost stays finite (contributions()); the
  // first recording Score for K samples allocates a [K] scratch, later calls nothing.
  void Score(const CriticData& data, bool record_contributions = false);

  std::size_t size() const { return critics_.size(); }
  const Critic& critic(std::size_t i) const { return *critics_[i]; }
  std::span<const double> contributions() const { return contributions_; }
  nlohmann::json ToJson() const;

 private:
  std::vector<std::unique_ptr<Critic>> critics_;
  std::vector<double> contributions_;
  std::vector<float> before_;  // [K] costs before a critic, when recording contributions
};

}  // namespace terrafe::control
