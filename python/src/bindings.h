#pragma once
// The pieces of the `terrafe` Python module, one function per C++ module bound.

#include <memory>
#include <string>

#include <Eigen/Core>
#include <pybind11/pybind11.h>

#include "terrafe/models/basis_set.h"

namespace terrafe::python {

namespace py = pybind11;

// A loaded model as Python sees it: immutable, shared by every object built from it
// (engines, adapters, controllers keep it alive).
struct Model {
  std::shared_ptr<const models::BasisSet> bases;
  Eigen::VectorXd prior;      // α of the model file (mean terrain coefficients); empty: none
  std::string manifest_json;  // the manifest as read, for Model.manifest
  std::string source;         // the folder or file it was loaded from

  bool is_function_encoder() const { return bases->config().kind == models::ModelKind::kFunctionEncoder; }
  int num_bases() const { return bases->num_bases(); }
  // The coefficients to use when the caller gives none: a NODE's single 1, else the prior;
  // throws ValueError for a function encoder without a prior.
  Eigen::VectorXd DefaultCoefficients() const;
  // Checks a caller's coefficients (k values, finite), or the default when `given` is None.
  Eigen::VectorXd Coefficients(const py::object& given) const;
};

// The model argument of a constructor or function; None is refused with a TypeError naming
// `who` (pybind11 passes None through as a null pointer).
inline const Model& RequireModel(const std::shared_ptr<const Model>& model, const char* who) {
  if (model == nullptr) throw py::type_error(std::string(who) + ": model must be a terrafe.Model (terrafe.load_model), got None");
  return *model;
}

void RegisterErrors(py::module_& m);
void RegisterModels(py::module_& m);
void RegisterAdapt(py::module_& m);
void RegisterControl(py::module_& m);
void RegisterSim(py::module_& m);
void RegisterData(py::module_& m);
// Defined only when the adaptive controller exists (see python/CMakeLists.txt).
void RegisterController(py::module_& m);

}  // namespace terrafe::python
