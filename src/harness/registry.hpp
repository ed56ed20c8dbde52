#pragma once
// The mapper factory: a Mapper from a method name and JSON parameters.
#include <memory>
#include <string>
#include <vector>

#include "core/mapper.hpp"

namespace mabdi {

/// "mabdi", "append", "tsdf". Unknown names or parameters throw ConfigError listing the valid
/// ones; `context` names where the parameters came from (a suite file, the command line).
std::unique_ptr<Mapper> makeMapper(const std::string& name, const json& params,
                                   const std::string& context = "");
std::vector<std::string> mapperNames();
/// The default parameters of a method, as JSON.
json defaultParams(const std::string& name);

}  // namespace mabdi
