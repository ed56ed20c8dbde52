#pragma once
// The mapper factory: a Mapper from a method name and JSON parameters.
#include <memory>
#include <string>
#include <vector>

#include "core/mapper.hpp"

namespace mabdi {

/// "mabdi", "append", "tsdf", "filtered", and the methods of loaded plugins (MABDI's front end over one of the other three,
/// mabdi/front_end.hpp: {"inner": NAME, "inner_params": {...}, classification parameters}). Unknown names or parameters throw ConfigError listing the valid
/// ones; `context` names where the parameters came from (a suite file, the command line).
std::unique_ptr<Mapper> makeMapper(const std::string& name, const json& params,
                                   const std::string& context = "");
std::vector<std::string> mapperNames();
/// The methods that map on their own (what a run with no suite runs): mapperNames() without filtered.
std::vector<std::string> baseMapperNames();
/// The default parameters of a method, as JSON.
json defaultParams(const std::string& name);
/// Checks a method's parameters without running it: a built-in is built (its validate()); a
/// plugin's method is checked against its schema only (its create() runs in the cell).
void validateMethodParams(const std::string& name, const json& params, const std::string& context);
/// Whether `name` is a method from outside the binary: a loaded plugin's (plugin/plugin_host.hpp)
/// or a provider's (a Python class); such cells run isolated by default. The hash of its file's
/// bytes ("" for a built-in).
bool isPluginMethod(const std::string& name);
std::string pluginHashOf(const std::string& name);

/// Methods that come from outside the binary under a name prefix ("python:TARGET": a class in a
/// Python file, src/python/host/). The program that embeds a language registers its provider at
/// start (src/app/main.cpp); a build without it refuses such a method, saying so.
class MethodProvider {
 public:
  virtual ~MethodProvider() = default;
  /// "python:": the names this provider answers for start with it.
  virtual std::string prefix() const = 0;
  virtual std::unique_ptr<Mapper> make(const std::string& name, const json& params, const std::string& context) = 0;
  /// The parameters checked (unknown names, types) and completed with the method's defaults.
  virtual json completeParams(const std::string& name, const json& params, const std::string& context) = 0;
  /// The hash of the method's source file: a cell's key holds it.
  virtual std::string fileHash(const std::string& name) = 0;
};
void registerMethodProvider(std::shared_ptr<MethodProvider> provider);
/// The provider of `name` (its prefix), or nullptr.
MethodProvider* providerOf(const std::string& name);

}  // namespace mabdi
