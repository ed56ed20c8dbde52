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
/// Whether `name` is a loaded plugin's method (plugin/plugin_host.hpp), and the hash of its file's
/// bytes ("" for a built-in).
bool isPluginMethod(const std::string& name);
std::string pluginHashOf(const std::string& name);

}  // namespace mabdi
