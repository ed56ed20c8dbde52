#include "harness/registry.hpp"

#include "baselines/append_mapper.hpp"
#include "baselines/tsdf_mapper.hpp"
#include "core/errors.hpp"
#include "mabdi/mabdi_mapper.hpp"

namespace mabdi {

std::vector<std::string> mapperNames() { return {"mabdi", "append", "tsdf"}; }

namespace {
template <class P>
P parse(const json& params, const std::string& context, const std::string& method) {
  P p;
  const std::string ctx = (context.empty() ? std::string() : context + ": ") + "methods." + method;
  if (!params.is_null()) paramsFromJson(p, params, ctx);
  try {
    p.validate();
  } catch (const ConfigError& e) {
    throw ConfigError(ctx + ": " + e.what());
  }
  return p;
}
}  // namespace

std::unique_ptr<Mapper> makeMapper(const std::string& name, const json& params, const std::string& context) {
  if (name == "mabdi") return std::make_unique<MabdiMapper>(parse<MabdiParams>(params, context, name));
  if (name == "append") return std::make_unique<AppendMapper>(parse<AppendParams>(params, context, name));
  if (name == "tsdf") return std::make_unique<TsdfMapper>(parse<TsdfParams>(params, context, name));
  throw ConfigError(context.empty() ? "methods" : context, "method", "\"" + name + "\"",
                    "one of: " + joinNames(mapperNames()));
}

json defaultParams(const std::string& name) {
  if (name == "mabdi") return paramsToJson(MabdiParams{});
  if (name == "append") return paramsToJson(AppendParams{});
  if (name == "tsdf") return paramsToJson(TsdfParams{});
  throw ConfigError("methods", "method", "\"" + name + "\"", "one of: " + joinNames(mapperNames()));
}

}  // namespace mabdi
