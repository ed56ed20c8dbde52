#pragma once
// Private to src/python/host: pybind11 and the interpreter's state for the files of this folder.
#include <pybind11/embed.h>
#include <pybind11/numpy.h>

#include <string>

#include "core/types.hpp"

namespace mabdi::pyhost {
namespace py = pybind11;

/// Starts the interpreter unless the process has one (inside python3, the module's), once; then
/// the calling thread does not hold the GIL: every use takes it with py::gil_scoped_acquire.
void ensureInterpreter();

/// "TYPE: message (file.py:LINE in function)" of a Python exception: its innermost frame in
/// `own_file` when there is one (the method's own line), else its innermost frame. Call with the
/// GIL held.
std::string errorText(py::error_already_set& e, const std::string& own_file = "");

/// A read-only numpy view of `n_rows` x `n_cols` values at `data` with the given byte strides: no
/// copy; the caller keeps the memory alive while the view is in use.
py::array readonlyView(const py::dtype& dtype, const void* data, py::ssize_t n_rows, py::ssize_t n_cols,
                       py::ssize_t row_stride_b, py::ssize_t col_stride_b);
/// The depth image (rows x cols float32) and a pose (4x4 float64, row r column c) as read-only views.
py::array depthView(const DepthImage& depth);
py::array poseView(const Isometry3d& T);

}  // namespace mabdi::pyhost

#include <memory>

#include "plugin/plugin_host.hpp"

namespace mabdi::pyhost {

/// A Python method's class, loaded once per name and kept for the process (never destroyed: its
/// objects would outlive the interpreter's GIL at exit).
struct PythonClass {
  std::string name;     // "python:WHERE:Class"
  std::string where;    // a file's absolute path, or a module name
  std::string cls_name;
  std::string file;     // the module's file ("" when it has none)
  std::string display;  // "file.py:Class", for messages
  std::string file_hash;
  PluginMethodInfo info;  // its parameters in the plugins' form (completePluginParams checks them)
  py::object cls;         // use with the GIL held
  bool has_render = false, has_finish = false, has_reset = false;
};

/// The class of a "python:" name (the interpreter started, its module imported): ConfigError
/// naming the file, the field and the expected form when the module does not import, has no such
/// class, the class lacks integrate/stats/mesh, or a parameter has no usable default.
std::shared_ptr<PythonClass> classFor(const std::string& name);

/// The JSON parameters as the constructor's keyword arguments (GIL held).
py::dict kwargsOf(const json& params);

}  // namespace mabdi::pyhost
