#pragma once
// The host side of the plugin ABI (mabdi_bench/plugin.h): plugins loaded with dlopen, their methods
// registered by name beside the built-ins, their parameters checked against the schema each method
// gives, and a Mapper that drives a plugin's map through its function pointers. This folder is the
// only one that includes <dlfcn.h>.
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/json_util.hpp"
#include "core/mapper.hpp"

struct mabdi_method;  // mabdi_bench/plugin.h: only plugin_host.cpp needs its fields

namespace mabdi {

/// One parameter of a plugin method, from its schema.
struct PluginParam {
  std::string name;
  std::string type;  // number | integer | boolean | string
  json default_value;
  std::optional<double> minimum, maximum;
  std::vector<std::string> enum_values;
  std::string description;
};

struct PluginMethodInfo {
  std::string name;
  std::string description;
  std::string plugin_name, plugin_version;
  std::string path;       // the plugin file, absolute
  std::string file_hash;  // hex of its bytes: a cell's key hashes it
  std::vector<PluginParam> params;
  const mabdi_method* abi = nullptr;
};

/// Loads the plugin at `path` (once per file) and registers its methods. IoError for a file that is
/// missing or that dlopen refuses; ConfigError for a file without the entry symbol, an ABI version or
/// struct size this host does not know, a bad schema, or a method name already taken. Every message
/// names the file and what was expected. Returns the names of its methods.
std::vector<std::string> loadPlugin(const std::string& path);
/// A suite's "plugins" entry or a --plugin argument as a file: a path (absolute, or relative to
/// `base_dir` when that file exists, else to the working folder), or a bare name N for
/// libmabdi_N.so on $MABDI_PLUGIN_PATH (':'-separated folders) and then in the build's plugins/
/// folder. IoError listing where it looked when there is no such file.
std::string resolvePluginPath(const std::string& entry, const std::string& base_dir);

/// The method's registration, or nullptr when no loaded plugin has it.
const PluginMethodInfo* findPluginMethod(const std::string& name);
std::vector<std::string> pluginMethodNames();
/// The files of the plugins loaded so far (absolute), in load order.
std::vector<std::string> loadedPluginPaths();

/// The complete parameters: `params` checked against the schema (unknown names, types, ranges and
/// enums throw ConfigError naming `context` and the parameter) with the defaults filled in.
json completePluginParams(const PluginMethodInfo& info, const json& params, const std::string& context);
/// The parameters' defaults, as JSON.
json pluginDefaultParams(const PluginMethodInfo& info);
/// A map of the plugin method (create() called with the complete parameters). ConfigError with the
/// plugin's own message when create() fails.
std::unique_ptr<Mapper> makePluginMapper(const PluginMethodInfo& info, const json& params, const std::string& context);

namespace detail {
/// The checks of a plugin's structs (an entry's result): throws ConfigError naming `path`, the
/// version or size found and the one this host knows.
void checkPluginAbi(const void* plugin_struct, const std::string& path);
/// A method's schema (JSON text) as parameters; ConfigError naming `where` for a bad one.
std::vector<PluginParam> parseSchema(const char* schema, const std::string& where);
}  // namespace detail

}  // namespace mabdi
