#pragma once
// numpy <-> terrafe conversions shared by the binding files: shape checks that name the
// argument and the expected shape, and copies into / out of terrafe's row-major types.
// Arrays are taken as C-contiguous (forcecast converts other dtypes and layouts once).

#include <cstddef>
#include <initializer_list>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include "terrafe/core/types.h"
#include "terrafe/models/batch.h"

namespace terrafe::python {

namespace py = pybind11;

template <typename T>
using CArray = py::array_t<T, py::array::c_style | py::array::forcecast>;

// "[n, 6]" from {-1, 6}.
inline std::string ShapeText(std::initializer_list<py::ssize_t> shape) {
  std::string text = "[";
  bool first = true;
  for (py::ssize_t d : shape) {
    if (!first) text += ", ";
    text += d < 0 ? std::string("n") : std::to_string(d);
    first = false;
  }
  return text + "]";
}

template <typename T>
std::string ActualShape(const CArray<T>& a) {
  std::string text = "[";
  for (py::ssize_t i = 0; i < a.ndim(); ++i) text += (i ? ", " : "") + std::to_string(a.shape(i));
  return text + "]";
}

// Throws ValueError "name: expected shape [n, 6], got [3, 5]"; -1 in `shape` matches any size.
template <typename T>
void CheckShape(const char* name, const CArray<T>& a, std::initializer_list<py::ssize_t> shape) {
  bool ok = a.ndim() == static_cast<py::ssize_t>(shape.size());
  if (ok) {
    py::ssize_t i = 0;
    for (py::ssize_t d : shape) {
      if (d >= 0 && a.shape(i) != d) ok = false;
      ++i;
    }
  }
  if (!ok) {
    throw py::value_error(std::string(name) + ": expected shape " + ShapeText(shape) + ", got " + ActualShape(a));
  }
}

template <typename T>
py::array_t<T> NewArray(std::vector<py::ssize_t> shape) {
  return py::array_t<T>(shape);
}

inline StateArray ToStateArray(const char* name, const CArray<double>& a) {
  CheckShape(name, a, {kStateDim});
  StateArray s{};
  for (int i = 0; i < kStateDim; ++i) s[i] = a.data()[i];
  return s;
}

inline CommandArray ToCommandArray(const char* name, const CArray<double>& a) {
  CheckShape(name, a, {kCommandDim});
  return {a.data()[0], a.data()[1]};
}

inline py::array_t<double> FromArray(const double* data, py::ssize_t size) {
  py::array_t<double> out(size);
  std::copy(data, data + size, out.mutable_data());
  return out;
}

inline py::array_t<double> FromVector(const Eigen::VectorXd& v) { return FromArray(v.data(), v.size()); }

inline Eigen::VectorXd ToVector(const char* name, const CArray<double>& a, py::ssize_t expected_size) {
  CheckShape(name, a, {expected_size});
  return Eigen::Map<const Eigen::VectorXd>(a.data(), a.size());
}

// Model inputs: states [n, 6] (pose columns are ignored by the pose-invariant models),
// commands [n, 2], dt [n] or a scalar (s).
models::ModelBatch ToModelBatch(const CArray<double>& states, const CArray<double>& commands, const py::object& dt);

// [n, 6] doubles from a StateBatch.
py::array_t<double> FromStateBatch(const models::StateBatch& batch);
models::StateBatch ToStateBatch(const char* name, const CArray<double>& a, py::ssize_t rows);

}  // namespace terrafe::python
