// Rollouts: the oneDNN RolloutEngine (predict_increments, rollout), the Eigen reference
// rollout and the kinematic unicycle, all on numpy arrays.

#include <cmath>
#include <memory>
#include <mutex>
#include <span>
#include <string>
#include <vector>

#include "arrays.h"
#include "bindings.h"
#include "terrafe/control/rollout_engine.h"
#include "terrafe/control/rollout_models.h"

namespace terrafe::python {
namespace {

// controls [K, T, 2] float32 -> states [K, T+1, 6] float32 through any RolloutModel.
py::array_t<float> RolloutArrays(control::RolloutModel& model, const CArray<double>& x0, const CArray<float>& controls,
                                 double dt) {
  const StateArray start = ToStateArray("x0", x0);
  CheckShape("controls", controls, {-1, -1, kCommandDim});
  const py::ssize_t k = controls.shape(0), t = controls.shape(1);
  if (k < 1 || t < 1) throw py::value_error("controls: needs K >= 1 samples and T >= 1 steps, got " + ActualShape(controls));
  // A NaN or infinite control has no meaning to roll out (the reference rollout would read
  // it as 0, the engine would carry it into the states): refused, naming the entry.
  for (int i = 0; i < kStateDim; ++i) {
    if (!std::isfinite(start[i])) throw py::value_error("x0[" + std::to_string(i) + "] is not finite");
  }
  const float* u = controls.data();
  for (py::ssize_t i = 0; i < controls.size(); ++i) {
    if (std::isfinite(u[i])) continue;
    const py::ssize_t sample = i / (t * kCommandDim), step = (i / kCommandDim) % t, column = i % kCommandDim;
    throw py::value_error("controls[" + std::to_string(sample) + ", " + std::to_string(step) + ", " +
                          std::to_string(column) + "] is not finite");
  }
  py::array_t<float> states({k, t + 1, static_cast<py::ssize_t>(kStateDim)});
  std::span<const float> in(controls.data(), static_cast<std::size_t>(controls.size()));
  std::span<float> out(states.mutable_data(), static_cast<std::size_t>(states.size()));
  py::gil_scoped_release release;
  model.Rollout(start, in, static_cast<int>(k), static_cast<int>(t), static_cast<float>(dt), out);
  return states;
}

std::vector<double> ToStd(const Eigen::VectorXd& v) { return {v.data(), v.data() + v.size()}; }

// One engine per object; Rollout() must not run twice at once, so calls are serialised
// (the GIL is released while they run).
struct PyEngine {
  std::shared_ptr<const Model> model;
  std::unique_ptr<control::NeuralRolloutEngine> engine;
  std::mutex mutex;

  void SetCoefficients(const py::object& coefficients) {
    const auto alpha = ToStd(model->Coefficients(coefficients));
    engine->SetCoefficients(alpha);
  }
};

}  // namespace

void RegisterControl(py::module_& m) {
  py::class_<PyEngine>(m, "RolloutEngine", R"doc(The batched rollout engine (oneDNN, fp32, bf16/AMX or int8/VNNI) for a learned model:
the same kernels MPPI plans through. Weights are packed once at construction.)doc")
      .def(py::init([](std::shared_ptr<const Model> model, const std::string& precision, int max_samples, int num_threads,
                       const std::string& threading, bool fused_input_layer) {
             control::RolloutEngineOptions options;
             options.precision = control::ParsePrecision(precision);
             options.max_samples = max_samples;
             options.num_threads = num_threads;
             if (threading == "partition") {
               options.threading = control::Threading::kPartitionSamples;
             } else if (threading == "openmp") {
               options.threading = control::Threading::kOneDnnOpenMp;
             } else {
               throw py::value_error("threading: '" + threading + "' is not 'partition' or 'openmp'");
             }
             options.fused_input_layer = fused_input_layer;
             const Model& checked = RequireModel(model, "RolloutEngine");
             auto engine = std::make_unique<PyEngine>();
             engine->model = model;
             py::gil_scoped_release release;
             engine->engine = std::make_unique<control::NeuralRolloutEngine>(*checked.bases, options);
             return engine;
           }),
           py::arg("model"), py::arg("precision") = "fp32", py::arg("max_samples") = 1000, py::arg("num_threads") = 0,
           py::arg("threading") = "partition", py::arg("fused_input_layer") = true,
           R"doc(model: a Model; precision "fp32" | "bf16" | "int8"; max_samples: the most samples K (or rows) per call;
num_threads (0: all cores); threading "partition" (samples split over threads) | "openmp".)doc")
      .def_property_readonly("name", [](const PyEngine& self) { return self.engine->name(); })
      .def_property_readonly("num_threads", [](const PyEngine& self) { return self.engine->num_threads(); })
      .def_property_readonly("max_samples", [](const PyEngine& self) { return self.engine->options().max_samples; })
      .def_property_readonly("implementation_info", [](const PyEngine& self) { return self.engine->implementation_info(); },
                             "oneDNN implementation of every primitive")
      .def(
          "rollout",
          [](PyEngine& self, const CArray<double>& x0, const CArray<float>& controls, double dt,
             const py::object& coefficients) {
            std::unique_lock lock(self.mutex, std::defer_lock);
            {
              py::gil_scoped_release release;
              lock.lock();
            }
            self.SetCoefficients(coefficients);
            return RolloutArrays(*self.engine, x0, controls, dt);
          },
          py::arg("x0"), py::arg("controls"), py::arg("dt"), py::arg("coefficients") = py::none(),
          R"doc(Rolls K control sequences of T steps out from x0.
x0 [6] (world pose, body velocities), controls [K, T, 2] float32 (v m/s, w rad/s, held over
each step), dt (s, > 0), coefficients [k] (default: the model's prior; a NODE ignores them).
Returns states [K, T+1, 6] float32 with states[:, 0] = x0. K <= max_samples.)doc")
      .def(
          "predict_increments",
          [](PyEngine& self, const CArray<float>& states, const CArray<float>& commands, double dt,
             const py::object& coefficients) {
            CheckShape("states", states, {-1, kStateDim});
            const py::ssize_t n = states.shape(0);
            CheckShape("commands", commands, {n, kCommandDim});
            py::array_t<float> dx({n, static_cast<py::ssize_t>(kStateDim)});
            std::unique_lock lock(self.mutex, std::defer_lock);
            {
              py::gil_scoped_release release;
              lock.lock();
            }
            self.SetCoefficients(coefficients);
            std::span<const float> s(states.data(), static_cast<std::size_t>(states.size()));
            std::span<const float> u(commands.data(), static_cast<std::size_t>(commands.size()));
            std::span<float> out(dx.mutable_data(), static_cast<std::size_t>(dx.size()));
            py::gil_scoped_release release;
            self.engine->PredictIncrements(s, u, static_cast<int>(n), static_cast<float>(dt), out);
            return dx;
          },
          py::arg("states"), py::arg("commands"), py::arg("dt"), py::arg("coefficients") = py::none(),
          R"doc(One model step for n independent inputs through the engine's kernels (float32):
states [n, 6] (pose columns ignored), commands [n, 2], one dt (s) -> dx [n, 6] float32, model frame.
n <= max_samples.)doc")
      .def("flops", [](const PyEngine& self, int k, int t) { return self.engine->MatmulFlops(k, t); }, py::arg("num_samples"),
           py::arg("horizon"), "Matmul floating-point operations of one rollout of K × T.");

  m.def(
      "rollout_reference",
      [](std::shared_ptr<const Model> model, const CArray<double>& x0, const CArray<float>& controls, double dt,
         const py::object& coefficients) {
        control::ReferenceNeuralRollout reference(*RequireModel(model, "rollout_reference").bases);
        reference.SetCoefficients(ToStd(model->Coefficients(coefficients)));
        return RolloutArrays(reference, x0, controls, dt);
      },
      py::arg("model"), py::arg("x0"), py::arg("controls"), py::arg("dt"), py::arg("coefficients") = py::none(),
      R"doc(As RolloutEngine.rollout through control::ReferenceNeuralRollout (Eigen, double composition):
slow, the parity reference of the engine. Returns states [K, T+1, 6] float32.)doc");

  m.def(
      "rollout_unicycle",
      [](const CArray<double>& x0, const CArray<float>& controls, double dt) {
        control::UnicycleRollout unicycle;
        return RolloutArrays(unicycle, x0, controls, dt);
      },
      py::arg("x0"), py::arg("controls"), py::arg("dt"),
      "The kinematic unicycle rollout (control::UnicycleRollout): x0 [6], controls [K, T, 2] -> states [K, T+1, 6] float32.");
}

}  // namespace terrafe::python
