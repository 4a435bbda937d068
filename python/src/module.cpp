// The `terrafe` Python module: a thin layer over the C++ runtime (models, adapt,
// control, sim, data). numpy arrays in and out, terrafe's errors as Python exceptions.

#include <pybind11/pybind11.h>

#include "bindings.h"
#include "terrafe/core/error.h"
#include "terrafe/models/checkpoint.h"
#ifdef TERRAFE_PYTHON_HAS_RUNTIME_MODEL
#include "terrafe/models/runtime_model.h"
#endif

namespace terrafe::python {

void RegisterErrors(py::module_& m) {
  // pybind11 tries translators newest first: register the base before the derived types.
  auto base = py::register_exception<Error>(m, "Error", PyExc_RuntimeError);
  py::register_exception<InputError>(m, "InputError", base.ptr());
  py::register_exception<OptionsError>(m, "OptionsError", base.ptr());
  py::register_exception<IoError>(m, "IoError", base.ptr());
  py::register_exception<models::CheckpointError>(m, "CheckpointError", base.ptr());
#ifdef TERRAFE_PYTHON_HAS_RUNTIME_MODEL
  py::register_exception<models::RuntimeModelError>(m, "RuntimeModelError", base.ptr());
#endif
}

}  // namespace terrafe::python

PYBIND11_MODULE(terrafe, m) {
  using namespace terrafe::python;
  m.doc() = R"doc(terrafe: terrain-adaptive learned dynamics and MPPI control.

Conventions (SI units, radians, seconds):
  state    x = [px, py, psi, vx, vy, wz]: world pose, body-frame velocities
  command  u = [v, w]: forward speed (m/s), yaw rate (rad/s)
  model-frame increment dx = [dx_b, dy_b, dpsi, dvx, dvy, dwz] (body frame at t)
Arrays are numpy, C-contiguous (other layouts and dtypes are converted once).
Errors raise terrafe.Error (InputError, OptionsError, IoError, CheckpointError, RuntimeModelError) or
ValueError for bad arguments, with terrafe's message.)doc";
  m.attr("__version__") = TERRAFE_VERSION;
  m.attr("STATE_DIM") = static_cast<int>(terrafe::kStateDim);
  m.attr("COMMAND_DIM") = static_cast<int>(terrafe::kCommandDim);
  RegisterErrors(m);
  RegisterModels(m);
  RegisterAdapt(m);
  RegisterControl(m);
  RegisterSim(m);
  RegisterData(m);
#ifdef TERRAFE_PYTHON_HAS_CONTROLLER
  RegisterController(m);
#endif
}
