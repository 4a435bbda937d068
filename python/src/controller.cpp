// terrafe.Controller: control::AdaptiveController (model + online adaptation + MPPI +
// contact recovery) with its diagnostics as a dict. Compiled only where the controller
// exists (python/CMakeLists.txt).

#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <pybind11/stl.h>

#include "arrays.h"
#include "bindings.h"
#include "terrafe/control/adaptive_controller.h"
#include "terrafe/control/controller_config.h"
#include "terrafe/core/error.h"
#include "terrafe/sim/world.h"

namespace terrafe::python {

py::dict AdaptSummaryDict(const adapt::AdaptSummary& s);  // adapt.cpp

namespace {

struct PyController {
  std::shared_ptr<const Model> model;
  std::unique_ptr<control::AdaptiveController> controller;
  // A route is set (set_goal, or set_scene with waypoints): without one MPPI has nothing to
  // drive to, and step() refuses instead of planning towards nowhere.
  bool has_goal = false;
};

py::object JsonToPython(const nlohmann::json& json) {
  return py::module_::import("json").attr("loads")(json.dump());
}

py::dict StepDict(const control::ControllerStepInfo& info) {
  py::dict d;
  d["command"] = FromArray(info.command.data(), kCommandDim);
  d["mode"] = control::ToString(info.mode);
  d["reason"] = std::string(info.reason);
  d["adapted"] = info.adapted;
  d["coefficients"] = FromArray(info.coefficients.data(), static_cast<py::ssize_t>(info.coefficients.size()));
  d["adaptation"] = info.adaptation ? py::object(AdaptSummaryDict(*info.adaptation)) : py::object(py::none());
  d["adaptation_error"] = std::string(info.adaptation_error);
  py::dict mppi;
  mppi["status"] = info.mppi.status == control::MppiStatus::kOk ? "ok" : "safe_stop";
  mppi["reason"] = std::string(info.mppi.reason);
  mppi["cost_min"] = info.mppi.cost_min;
  mppi["cost_mean"] = info.mppi.cost_mean;
  mppi["num_finite"] = info.mppi.num_finite;
  mppi["num_diverged"] = info.mppi.num_diverged;
  mppi["effective_sample_size"] = info.mppi.effective_sample_size;
  mppi["timings_ms"] = py::dict(py::arg("sample") = info.mppi.timings.sample_ms, py::arg("rollout") = info.mppi.timings.rollout_ms,
                                py::arg("cost") = info.mppi.timings.cost_ms, py::arg("update") = info.mppi.timings.update_ms,
                                py::arg("total") = info.mppi.timings.total_ms);
  d["mppi"] = mppi;
  d["timings_ms"] = py::dict(py::arg("adapt") = info.timings.adapt_ms, py::arg("recovery") = info.timings.recovery_ms,
                             py::arg("plan") = info.timings.plan_ms, py::arg("total") = info.timings.total_ms);
  d["brief"] = info.BriefReport();
  return d;
}

}  // namespace

py::array_t<double> TreesArray(const std::vector<Tree>& trees);               // sim.cpp
py::array_t<double> WaypointsArray(const std::vector<Waypoint>& waypoints);  // sim.cpp

void RegisterController(py::module_& m) {
  py::class_<PyController>(m, "Controller", R"doc(The adaptive controller (control::AdaptiveController): odometry in,
command out. A function encoder adapts its coefficients online from the robot's own
transitions (starting from the model's prior), MPPI plans through the rollout engine, and
the contact recovery backs off from obstacles.)doc")
      .def(py::init([](std::shared_ptr<const Model> model, const std::string& config_file, const std::string& config_yaml,
                       const py::object& prior) {
             RequireModel(model, "Controller");
             control::ControllerConfig config;
             if (!config_file.empty()) config = control::LoadControllerConfig(config_file);
             if (!config_yaml.empty()) config = control::ParseControllerConfig(config_yaml, "<config_yaml>", config);
             Eigen::VectorXd alpha;
             if (model->is_function_encoder()) alpha = prior.is_none() ? model->prior : model->Coefficients(prior);
             auto c = std::make_unique<PyController>();
             c->model = model;
             py::gil_scoped_release release;
             c->controller = std::make_unique<control::AdaptiveController>(model->bases, config, alpha);
             return c;
           }),
           py::arg("model"), py::arg("config_file") = "", py::arg("config_yaml") = "", py::arg("prior") = py::none(),
           R"doc(model: a Model. config_file: a controller YAML file (configs/); config_yaml: YAML text applied
on top (e.g. "controller: {batch_size: 128}"); defaults: the tuned closed-loop settings.
prior [k]: the starting α (default: the model's prior, else 1/k). Raises terrafe.InputError naming
file, line and key for an invalid config_file (or one that is not a regular file of at most 1 MiB),
terrafe.OptionsError for invalid config_yaml or a config/model mismatch, TypeError for model None.)doc")
      .def(
          "set_scene",
          [](PyController& self, const py::object& world, const py::object& trees, const py::object& waypoints) {
            control::PlanningScene scene;
            if (!world.is_none()) {
              const auto& w = *world.cast<std::shared_ptr<sim::World>>();
              scene.trees = w.trees();
              scene.waypoints = w.waypoints();
            }
            if (!trees.is_none()) {
              const auto a = trees.cast<CArray<double>>();
              CheckShape("trees", a, {-1, 3});
              scene.trees.clear();
              for (py::ssize_t i = 0; i < a.shape(0); ++i) scene.trees.push_back({a.at(i, 0), a.at(i, 1), a.at(i, 2)});
            }
            if (!waypoints.is_none()) {
              const auto a = waypoints.cast<CArray<double>>();
              CheckShape("waypoints", a, {-1, 3});
              scene.waypoints.clear();
              for (py::ssize_t i = 0; i < a.shape(0); ++i) scene.waypoints.push_back({a.at(i, 0), a.at(i, 1), a.at(i, 2)});
            }
            self.controller->SetScene(scene);
            self.has_goal = !scene.waypoints.empty();
          },
          py::arg("world") = py::none(), py::arg("trees") = py::none(), py::arg("waypoints") = py::none(),
          "The static world the critics see: a World's trees and waypoints, or trees [n, 3] / waypoints [m, 3] rows (x, y, radius), m.")
      .def(
          "set_goal",
          [](PyController& self, const CArray<double>& waypoints) {
            CheckShape("waypoints", waypoints, {-1, 3});
            if (waypoints.shape(0) < 1) throw py::value_error("waypoints: the route needs at least one waypoint, got none");
            std::vector<Waypoint> route;
            for (py::ssize_t i = 0; i < waypoints.shape(0); ++i) {
              route.push_back({waypoints.at(i, 0), waypoints.at(i, 1), waypoints.at(i, 2)});
            }
            self.controller->SetGoal(route);
            self.has_goal = true;
          },
          py::arg("waypoints"), "The route alone: waypoints [m, 3] rows (x, y, radius), m, m >= 1; back to the first.")
      .def("set_next_waypoint", [](PyController& self, int index) { self.controller->SetNextWaypoint(index); },
           py::arg("index"), "The waypoint the robot heads for now (e.g. Simulator.next_waypoint).")
      .def(
          "step",
          [](PyController& self, const CArray<double>& state, double time, int contact_side) {
            control::OdometrySample odometry;
            odometry.state = ToStateArray("state", state);
            if (contact_side < -1 || contact_side > 1) {
              throw py::value_error("contact_side = " + std::to_string(contact_side) +
                                    ": must be +1 (obstacle ahead), -1 (behind) or 0 (free)");
            }
            if (!self.has_goal) {
              throw Error("Controller.step: no goal to drive to: call set_goal(waypoints) or set_scene() with "
                          "waypoints first");
            }
            odometry.contact_side = contact_side;
            const control::ControllerStepInfo* info = nullptr;
            {
              py::gil_scoped_release release;
              info = &self.controller->Step(odometry, time);
            }
            return StepDict(*info);
          },
          py::arg("state"), py::arg("time"), py::arg("contact_side") = 0,
          R"doc(One control period. state [6]: [px, py, psi (unwrapped), vx, vy, wz] (world pose, body velocities);
time: the sample's stamp (s, increasing); contact_side: the bumper (+1 obstacle ahead, -1 behind, 0 free;
anything else is a ValueError). Needs a route first (set_goal, or set_scene with waypoints): raises
terrafe.Error without one.
Returns a dict: command [2] (v m/s, w rad/s, to apply for the next period), mode ("mppi" |
"recovery" | "safe_stop"), reason, adapted, coefficients [k], adaptation (dict or None),
adaptation_error, mppi (status, reason, cost_min, cost_mean, num_finite,
num_diverged, effective_sample_size, timings_ms), timings_ms (adapt, recovery, plan, total), brief.)doc")
      .def("reset", [](PyController& self) { self.controller->Reset(); },
           "Back to the state after construction: α = prior, empty plan, histories forgotten.")
      .def_property_readonly("coefficients", [](const PyController& self) {
        const auto c = self.controller->coefficients();
        return FromArray(c.data(), static_cast<py::ssize_t>(c.size()));
      }, "α the model rolls out with now [k] (empty for a NODE)")
      .def_property_readonly("dt_s", [](const PyController& self) { return self.controller->config().mppi.dt_s; },
                             "the control period (= MPPI step), s: call step() this often")
      .def_property_readonly("adapts", [](const PyController& self) { return self.controller->adapts(); })
      .def_property_readonly("config", [](const PyController& self) { return JsonToPython(self.controller->ToJson()); },
                             "the effective configuration as a dict")
      .def_property_readonly("config_yaml", [](const PyController& self) { return control::ToYaml(self.controller->config()); },
                             "the effective configuration as YAML (reads back to the same config)");
}

}  // namespace terrafe::python
