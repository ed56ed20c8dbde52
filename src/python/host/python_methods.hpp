#pragma once
// Python mapping methods driven by the harness: a suite names a class, "python": "FILE.py:Class"
// (or "module:Class"), and the harness runs it like a built-in through the Mapper interface. The
// class has integrate(frame), stats() and mesh(), and optionally render(K, T_W_C), finish() and
// reset(); its parameters are its constructor's keyword arguments, checked against their defaults'
// types. The interpreter (Debian's libpython3) starts on first use and is never finalised. This
// folder is the only one that includes pybind11 and Python.h; README "Benchmark your own method
// in Python".
#include <memory>
#include <string>

#include "core/json_util.hpp"
#include "core/mapper.hpp"

namespace mabdi {

/// Registers the provider of "python:" methods (harness/config/registry.hpp). Call once, at start.
void registerPythonMethods();

namespace detail {
/// "python:/abs/file.py:Class" -> ("/abs/file.py", "Class"); ConfigError for another form.
std::pair<std::string, std::string> splitPythonName(const std::string& name);
/// The Python method's parameters completed from its constructor's defaults (ConfigError naming
/// `context`, the parameter and the expected form for an unknown one or a wrong type).
json pythonParams(const std::string& name, const json& params, const std::string& context);
/// A map of the Python method, as the registry builds it.
std::unique_ptr<Mapper> makePythonMapper(const std::string& name, const json& params, const std::string& context);
}  // namespace detail

}  // namespace mabdi
