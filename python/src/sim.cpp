// The simulator: worlds (terrain map, trees, waypoints), Simulator (reset, step) and
// data collection into a log folder.

#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include <pybind11/stl.h>

#include "arrays.h"
#include "bindings.h"
#include "terrafe/data/log_io.h"
#include "terrafe/sim/collect.h"
#include "terrafe/sim/simulator.h"
#include "terrafe/sim/world.h"

namespace terrafe::python {
namespace {

// Held mutable for pybind11's holder; immutable through its interface.
using WorldPtr = std::shared_ptr<sim::World>;

// [n, 3] rows (x, y, radius) -> trees or waypoints.
template <typename T>
std::vector<T> ToCircles(const char* name, const py::object& rows) {
  std::vector<T> out;
  if (rows.is_none()) return out;
  const auto a = rows.cast<CArray<double>>();
  CheckShape(name, a, {-1, 3});
  for (py::ssize_t i = 0; i < a.shape(0); ++i) out.push_back({a.at(i, 0), a.at(i, 1), a.at(i, 2)});
  return out;
}

template <typename T>
py::array_t<double> FromCircles(const std::vector<T>& circles) {
  py::array_t<double> out({static_cast<py::ssize_t>(circles.size()), py::ssize_t{3}});
  auto view = out.mutable_unchecked<2>();
  for (std::size_t i = 0; i < circles.size(); ++i) {
    view(i, 0) = circles[i].x;
    view(i, 1) = circles[i].y;
    view(i, 2) = circles[i].radius;
  }
  return out;
}

py::array_t<double> FromState(const State& s) {
  const StateArray a = s.ToArray();
  return FromArray(a.data(), kStateDim);
}

}  // namespace

py::array_t<double> TreesArray(const std::vector<Tree>& trees) { return FromCircles(trees); }
py::array_t<double> WaypointsArray(const std::vector<Waypoint>& waypoints) { return FromCircles(waypoints); }

void RegisterSim(py::module_& m) {
  py::class_<sim::World, WorldPtr>(m, "World", "Terrain map, trees and waypoints (world frame, m). Immutable.")
      .def(py::init([](const std::string& terrain, const py::object& trees, const py::object& waypoints) {
             return std::make_shared<sim::World>(sim::TerrainMap::Uniform(terrain), ToCircles<Tree>("trees", trees),
                                                       ToCircles<Waypoint>("waypoints", waypoints));
           }),
           py::arg("terrain") = "scene0", py::arg("trees") = py::none(), py::arg("waypoints") = py::none(),
           R"doc(The whole plane is library terrain `terrain` ("scene0" pavement .. "scene1" ice, "ice", "pavement");
trees [n, 3] and waypoints [m, 3] as rows (x, y, radius), m.)doc")
      .def_property_readonly("trees", [](const sim::World& w) { return FromCircles(w.trees()); }, "[n, 3] (x, y, radius), m")
      .def_property_readonly("waypoints", [](const sim::World& w) { return FromCircles(w.waypoints()); },
                             "[m, 3] (x, y, radius), m; visited in order")
      .def("terrain_at", [](const sim::World& w, double x, double y) { return w.terrain().NameAt(x, y); }, py::arg("x"),
           py::arg("y"), "Name of the terrain at (x, y).");

  m.def(
      "forest_world",
      [](std::uint64_t seed, const std::string& terrain, int num_trees, std::pair<double, double> goal, double goal_radius_m,
         double min_gap_m) {
        sim::ForestOptions options;
        options.seed = seed;
        options.num_trees = num_trees;
        options.goal = {goal.first, goal.second};
        options.goal_radius_m = goal_radius_m;
        options.min_gap_m = min_gap_m;
        return std::make_shared<sim::World>(sim::MakeForestWorld(options, sim::TerrainMap::Uniform(terrain)));
      },
      py::arg("seed") = 0, py::arg("terrain") = "scene1", py::arg("num_trees") = 60, py::arg("goal") = std::pair{50.0, 0.0},
      py::arg("goal_radius_m") = 2.0, py::arg("min_gap_m") = 2.5,
      R"doc(A seeded random forest (sim::MakeForestWorld): trees in x [5, 45] m, y [-15, 15] m, clear of the
start (0, 0) and the goal, which is the one waypoint; the whole plane is `terrain`.)doc");

  py::class_<sim::Simulator>(m, "Simulator", R"doc(The skid-steer vehicle simulated at a fixed physics step in a World
(sim::Simulator): per-wheel tire forces on the terrain under each wheel, tree collisions
(the robot stops dead), waypoint progress. Deterministic.)doc")
      .def(py::init([](const py::object& world, const std::string& terrain, double physics_dt_s, bool stop_on_collision) {
             sim::SimulatorOptions options;
             options.physics_dt_s = physics_dt_s;
             options.stop_on_collision = stop_on_collision;
             if (!world.is_none()) return sim::Simulator(options, world.cast<WorldPtr>());
             return sim::Simulator(options, std::make_shared<const sim::World>(sim::TerrainMap::Uniform(terrain)));
           }),
           py::arg("world") = py::none(), py::arg("terrain") = "scene0", py::arg("physics_dt_s") = 0.002,
           py::arg("stop_on_collision") = true,
           "world: a World (default: the whole plane `terrain`, no trees); physics_dt_s in (0, 0.005] s.")
      .def(
          "reset",
          [](sim::Simulator& self, const py::object& state, double time) {
            const State s = state.is_none() ? State{} : State::FromArray(ToStateArray("state", state.cast<CArray<double>>()));
            self.Reset(s, time);
          },
          py::arg("state") = py::none(), py::arg("time") = 0.0,
          "Restarts at state [6] (default: at rest at the origin facing +x) at `time` s; clears collisions and progress.")
      .def(
          "step",
          [](sim::Simulator& self, const CArray<double>& command, double duration) {
            const Command u = Command::FromArray(ToCommandArray("command", command));
            {
              py::gil_scoped_release release;
              self.Step(u, duration);
            }
            return FromState(self.state());
          },
          py::arg("command"), py::arg("duration"),
          "Holds command [2] (v m/s, w rad/s) for `duration` s (whole physics steps). Returns the state [6].")
      .def_property_readonly("state", [](const sim::Simulator& self) { return FromState(self.state()); },
                             "[px, py, psi, vx, vy, wz]: world pose (psi unwrapped), body velocities")
      .def_property_readonly("time", &sim::Simulator::time, "s")
      .def_property_readonly("terrain_name", &sim::Simulator::terrain_name, "terrain under the robot's centre")
      .def_property_readonly("in_contact", &sim::Simulator::in_contact, "footprint touching a tree")
      .def_property_readonly(
          "contact_side",
          [](const sim::Simulator& self) {
            // The bumper signal the controller takes, as terrafe navigate derives it.
            // TODO(sim): one sim::Simulator::ContactSide() for navigation and the bindings.
            if (!self.in_contact()) return 0;
            const State& x = self.state();
            const auto& v = self.options().vehicle;
            const int tree = self.world().FindCollision({x.px, x.py, x.psi}, v.footprint_length_m, v.footprint_width_m, 0.1);
            if (tree < 0) return 1;
            const auto& t = self.world().trees()[static_cast<std::size_t>(tree)];
            return std::cos(x.psi) * (t.x - x.px) + std::sin(x.psi) * (t.y - x.py) >= 0.0 ? 1 : -1;
          },
          "the bumper: +1 touching a tree ahead of the robot's centre, -1 behind, 0 free")
      .def_property_readonly("next_waypoint", &sim::Simulator::next_waypoint,
                             "index of the waypoint to reach next (= number of waypoints when done)")
      .def_property_readonly("energy", &sim::Simulator::energy, "kinetic energy, J")
      .def_property_readonly("world", [](const sim::Simulator& self) { return std::const_pointer_cast<sim::World>(self.shared_world()); })
      .def_property_readonly(
          "collisions",
          [](const sim::Simulator& self) {
            const auto& c = self.collisions();
            py::array_t<double> out({static_cast<py::ssize_t>(c.size()), py::ssize_t{6}});
            auto view = out.mutable_unchecked<2>();
            for (std::size_t i = 0; i < c.size(); ++i) {
              view(i, 0) = c[i].time;
              view(i, 1) = c[i].x;
              view(i, 2) = c[i].y;
              view(i, 3) = c[i].psi;
              view(i, 4) = c[i].speed;
              view(i, 5) = c[i].tree;
            }
            return out;
          },
          "one row per contact episode: [time s, x, y, psi, speed m/s, tree index]");

  m.def(
      "collect",
      [](const std::string& out_dir, const std::string& scene, double duration_s, std::uint64_t seed, double odom_rate_hz,
         double excitation, double max_speed_mps) {
        sim::CollectOptions options;
        options.scene = scene;
        options.duration_s = duration_s;
        options.seed = seed;
        options.odom_rate_hz = odom_rate_hz;
        options.excitation = excitation;
        options.max_speed_mps = max_speed_mps;
        py::gil_scoped_release release;
        const DrivingLog log = sim::CollectDrivingLog(options);
        data::WriteDrivingLog(out_dir, log);
        return log.odom.size();
      },
      py::arg("out_dir"), py::arg("scene") = "scene0", py::arg("duration_s") = 60.0, py::arg("seed") = 0,
      py::arg("odom_rate_hz") = 50.0, py::arg("excitation") = 1.0, py::arg("max_speed_mps") = 5.0,
      R"doc(Drives the simulator on `scene` with the random data-collection driver for duration_s (s) and
writes the run folder out_dir (odom.csv, cmd_vel.csv), as `terrafe collect`. Returns the odometry rows written.)doc");
}

}  // namespace terrafe::python
