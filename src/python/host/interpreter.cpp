#include <mutex>

#include "python/host/py_host.hpp"

namespace mabdi::pyhost {

void ensureInterpreter() {
  static std::once_flag once;
  std::call_once(once, [] {
    if (Py_IsInitialized()) return;  // the module inside python3: its interpreter, its GIL
    // No signal handlers of Python's: SIGINT stays the harness's (an interrupted run ends its frame).
    py::initialize_interpreter(false);
    PyEval_SaveThread();  // never finalised: a native module (numpy, Open3D) may not survive it
  });
}

namespace {
std::string frameOf(const py::handle& tb) {
  const py::object code = tb.attr("tb_frame").attr("f_code");
  return py::str(code.attr("co_filename")).cast<std::string>() + ":" + py::str(tb.attr("tb_lineno")).cast<std::string>() +
         " in " + py::str(code.attr("co_name")).cast<std::string>();
}
}  // namespace

std::string errorText(py::error_already_set& e, const std::string& own_file) {
  std::string type = "Exception", message;
  try {
    if (e.type()) type = py::str(e.type().attr("__name__")).cast<std::string>();
    if (e.value()) message = py::str(e.value()).cast<std::string>();
    std::string innermost, own;
    for (py::object tb = e.trace(); tb && !tb.is_none(); tb = tb.attr("tb_next")) {
      innermost = frameOf(tb);
      const std::string file = py::str(tb.attr("tb_frame").attr("f_code").attr("co_filename")).cast<std::string>();
      if (!own_file.empty() && file == own_file) own = innermost;
    }
    const std::string where = own.empty() ? innermost : own;
    // A SyntaxError names its line in its fields, not in the traceback.
    if (where.empty() && e.value() && py::hasattr(e.value(), "lineno") && py::hasattr(e.value(), "filename") &&
        !e.value().attr("filename").is_none())
      return type + ": " + message;
    return type + ": " + message + (where.empty() ? "" : " (at " + where + ")");
  } catch (const std::exception&) {
    return type + ": " + message;
  }
}

py::array readonlyView(const py::dtype& dtype, const void* data, py::ssize_t n_rows, py::ssize_t n_cols,
                       py::ssize_t row_stride_b, py::ssize_t col_stride_b) {
  // A base object makes numpy use the memory as it is (no copy); it owns nothing.
  static const auto no_op = [](void*) {};
  py::capsule base(data, +no_op);
  py::array a(dtype, {n_rows, n_cols}, {row_stride_b, col_stride_b}, data, base);
  py::detail::array_proxy(a.ptr())->flags &= ~py::detail::npy_api::NPY_ARRAY_WRITEABLE_;
  return a;
}

py::array depthView(const DepthImage& depth) {
  return readonlyView(py::dtype::of<float>(), depth.depth_m.data(), depth.height_px, depth.width_px,
                      static_cast<py::ssize_t>(depth.width_px) * static_cast<py::ssize_t>(sizeof(float)), sizeof(float));
}

py::array poseView(const Isometry3d& T) {
  // Eigen keeps the 4x4 matrix column-major: element (r, c) at (c * 4 + r) doubles.
  return readonlyView(py::dtype::of<double>(), T.matrix().data(), 4, 4, sizeof(double), 4 * sizeof(double));
}

}  // namespace mabdi::pyhost
