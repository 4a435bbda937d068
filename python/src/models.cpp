// terrafe.load_model, terrafe.Model: prediction, basis regressors, coefficient fits.

#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <pybind11/eigen.h>
#include <pybind11/stl.h>

#include "arrays.h"
#include "bindings.h"
#include "terrafe/adapt/coefficient_estimator.h"
#include "terrafe/adapt/least_squares.h"
#include "terrafe/data/log_io.h"
#include "terrafe/data/preprocess.h"
#include "terrafe/models/checkpoint.h"
#ifdef TERRAFE_PYTHON_HAS_RUNTIME_MODEL
#include "terrafe/models/runtime_model.h"
#endif
#include "terrafe/models/function_encoder.h"
#include "terrafe/models/transition_batch.h"

namespace terrafe::python {
namespace fs = std::filesystem;

models::ModelBatch ToModelBatch(const CArray<double>& states, const CArray<double>& commands, const py::object& dt) {
  CheckShape("states", states, {-1, kStateDim});
  const py::ssize_t n = states.shape(0);
  CheckShape("commands", commands, {n, kCommandDim});
  models::ModelBatch batch;
  batch.states = Eigen::Map<const models::StateBatch>(states.data(), n, kStateDim);
  batch.commands = Eigen::Map<const models::CommandBatch>(commands.data(), n, kCommandDim);
  if (py::isinstance<py::float_>(dt) || py::isinstance<py::int_>(dt)) {
    batch.dt = models::TimeBatch::Constant(n, dt.cast<double>());
  } else {
    const auto dts = dt.cast<CArray<double>>();
    CheckShape("dt", dts, {n});
    batch.dt = Eigen::Map<const Eigen::VectorXd>(dts.data(), n);
  }
  return batch;
}

py::array_t<double> FromStateBatch(const models::StateBatch& batch) {
  py::array_t<double> out({static_cast<py::ssize_t>(batch.rows()), static_cast<py::ssize_t>(kStateDim)});
  std::copy(batch.data(), batch.data() + batch.size(), out.mutable_data());
  return out;
}

models::StateBatch ToStateBatch(const char* name, const CArray<double>& a, py::ssize_t rows) {
  CheckShape(name, a, {rows, kStateDim});
  return Eigen::Map<const models::StateBatch>(a.data(), rows, kStateDim);
}

Eigen::VectorXd Model::DefaultCoefficients() const {
  if (!is_function_encoder()) return Eigen::VectorXd::Ones(num_bases());
  if (prior.size() == num_bases()) return prior;
  throw py::value_error("coefficients: this function encoder (" + source +
                        ") has no prior α in its model file; pass coefficients= (k = " + std::to_string(num_bases()) +
                        " values, e.g. from fit_coefficients) or use Model.with_prior");
}

Eigen::VectorXd Model::Coefficients(const py::object& given) const {
  if (given.is_none()) return DefaultCoefficients();
  const Eigen::VectorXd a = ToVector("coefficients", given.cast<CArray<double>>(), num_bases());
  for (Eigen::Index i = 0; i < a.size(); ++i) {
    if (!std::isfinite(a[i])) throw py::value_error("coefficients[" + std::to_string(i) + "] is not finite");
  }
  return a;
}

namespace {

#ifdef TERRAFE_PYTHON_HAS_RUNTIME_MODEL
// The LibTorch-free runtime model (model.json + weights-*.bin, prior α).
std::shared_ptr<Model> LoadModel(const fs::path& path) {
  py::gil_scoped_release release;
  auto loaded = models::LoadModel(path);
  auto model = std::make_shared<Model>();
  model->manifest_json = models::ToJson(loaded.manifest).dump();
  const auto& alpha = loaded.manifest.prior.alpha;
  model->prior = Eigen::Map<const Eigen::VectorXd>(alpha.data(), static_cast<Eigen::Index>(alpha.size()));
  model->bases = std::make_shared<const models::BasisSet>(std::move(loaded.bases));
  model->source = path.string();
  return model;
}
#else
// Until the runtime model exists: the checkpoint folder of a trained model (the folder
// itself or its checkpoint/), loaded through models::LoadCheckpoint; no prior.
fs::path ResolveModelDir(const fs::path& path) {
  if (fs::is_regular_file(path) && path.filename() == "manifest.json") return path.parent_path();
  if (fs::exists(path / "manifest.json")) return path;
  if (fs::exists(path / "checkpoint" / "manifest.json")) return path / "checkpoint";
  throw models::CheckpointError(path.string() + ": not a model (no manifest.json in it or in checkpoint/)");
}

std::shared_ptr<Model> LoadModel(const fs::path& path) {
  py::gil_scoped_release release;
  auto loaded = models::LoadCheckpoint(ResolveModelDir(path));
  auto model = std::make_shared<Model>();
  model->manifest_json = models::ToJson(loaded.manifest).dump();
  model->bases = std::make_shared<const models::BasisSet>(std::move(loaded.bases));
  model->source = path.string();
  return model;
}
#endif

std::vector<data::Transition> ToTransitions(const models::ModelBatch& batch, const models::StateBatch& targets) {
  std::vector<data::Transition> transitions(static_cast<std::size_t>(batch.rows()));
  for (Eigen::Index i = 0; i < batch.rows(); ++i) {
    auto& t = transitions[static_cast<std::size_t>(i)];
    for (int c = 0; c < kStateDim; ++c) {
      t.state[c] = batch.states(i, c);
      t.delta[c] = targets(i, c);
    }
    t.command = {batch.commands(i, kVCmd), batch.commands(i, kWCmd)};
    t.dt = batch.dt[i];
  }
  return transitions;
}

py::dict DiagnosticsDict(const adapt::GramDiagnostics& d) {
  py::dict out;
  out["effective_samples"] = d.effective_samples;
  out["min_eigenvalue"] = d.min_eigenvalue;
  out["max_eigenvalue"] = d.max_eigenvalue;
  out["condition_number"] = d.condition_number;
  return out;
}

// G_i of every row: [n, 6, k], column j = basis j's increment.
py::array_t<double> Regressors(const Model& model, const models::ModelBatch& batch) {
  const int k = model.num_bases();
  const py::ssize_t n = batch.rows();
  py::array_t<double> out({n, static_cast<py::ssize_t>(kStateDim), static_cast<py::ssize_t>(k)});
  double* g = out.mutable_data();
  py::gil_scoped_release release;
  const auto increments = model.bases->Increments(batch);
  for (py::ssize_t i = 0; i < n; ++i) {
    for (int c = 0; c < kStateDim; ++c) {
      for (int j = 0; j < k; ++j) g[(i * kStateDim + c) * k + j] = increments[static_cast<std::size_t>(j)](i, c);
    }
  }
  return out;
}

}  // namespace

py::dict GramDiagnosticsDict(const adapt::GramDiagnostics& d) { return DiagnosticsDict(d); }

void RegisterModels(py::module_& m) {
  py::class_<Model, std::shared_ptr<Model>>(m, "Model", R"doc(A learned dynamics model (function encoder "fe" or neural ODE "node").

Immutable; load it with terrafe.load_model. Engines, adapters and controllers built from it
share its weights.)doc")
      .def_property_readonly("kind", [](const Model& self) { return models::ModelName(self.bases->config()); },
                             "\"fe\" (function encoder), \"fe-res\" (FE + Res: a residual network plus the span) or "
                             "\"node\" (neural ODE)")
      .def_property_readonly("num_bases", &Model::num_bases, "k, the number of basis functions (1 for a NODE)")
      .def_property_readonly("hidden", [](const Model& self) { return self.bases->config().hidden; },
                             "hidden layer widths of each basis MLP")
      .def_property_readonly("activation",
                             [](const Model& self) { return models::ToString(self.bases->config().activation); })
      .def_property_readonly("integrator",
                             [](const Model& self) { return models::ToString(self.bases->config().integrator); })
      .def_property_readonly("ridge_lambda", [](const Model& self) { return self.bases->config().ridge_lambda; },
                             "λ of the coefficient fit (G + λI) α = F, raw units")
      .def_property_readonly(
          "prior",
          [](const Model& self) -> py::object {
            if (self.prior.size() == 0) return py::none();
            return FromVector(self.prior);
          },
          "prior coefficients α [k] (mean terrain coefficients), or None when the model file has none")
      .def_property_readonly(
          "manifest", [](const Model& self) { return py::module_::import("json").attr("loads")(self.manifest_json); },
          "the model's manifest as a dict")
      .def_property_readonly("source", [](const Model& self) { return self.source; })
      .def(
          "with_prior",
          [](const Model& self, const CArray<double>& prior) {
            auto copy = std::make_shared<Model>(self);
            copy->prior = self.Coefficients(prior);
            return copy;
          },
          py::arg("prior"), "The same model (weights shared) with prior coefficients α [k].")
      .def(
          "predict",
          [](const Model& self, const CArray<double>& states, const CArray<double>& commands, const py::object& dt,
             const py::object& coefficients) {
            const auto batch = ToModelBatch(states, commands, dt);
            const Eigen::VectorXd alpha = self.Coefficients(coefficients);
            models::StateBatch dx;
            {
              py::gil_scoped_release release;
              // FE + Res: g_res + Σ α G.
              dx = self.is_function_encoder() ? models::Combine(models::EvaluateBases(*self.bases, batch), alpha)
                                              : self.bases->Increments(batch)[0];
            }
            return FromStateBatch(dx);
          },
          py::arg("states"), py::arg("commands"), py::arg("dt"), py::arg("coefficients") = py::none(),
          R"doc(One-step model-frame increments dx = Σ_j α_j G_j(s, u, dt), in double (Eigen path).

states [n, 6] (only vx, vy, wz are used: the model is pose-invariant), commands [n, 2],
dt [n] or a scalar (s, > 0), coefficients [k] (default: the prior; a NODE ignores them).
Returns dx [n, 6] float64, the same numbers as models::FunctionEncoder::Predict.)doc")
      .def(
          "regressors",
          [](const Model& self, const CArray<double>& states, const CArray<double>& commands, const py::object& dt) {
            return Regressors(self, ToModelBatch(states, commands, dt));
          },
          py::arg("states"), py::arg("commands"), py::arg("dt"),
          R"doc(The basis increments as regression matrices G [n, 6, k] float64: G[i, :, j] = G_j(s_i, u_i, dt_i),
so that dx_i = G[i] @ α (an "fe-res" model: dx_i − g_res(s_i, u_i, dt_i) = G[i] @ α, the residual not
included; fit_coefficients subtracts it). Inputs as predict. Feed them to RecursiveLs.update or batch_ridge.)doc")
      .def(
          "fit_coefficients",
          [](const Model& self, const CArray<double>& states, const CArray<double>& commands, const py::object& dt,
             const CArray<double>& targets, const py::object& ridge_lambda, const py::object& prior) {
            if (!self.is_function_encoder()) throw py::value_error("fit_coefficients: a 'node' model has no coefficients");
            const auto batch = ToModelBatch(states, commands, dt);
            const auto y = ToStateBatch("targets", targets, batch.rows());
            const double lambda = ridge_lambda.is_none() ? self.bases->config().ridge_lambda : ridge_lambda.cast<double>();
            const Eigen::VectorXd alpha_prior = prior.is_none() ? Eigen::VectorXd() : self.Coefficients(prior);
            adapt::BatchFit fit;
            {
              py::gil_scoped_release release;
              fit = adapt::BatchRidge(adapt::MakeSamples(*self.bases, ToTransitions(batch, y)), lambda, alpha_prior);
            }
            return py::make_tuple(FromVector(fit.coefficients), DiagnosticsDict(fit.diagnostics));
          },
          py::arg("states"), py::arg("commands"), py::arg("dt"), py::arg("targets"), py::arg("ridge_lambda") = py::none(),
          py::arg("prior") = py::none(),
          R"doc(Batch ridge fit of the coefficients from example transitions (adapt::BatchRidge):
(Γ + λI) α = b + λ α_prior with Γ = (1/n) Σ G_iᵀG_i, b = (1/n) Σ G_iᵀ dx_i.

states [n, 6], commands [n, 2], dt [n] or scalar (s), targets dx [n, 6] (model frame, raw
units), ridge_lambda (default: the model's λ), prior [k] (default 0: the paper's fit).
Returns (coefficients [k], diagnostics dict: effective_samples, min/max_eigenvalue, condition_number).)doc");

  m.def(
      "load_model", [](const std::string& path) { return LoadModel(path); }, py::arg("path"),
      R"doc(Loads a trained model without LibTorch: the `terrafe train --out` folder, its checkpoint/
folder or the runtime manifest model.json (with the prior α of the training scenes).
Raises terrafe.RuntimeModelError (or CheckpointError) naming the file and the problem.)doc");

  m.def(
      "mean_terrain_coefficients",
      [](const Model& model, const std::vector<std::string>& run_dirs, const py::object& ridge_lambda) {
        if (!model.is_function_encoder()) throw py::value_error("mean_terrain_coefficients: needs an 'fe' model");
        const double lambda = ridge_lambda.is_none() ? model.bases->config().ridge_lambda : ridge_lambda.cast<double>();
        Eigen::VectorXd alpha;
        {
          py::gil_scoped_release release;
          std::vector<data::TransitionSet> sets;
          for (const auto& dir : run_dirs) {
            data::PreprocessOptions options;
            options.scene = fs::path(dir).filename().string();
            for (auto& set : data::BuildTransitionSets(data::ReadDrivingLog(dir), options)) sets.push_back(std::move(set));
          }
          alpha = adapt::MeanTerrainCoefficients(*model.bases, sets, lambda);
        }
        return FromVector(alpha);
      },
      py::arg("model"), py::arg("run_dirs"), py::arg("ridge_lambda") = py::none(),
      R"doc(The usual prior: the mean of per-terrain batch fits over the transitions of the given
run folders (each preprocessed to ~10 Hz; a log without triggers.csv is labelled with its
folder name). Returns α [k].)doc");
}

}  // namespace terrafe::python
