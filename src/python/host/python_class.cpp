// Loading a Python method's class: its module imported (a file by its path, or a module from
// sys.path), the class found and checked, its parameters read from its constructor's defaults.
#include <map>
#include <mutex>

#include "core/errors.hpp"
#include "core/hash.hpp"
#include "python/host/py_host.hpp"
#include "python/host/python_methods.hpp"

namespace mabdi {
namespace pyhost {

namespace {

// The loader's Python side: a file imported under a name of its own (its folder on sys.path for
// its own imports), a module by name; the constructor's parameters with their defaults.
constexpr const char* kLoader = R"PY(
import importlib, importlib.util, inspect, os, sys

def load_module(where):
    if where.endswith('.py') or '/' in where:
        name = '_mabdi_py_' + ''.join(c if c.isalnum() else '_' for c in where)
        if name in sys.modules:
            return sys.modules[name], where
        folder = os.path.dirname(where)
        if folder not in sys.path:
            sys.path.insert(0, folder)
        spec = importlib.util.spec_from_file_location(name, where)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        try:
            spec.loader.exec_module(module)
        except BaseException:
            del sys.modules[name]
            raise
        return module, where
    module = importlib.import_module(where)
    return module, getattr(module, '__file__', None) or ''

def constructor_params(cls):
    out = []
    for p in inspect.signature(cls).parameters.values():
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        out.append((p.name, p.default is not p.empty, None if p.default is p.empty else p.default))
    return out
)PY";

py::dict& loader() {
  static py::dict* g = [] {
    auto* d = new py::dict;  // kept for the process (see PythonClass)
    (*d)["__builtins__"] = py::module_::import("builtins");
    py::exec(kLoader, *d);
    return d;
  }();
  return *g;
}

std::string baseName(const std::string& path) {
  const std::size_t slash = path.rfind('/');
  return slash == std::string::npos ? path : path.substr(slash + 1);
}

constexpr const char* kClassForm =
    "a class with integrate(frame), stats() and mesh() (optionally render(K, T_W_C), finish(), reset()) whose "
    "constructor takes keyword parameters with defaults (README, \"Benchmark your own method in Python\")";

// The constructor's parameters as schema entries: their types from their defaults.
std::vector<PluginParam> paramsOf(const PythonClass& c) {
  std::vector<PluginParam> out;
  py::list params;
  try {
    params = loader()["constructor_params"](c.cls);
  } catch (py::error_already_set& e) {
    throw ConfigError(c.file + ": class " + c.cls_name + ": its constructor's signature cannot be read (" + errorText(e) +
                      "); expected " + kClassForm);
  }
  for (const auto& item : params) {
    const py::tuple t = item.cast<py::tuple>();
    PluginParam p;
    p.name = t[0].cast<std::string>();
    const std::string field = c.file + ": class " + c.cls_name + ": parameter " + p.name;
    if (!t[1].cast<bool>())
      throw ConfigError(field + " has no default; expected a default (bool, int, float or str): it gives the parameter's type and value");
    const py::handle d = t[2];
    if (py::isinstance<py::bool_>(d)) {
      p.type = "boolean";
      p.default_value = d.cast<bool>();
    } else if (py::isinstance<py::int_>(d)) {
      p.type = "integer";
      p.default_value = d.cast<long long>();
    } else if (py::isinstance<py::float_>(d)) {
      p.type = "number";
      p.default_value = d.cast<double>();
    } else if (py::isinstance<py::str>(d)) {
      p.type = "string";
      p.default_value = d.cast<std::string>();
    } else {
      throw ConfigError(field + ": its default is " + py::repr(d).cast<std::string>() +
                        "; expected a default of bool, int, float or str (a list in a suite is a grid of values)");
    }
    out.push_back(p);
  }
  return out;
}

std::shared_ptr<PythonClass> load(const std::string& name) {
  auto c = std::make_shared<PythonClass>();
  c->name = name;
  std::tie(c->where, c->cls_name) = mabdi::detail::splitPythonName(name);
  c->display = baseName(c->where) + ":" + c->cls_name;
  const bool is_file = c->where.find('/') != std::string::npos;
  py::object module;
  try {
    const py::tuple r = loader()["load_module"](c->where);
    module = r[0];
    c->file = r[1].cast<std::string>();
  } catch (py::error_already_set& e) {
    throw ConfigError((is_file ? c->where : "module " + c->where) + ": does not import with this Python (" + errorText(e, c->where) +
                      "); expected a Python module that imports with Debian's python3 (its packages from apt)");
  }
  const std::string where = (c->file.empty() ? c->where : c->file);
  if (!py::hasattr(module, c->cls_name.c_str()))
    throw ConfigError(where + ": no class " + c->cls_name + " in it; expected " + kClassForm);
  c->cls = module.attr(c->cls_name.c_str());
  if (!PyType_Check(c->cls.ptr())) throw ConfigError(where + ": " + c->cls_name + " is not a class; expected " + kClassForm);
  for (const char* m : {"integrate", "stats", "mesh"})
    if (!py::hasattr(c->cls, m) || !PyCallable_Check(c->cls.attr(m).ptr()))
      throw ConfigError(where + ": class " + c->cls_name + " has no " + m + "(); expected " + kClassForm);
  c->has_render = py::hasattr(c->cls, "render");
  c->has_finish = py::hasattr(c->cls, "finish");
  c->has_reset = py::hasattr(c->cls, "reset");
  c->file = where;
  Hasher h;
  if (!h.addFile(where)) h.field(c->where);
  c->file_hash = h.hex();
  c->info.name = c->display;
  c->info.path = where;
  c->info.file_hash = c->file_hash;
  c->info.params = paramsOf(*c);
  return c;
}

}  // namespace

std::shared_ptr<PythonClass> classFor(const std::string& name) {
  static std::mutex mutex;
  static auto* cache = new std::map<std::string, std::shared_ptr<PythonClass>>;  // kept (see PythonClass)
  std::lock_guard<std::mutex> lock(mutex);
  if (auto it = cache->find(name); it != cache->end()) return it->second;
  ensureInterpreter();
  std::shared_ptr<PythonClass> c;
  {
    py::gil_scoped_acquire gil;
    c = load(name);
  }
  cache->emplace(name, c);
  return c;
}

py::dict kwargsOf(const json& params) {
  py::dict kw;
  for (auto it = params.begin(); it != params.end(); ++it) {
    const json& v = it.value();
    const char* k = it.key().c_str();
    if (v.is_boolean()) kw[k] = v.get<bool>();
    else if (v.is_number_integer()) kw[k] = v.get<long long>();
    else if (v.is_number()) kw[k] = v.get<double>();
    else if (v.is_string()) kw[k] = v.get<std::string>();
    else kw[k] = py::none();
  }
  return kw;
}

}  // namespace pyhost

namespace detail {

std::pair<std::string, std::string> splitPythonName(const std::string& name) {
  const std::string prefix = "python:";
  const std::size_t colon = name.rfind(':');
  if (name.rfind(prefix, 0) != 0 || colon <= prefix.size() || colon + 1 == name.size())
    throw ConfigError("methods", "method", "\"" + name + "\"", "python:FILE.py:Class or python:module:Class");
  return {name.substr(prefix.size(), colon - prefix.size()), name.substr(colon + 1)};
}

json pythonParams(const std::string& name, const json& params, const std::string& context) {
  std::shared_ptr<pyhost::PythonClass> c;
  try {
    c = pyhost::classFor(name);
  } catch (const ConfigError& e) {
    throw ConfigError((context.empty() ? std::string() : context + ": ") + "methods.python: " + e.what());
  }
  return completePluginParams(c->info, params, context);
}

}  // namespace detail
}  // namespace mabdi
