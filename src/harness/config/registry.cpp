#include "harness/config/registry.hpp"

#include <algorithm>

#include "baselines/append_mapper.hpp"
#include "baselines/tsdf_mapper.hpp"
#include "core/errors.hpp"
#include "mabdi/front_end.hpp"
#include "mabdi/mabdi_mapper.hpp"
#include "plugin/plugin_host.hpp"

namespace mabdi {

std::vector<std::string> mapperNames() {
  std::vector<std::string> names = {"mabdi", "append", "tsdf", "filtered"};
  for (const auto& n : pluginMethodNames()) names.push_back(n);
  return names;
}
std::vector<std::string> baseMapperNames() { return {"mabdi", "append", "tsdf"}; }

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

namespace {
// filtered: MABDI's classification in front of `inner`, built here with `inner_params`.
std::unique_ptr<Mapper> makeFiltered(const json& params, const std::string& context) {
  const std::string ctx = (context.empty() ? std::string() : context + ": ") + "methods.filtered";
  json rest = params.is_null() ? json::object() : params;
  if (!rest.is_object()) throw ConfigError(ctx, "params", describe(rest), "an object of parameter names to values");
  json inner_params = json::object();
  if (rest.contains("inner_params")) {
    inner_params = rest["inner_params"];
    if (!inner_params.is_object())
      throw ConfigError(ctx, "inner_params", describe(inner_params), "an object: the inner method's parameters");
    rest.erase("inner_params");
  }
  FrontEndParams p = parse<FrontEndParams>(rest, context, "filtered");
  const auto names = baseMapperNames();
  if (std::find(names.begin(), names.end(), p.inner) == names.end())
    throw ConfigError(ctx, "inner", "\"" + p.inner + "\"", "one of: " + joinNames(names));
  std::unique_ptr<Mapper> inner = makeMapper(p.inner, inner_params, ctx + ".inner_params");
  // The pixels the filter drops reach the inner method as invalid: a method that reads a missing
  // measurement as free space would carve away exactly the surface the filter found known.
  const json ip = inner->params();
  for (const char* k : {"classify.miss_is_free_space", "carve_misses"})  // MABDI's, the TSDF's
    if (ip.contains(k) && ip[k].is_boolean() && ip[k].get<bool>())
      throw ConfigError(ctx + ".inner_params", k, "true",
                        "false behind a filter: the pixels it drops are invalid, not free space");
  return std::make_unique<FilteredMapper>(p, std::move(inner));
}
}  // namespace

namespace {
std::vector<std::shared_ptr<MethodProvider>>& providers() {
  static std::vector<std::shared_ptr<MethodProvider>> p;
  return p;
}
}  // namespace

void registerMethodProvider(std::shared_ptr<MethodProvider> provider) { providers().push_back(std::move(provider)); }

MethodProvider* providerOf(const std::string& name) {
  for (const auto& p : providers())
    if (name.rfind(p->prefix(), 0) == 0) return p.get();
  return nullptr;
}


std::unique_ptr<Mapper> makeMapper(const std::string& name, const json& params, const std::string& context) {
  if (MethodProvider* p = providerOf(name)) return p->make(name, params, context);
  if (name == "filtered") return makeFiltered(params, context);
  if (name == "mabdi") return std::make_unique<MabdiMapper>(parse<MabdiParams>(params, context, name));
  if (name == "append") return std::make_unique<AppendMapper>(parse<AppendParams>(params, context, name));
  if (name == "tsdf") return std::make_unique<TsdfMapper>(parse<TsdfParams>(params, context, name));
  if (const PluginMethodInfo* p = findPluginMethod(name)) return makePluginMapper(*p, params, context);
  throw ConfigError(context.empty() ? "methods" : context, "method", "\"" + name + "\"",
                    "one of: " + joinNames(mapperNames()));
}

json defaultParams(const std::string& name) {
  if (MethodProvider* p = providerOf(name)) return p->completeParams(name, json::object(), "");
  if (name == "mabdi") return paramsToJson(MabdiParams{});
  if (name == "append") return paramsToJson(AppendParams{});
  if (name == "tsdf") return paramsToJson(TsdfParams{});
  if (name == "filtered") {
    json j = paramsToJson(FrontEndParams{});
    j["inner_params"] = defaultParams(FrontEndParams{}.inner);
    return j;
  }
  if (const PluginMethodInfo* p = findPluginMethod(name)) return pluginDefaultParams(*p);
  throw ConfigError("methods", "method", "\"" + name + "\"", "one of: " + joinNames(mapperNames()));
}

void validateMethodParams(const std::string& name, const json& params, const std::string& context) {
  if (MethodProvider* p = providerOf(name)) {
    p->completeParams(name, params, context);
    return;
  }
  if (const PluginMethodInfo* p = findPluginMethod(name)) {
    completePluginParams(*p, params, context);
    return;
  }
  makeMapper(name, params, context);
}

bool isPluginMethod(const std::string& name) { return findPluginMethod(name) != nullptr || providerOf(name) != nullptr; }

std::string pluginHashOf(const std::string& name) {
  if (MethodProvider* m = providerOf(name)) return m->fileHash(name);
  const PluginMethodInfo* p = findPluginMethod(name);
  return p ? p->file_hash : std::string();
}

}  // namespace mabdi
