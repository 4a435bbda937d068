#include "terrafe/experiments/oracle_rollout.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>
#include <utility>

#include "terrafe/core/se2.h"

namespace terrafe::experiments {

OracleRollout::OracleRollout(const sim::Simulator& simulator, int num_threads, double physics_dt_s)
    : model_(simulator.model().params()),
      world_(simulator.shared_world()),
      physics_dt_(physics_dt_s > 0.0 ? physics_dt_s : simulator.physics_dt()),
      num_threads_(std::max(1, num_threads)),
      pool_(std::make_shared<ThreadPool>(num_threads_)),
      vehicle_state_(simulator.vehicle_state()) {}

OracleRollout::OracleRollout(const sim::Simulator& simulator, std::shared_ptr<ThreadPool> pool, double physics_dt_s)
    : model_(simulator.model().params()),
      world_(simulator.shared_world()),
      physics_dt_(physics_dt_s > 0.0 ? physics_dt_s : simulator.physics_dt()),
      num_threads_(pool != nullptr ? pool->num_threads() : 0),
      pool_(std::move(pool)),
      vehicle_state_(simulator.vehicle_state()) {
  if (pool_ == nullptr) throw std::invalid_argument("OracleRollout: the shared thread pool is null");
}

OracleRollout::~OracleRollout() = default;

void OracleRollout::RolloutRange(int begin, int end, const sim::VehicleState& start, std::span<const float> controls,
                                 int horizon, float dt, std::span<float> states) const {
  const std::size_t traj = static_cast<std::size_t>(horizon + 1) * kStateDim;
  const int substeps = std::max(1, static_cast<int>(std::lround(dt / physics_dt_)));
  const auto& map = world_->terrain();
  for (int k = begin; k < end; ++k) {
    sim::VehicleState vs = start;
    float* s = states.data() + k * traj;
    const float* u = controls.data() + static_cast<std::size_t>(k) * horizon * kCommandDim;
    const StateArray x0 = vs.body.ToArray();
    for (int i = 0; i < kStateDim; ++i) s[i] = static_cast<float>(x0[i]);
    for (int t = 0; t < horizon; ++t) {
      const Command command{u[2 * t], u[2 * t + 1]};
      for (int n = 0; n < substeps; ++n) {
        std::array<const sim::TerrainParams*, sim::kNumWheels> terrain{};
        const Pose2 pose{vs.body.px, vs.body.py, vs.body.psi};
        for (int w = 0; w < sim::kNumWheels; ++w) {
          const Vec2 p = Rotate(model_.WheelPosition(w), pose.psi);
          terrain[w] = &map.ParamsAt(pose.x + p.x, pose.y + p.y);
        }
        model_.Step(&vs, command, terrain, physics_dt_);
      }
      const StateArray x = vs.body.ToArray();
      for (int i = 0; i < kStateDim; ++i) s[(t + 1) * kStateDim + i] = static_cast<float>(x[i]);
    }
  }
}

void OracleRollout::DoRollout(const StateArray& x0, std::span<const float> controls, int num_samples, int horizon,
                              float dt, std::span<float> states, std::span<const double> /*coefficients*/) {
  sim::VehicleState start = vehicle_state_;
  if (!have_state_) start = model_.MakeState(State::FromArray(x0));
  start.body = State::FromArray(x0);
  const int threads = std::min(num_threads_, num_samples);
  if (threads <= 1) {
    RolloutRange(0, num_samples, start, controls, horizon, dt, states);
    return;
  }
  // One contiguous block of samples per thread of the pool.
  const int chunk = (num_samples + threads - 1) / threads;
  pool_->ParallelFor(threads, [&](int i) {
    const int begin = i * chunk, end = std::min(num_samples, begin + chunk);
    if (begin < end) RolloutRange(begin, end, start, controls, horizon, dt, states);
  });
}

}  // namespace terrafe::experiments
