// Driving logs as numpy arrays: the rows of a run folder, and its body-frame transitions.

#include <string>
#include <vector>

#include <pybind11/stl.h>

#include "arrays.h"
#include "bindings.h"
#include "terrafe/data/log_io.h"
#include "terrafe/data/preprocess.h"

namespace terrafe::python {

void RegisterData(py::module_& m) {
  m.def(
      "read_log",
      [](const std::string& run_dir) {
        DrivingLog log;
        {
          py::gil_scoped_release release;
          log = data::ReadDrivingLog(run_dir);
        }
        py::array_t<double> odom({static_cast<py::ssize_t>(log.odom.size()), py::ssize_t{8}});
        auto o = odom.mutable_unchecked<2>();
        for (std::size_t i = 0; i < log.odom.size(); ++i) {
          const auto& r = log.odom[i];
          const double row[8] = {r.record_time, r.stamp, r.x, r.y, r.yaw, r.vx, r.vy, r.wz};
          for (int c = 0; c < 8; ++c) o(i, c) = row[c];
        }
        py::array_t<double> commands({static_cast<py::ssize_t>(log.commands.size()), py::ssize_t{7}});
        auto u = commands.mutable_unchecked<2>();
        for (std::size_t i = 0; i < log.commands.size(); ++i) {
          const auto& r = log.commands[i];
          const double row[7] = {r.time, r.linear_x, r.linear_y, r.linear_z, r.angular_x, r.angular_y, r.angular_z};
          for (int c = 0; c < 7; ++c) u(i, c) = row[c];
        }
        py::dict out;
        out["name"] = log.name;
        out["odom"] = odom;
        out["odom_columns"] = std::vector<std::string>{"Time", "time", "xPos", "yPos", "yaw", "xVel", "yVel", "zAngVel"};
        out["cmd_vel"] = commands;
        out["cmd_vel_columns"] = std::vector<std::string>{"Time",      "linear.x",  "linear.y", "linear.z",
                                                          "angular.x", "angular.y", "angular.z"};
        std::vector<double> trigger_times;
        std::vector<std::string> trigger_scenes;
        for (const auto& t : log.triggers) {
          trigger_times.push_back(t.time);
          trigger_scenes.push_back(t.scene);
        }
        out["trigger_times"] = FromArray(trigger_times.data(), static_cast<py::ssize_t>(trigger_times.size()));
        out["trigger_scenes"] = trigger_scenes;
        return out;
      },
      py::arg("run_dir"),
      R"doc(Reads a run folder as logged (data::ReadDrivingLog): a dict with
  odom [n, 8] float64 (columns odom_columns: Time, time, xPos, yPos, yaw, xVel, yVel, zAngVel; s, m, rad, m/s, rad/s),
  cmd_vel [m, 7] float64 (columns cmd_vel_columns), trigger_times [t] (s), trigger_scenes (list of str), name.
Raises terrafe.InputError naming the file, line and field of bad content.)doc");

  m.def(
      "read_transitions",
      [](const std::string& run_dir, const std::string& scene, double target_rate_hz) {
        std::vector<data::TransitionSet> sets;
        {
          py::gil_scoped_release release;
          data::PreprocessOptions options;
          options.scene = scene;
          options.target_rate_hz = target_rate_hz;
          sets = data::BuildTransitionSets(data::ReadDrivingLog(run_dir), options);
        }
        py::list out;
        for (const auto& set : sets) {
          const auto n = static_cast<py::ssize_t>(set.size());
          py::array_t<double> time(n), dt(n);
          py::array_t<double> states({n, py::ssize_t{kStateDim}}), deltas({n, py::ssize_t{kStateDim}});
          py::array_t<double> commands({n, py::ssize_t{kCommandDim}});
          for (py::ssize_t i = 0; i < n; ++i) {
            const auto& t = set.transitions[static_cast<std::size_t>(i)];
            time.mutable_at(i) = t.time;
            dt.mutable_at(i) = t.dt;
            for (int c = 0; c < kStateDim; ++c) {
              states.mutable_at(i, c) = t.state[c];
              deltas.mutable_at(i, c) = t.delta[c];
            }
            commands.mutable_at(i, 0) = t.command[kVCmd];
            commands.mutable_at(i, 1) = t.command[kWCmd];
          }
          py::dict d;
          d["source"] = set.source;
          d["scene"] = set.scene;
          d["time"] = time;
          d["states"] = states;
          d["commands"] = commands;
          d["dt"] = dt;
          d["deltas"] = deltas;
          out.append(d);
        }
        return out;
      },
      py::arg("run_dir"), py::arg("scene") = "", py::arg("target_rate_hz") = 10.0,
      R"doc(The body-frame transitions of a run folder (data::BuildTransitionSets with default cleaning, ~10 Hz):
a list with one dict per segment: source, scene, time [n] (s), states x_t [n, 6] (unwrapped yaw),
commands u_t [n, 2], dt [n] (s), deltas dx [n, 6] (model frame) — the inputs and targets of
Model.predict / Model.fit_coefficients. `scene` labels a log without triggers.csv.)doc");
}

}  // namespace terrafe::python
