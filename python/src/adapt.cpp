// Online coefficient estimation: batch_ridge, RecursiveLs, SlidingWindowLs, OnlineAdapter.

#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include <pybind11/stl.h>

#include "arrays.h"
#include "bindings.h"
#include "terrafe/adapt/coefficient_estimator.h"
#include "terrafe/adapt/least_squares.h"

namespace terrafe::python {

py::dict GramDiagnosticsDict(const adapt::GramDiagnostics& d);  // models.cpp

namespace {

// Regression samples from G [n, 6, k] (or one [6, k]) and y [n, 6] (or one [6]).
struct SampleView {
  const double* g = nullptr;
  const double* y = nullptr;
  py::ssize_t n = 0;
  int k = 0;
};

SampleView ViewSamples(const CArray<double>& g, const CArray<double>& y, int k) {
  SampleView v;
  v.k = k;
  if (g.ndim() == 2) {
    CheckShape("g", g, {kStateDim, k});
    CheckShape("y", y, {kStateDim});
    v.n = 1;
  } else {
    CheckShape("g", g, {-1, kStateDim, k});
    CheckShape("y", y, {g.shape(0), kStateDim});
    v.n = g.shape(0);
  }
  v.g = g.data();
  v.y = y.data();
  return v;
}

// Refuses a NaN or infinite regressor or target before any sample is added: one such
// sample would poison the recursive estimator's information for ever.
void RequireFiniteSamples(const SampleView& v) {
  const py::ssize_t per_g = kStateDim * v.k;
  for (py::ssize_t i = 0; i < v.n * per_g; ++i) {
    if (!std::isfinite(v.g[i])) {
      throw py::value_error("g: sample " + std::to_string(i / per_g) + " has a value that is not finite; no sample was added");
    }
  }
  for (py::ssize_t i = 0; i < v.n * kStateDim; ++i) {
    if (!std::isfinite(v.y[i])) {
      throw py::value_error("y: sample " + std::to_string(i / kStateDim) + " has a value that is not finite; no sample was added");
    }
  }
}

// Row i of a view as the estimators' 6 × k matrix and 6-vector.
template <typename F>
void ForEachSample(const SampleView& v, F&& f) {
  adapt::BasisMatrix basis(kStateDim, v.k);
  adapt::Vector6d target;
  for (py::ssize_t i = 0; i < v.n; ++i) {
    const double* gi = v.g + i * kStateDim * v.k;
    for (int c = 0; c < kStateDim; ++c) {
      for (int j = 0; j < v.k; ++j) basis(c, j) = gi[c * v.k + j];
      target[c] = v.y[i * kStateDim + c];
    }
    f(basis, target);
  }
}

Eigen::VectorXd OptionalVector(const char* name, const py::object& a, int k) {
  if (a.is_none()) return Eigen::VectorXd();
  return ToVector(name, a.cast<CArray<double>>(), k);
}

py::dict SummaryDict(const adapt::AdaptSummary& s) {
  py::dict out;
  out["status"] = adapt::ToString(s.status);
  out["message"] = s.message;
  out["samples_seen"] = s.samples_seen;
  out["bad_samples"] = s.bad_samples;
  out["diagnostics"] = GramDiagnosticsDict(s.diagnostics);
  out["window_in_force"] = s.window_in_force;
  out["change_detected"] = s.change_detected;
  out["changes_detected"] = s.changes_detected;
  out["normalised_innovation"] = s.normalised_innovation;
  out["change_statistic"] = s.change_statistic;
  out["innovation_mse"] = s.innovation_mse;
  out["brief"] = s.BriefReport();
  return out;
}

}  // namespace

py::dict AdaptSummaryDict(const adapt::AdaptSummary& s) { return SummaryDict(s); }

void RegisterAdapt(py::module_& m) {
  m.def(
      "batch_ridge",
      [](const CArray<double>& g, const CArray<double>& y, double ridge_lambda, const py::object& prior) {
        CheckShape("g", g, {-1, kStateDim, -1});
        const int k = static_cast<int>(g.shape(2));
        const auto view = ViewSamples(g, y, k);
        const Eigen::VectorXd alpha_prior = OptionalVector("prior", prior, k);
        std::vector<adapt::RegressionSample> samples;
        samples.reserve(static_cast<std::size_t>(view.n));
        ForEachSample(view, [&](const adapt::BasisMatrix& basis, const adapt::Vector6d& target) {
          samples.push_back({basis, target});
        });
        adapt::BatchFit fit;
        {
          py::gil_scoped_release release;
          fit = adapt::BatchRidge(samples, ridge_lambda, alpha_prior);
        }
        return py::make_tuple(FromVector(fit.coefficients), GramDiagnosticsDict(fit.diagnostics));
      },
      py::arg("g"), py::arg("y"), py::arg("ridge_lambda"), py::arg("prior") = py::none(),
      R"doc(Ridge least squares over regression samples (adapt::BatchRidge).
g [n, 6, k] (Model.regressors), y [n, 6] true increments, ridge_lambda >= 0, prior [k] or None (0).
Returns (coefficients [k], diagnostics dict).)doc");

  py::class_<adapt::RecursiveLs>(m, "RecursiveLs", R"doc(Recursive least squares with exponential forgetting ρ
(square-root information form). Starts at the prior; each update adds regression samples.)doc")
      .def(py::init([](int num_bases, double forgetting, double ridge_lambda, const py::object& prior) {
             return adapt::RecursiveLs(num_bases, forgetting, ridge_lambda, OptionalVector("prior", prior, num_bases));
           }),
           py::arg("num_bases"), py::arg("forgetting") = 0.98, py::arg("ridge_lambda") = 1e-3, py::arg("prior") = py::none(),
           "num_bases k >= 1, forgetting ρ in [0, 1] (memory 1/(1 − ρ) samples), ridge_lambda λ > 0, prior [k] or None (0).")
      .def(
          "update",
          [](adapt::RecursiveLs& self, const CArray<double>& g, const CArray<double>& y) {
            const auto view = ViewSamples(g, y, self.num_bases());
            RequireFiniteSamples(view);
            ForEachSample(view, [&](const adapt::BasisMatrix& basis, const adapt::Vector6d& target) { self.Add(basis, target); });
            return FromVector(self.Solve());
          },
          py::arg("g"), py::arg("y"),
          "Adds samples in order: g [6, k] and y [6], or g [n, 6, k] and y [n, 6]. Returns the coefficients [k] after them.")
      .def("discount", &adapt::RecursiveLs::Discount, py::arg("gamma"),
           "Multiplies all information so far by gamma in (0, 1] (a burst of forgetting).")
      .def("clear", &adapt::RecursiveLs::Clear, "Back to the prior.")
      .def_property_readonly("coefficients", [](adapt::RecursiveLs& self) { return FromVector(self.Solve()); },
                             "α [k], the current solution")
      .def_property_readonly("covariance", [](const adapt::RecursiveLs& self) {
        const Eigen::MatrixXd c = self.Covariance();
        py::array_t<double> out({c.rows(), c.cols()});
        Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(out.mutable_data(), c.rows(), c.cols()) = c;
        return out;
      }, "Λ⁻¹ [k, k], the inverse information matrix")
      .def_property_readonly("effective_samples", &adapt::RecursiveLs::effective_samples, "Σ ρ^(t−i)")
      .def_property_readonly("num_bases", &adapt::RecursiveLs::num_bases)
      .def_property("forgetting", &adapt::RecursiveLs::forgetting, &adapt::RecursiveLs::set_forgetting)
      .def("diagnostics", [](const adapt::RecursiveLs& self) { return GramDiagnosticsDict(self.Diagnostics()); },
           "Excitation of the forgotten normal equations (dict).");

  py::class_<adapt::SlidingWindowLs>(m, "SlidingWindowLs", "Least squares over the most recent `capacity` samples.")
      .def(py::init([](int num_bases, int capacity, double ridge_lambda, const py::object& prior) {
             return adapt::SlidingWindowLs(num_bases, capacity, ridge_lambda, OptionalVector("prior", prior, num_bases));
           }),
           py::arg("num_bases"), py::arg("capacity") = 50, py::arg("ridge_lambda") = 1e-3, py::arg("prior") = py::none())
      .def(
          "update",
          [](adapt::SlidingWindowLs& self, const CArray<double>& g, const CArray<double>& y) {
            const auto view = ViewSamples(g, y, self.num_bases());
            RequireFiniteSamples(view);
            ForEachSample(view, [&](const adapt::BasisMatrix& basis, const adapt::Vector6d& target) { self.Add(basis, target); });
            return FromVector(self.Solve());
          },
          py::arg("g"), py::arg("y"), "As RecursiveLs.update.")
      .def("clear", &adapt::SlidingWindowLs::Clear)
      .def_property_readonly("coefficients", [](adapt::SlidingWindowLs& self) { return FromVector(self.Solve()); })
      .def_property_readonly("size", &adapt::SlidingWindowLs::size, "samples in the window")
      .def("diagnostics", [](const adapt::SlidingWindowLs& self) { return GramDiagnosticsDict(self.Diagnostics()); });

  struct PyAdapter {
    std::shared_ptr<const Model> model;
    adapt::OnlineAdapter adapter;
  };
  py::class_<PyAdapter>(m, "OnlineAdapter", R"doc(Online identification of an FE's coefficients from odometry, with
excitation safety and change detection (adapt::OnlineAdapter): what the controller runs.)doc")
      .def(py::init([](std::shared_ptr<const Model> model, const std::string& method, double forgetting, int window_size,
                       double min_eigenvalue, const std::string& low_excitation, const py::object& prior) {
             adapt::AdaptationOptions options;
             options.method = adapt::ParseEstimatorMethod(method);
             options.ridge_lambda = RequireModel(model, "OnlineAdapter").bases->config().ridge_lambda;
             options.forgetting = forgetting;
             options.window_size = window_size;
             options.min_eigenvalue = min_eigenvalue;
             options.low_excitation = adapt::ParseLowExcitationPolicy(low_excitation);
             Eigen::VectorXd alpha = prior.is_none() ? model->prior : model->Coefficients(prior);
             return std::make_unique<PyAdapter>(PyAdapter{model, adapt::OnlineAdapter(model->bases, options, alpha)});
           }),
           py::arg("model"), py::arg("method") = "rls", py::arg("forgetting") = 0.98, py::arg("window_size") = 50,
           py::arg("min_eigenvalue") = 1e-7, py::arg("low_excitation") = "last-good", py::arg("prior") = py::none(),
           R"doc(model: an "fe" Model; method "rls" | "window"; forgetting ρ; window_size (transitions);
min_eigenvalue (raw units², excitation threshold); low_excitation "none" | "hold" | "prior" | "last-good";
prior [k] (default: the model's prior, else 0).)doc")
      .def(
          "update",
          [](PyAdapter& self, const CArray<double>& x, const CArray<double>& u, double dt, const CArray<double>& x_next) {
            return SummaryDict(self.adapter.Update(ToStateArray("x", x), ToCommandArray("u", u), dt, ToStateArray("x_next", x_next)));
          },
          py::arg("x"), py::arg("u"), py::arg("dt"), py::arg("x_next"),
          R"doc(One odometry transition: state x [6] (world pose, unwrapped yaw, body velocities) under
command u [2] for dt s reaching x_next [6]. Returns the summary dict (status, message, diagnostics, ...).)doc")
      .def("reset", [](PyAdapter& self) { self.adapter.Reset(); }, "Back to the prior, all data forgotten.")
      .def_property_readonly("coefficients", [](const PyAdapter& self) { return FromVector(self.adapter.coefficients()); })
      .def_property_readonly("summary", [](const PyAdapter& self) { return SummaryDict(self.adapter.summary()); });
}

}  // namespace terrafe::python
