#pragma once
// Strict JSON reading: every value is read through a JsonObject that knows the file and the path of
// the field, checks types, and rejects unknown keys with the list of allowed ones.
//
// Parameter structs describe their fields once with `forEachField(visitor)`; the generic
// paramsToJson / paramsFromJson below then give JSON in and out with the same field names.
#include <array>
#include <initializer_list>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <type_traits>
#include <vector>

#include "core/errors.hpp"
#include "core/types.hpp"

namespace mabdi {

using json = nlohmann::json;

/// Parse a JSON file; throws IoError (missing/unreadable) or ConfigError (syntax) naming the file.
json readJsonFile(const std::string& path);
/// Write JSON atomically: to a temporary of this process's own (core/atomic_file.hpp), then rename into place.
void writeJsonFileAtomic(const std::string& path, const json& j, int indent = 2);
/// Short text for a JSON value in an error message.
std::string describe(const json& j);
/// Comma-separated list.
std::string joinNames(const std::vector<std::string>& names);

class JsonObject {
 public:
  JsonObject(const json& j, std::string file, std::string path);
  const std::string& file() const { return file_; }
  std::string fieldPath(const std::string& key) const;
  bool has(const std::string& key) const;
  const json& raw(const std::string& key) const;
  /// Throws if the object holds a key outside `allowed`.
  void allowOnly(std::initializer_list<const char*> allowed) const;

  double number(const std::string& key) const;
  double number(const std::string& key, double def) const;
  int integer(const std::string& key) const;
  int integer(const std::string& key, int def) const;
  bool boolean(const std::string& key, bool def) const;
  std::string string(const std::string& key) const;
  std::string string(const std::string& key, const std::string& def) const;
  Vec3d vec3(const std::string& key) const;
  Vec3d vec3(const std::string& key, const Vec3d& def) const;
  JsonObject object(const std::string& key) const;
  std::vector<JsonObject> objects(const std::string& key) const;  // array of objects

  [[noreturn]] void fail(const std::string& key, const std::string& expected) const;

 private:
  const json& j_;
  std::string file_;
  std::string path_;
};

// ---- parameter structs --------------------------------------------------------------------

namespace detail {
struct ToJsonVisitor {
  json* out;
  template <class T>
  void operator()(const char* name, const T& value) { (*out)[name] = value; }
};
struct NamesVisitor {
  std::vector<std::string>* names;
  template <class T>
  void operator()(const char* name, const T&) { names->push_back(name); }
};
void assignParam(const std::string& context, const char* name, const json& v, double& out);
void assignParam(const std::string& context, const char* name, const json& v, float& out);
void assignParam(const std::string& context, const char* name, const json& v, int& out);
void assignParam(const std::string& context, const char* name, const json& v, bool& out);
void assignParam(const std::string& context, const char* name, const json& v, std::string& out);
/// P::renamedParam(name) exists: the struct names the replacements of its old parameters.
template <class P, class = void>
struct HasRenamed : std::false_type {};
template <class P>
struct HasRenamed<P, std::void_t<decltype(P::renamedParam(std::string()))>> : std::true_type {};
struct FromJsonVisitor {
  const json* in;
  const std::string* context;
  int* matched;
  const std::string* key;
  template <class T>
  void operator()(const char* name, T& value) {
    if (*key == name) {
      assignParam(*context, name, *in, value);
      ++*matched;
    }
  }
};
}  // namespace detail

template <class P>
json paramsToJson(const P& p) {
  json j = json::object();
  const_cast<P&>(p).forEachField(detail::ToJsonVisitor{&j});
  return j;
}

template <class P>
std::vector<std::string> paramNames() {
  P p;
  std::vector<std::string> names;
  p.forEachField(detail::NamesVisitor{&names});
  return names;
}

/// Overwrite the fields of `p` named in `j`. Unknown keys and wrong types throw ConfigError,
/// naming `context` (e.g. "suite.json: methods.tsdf") and listing the valid parameters.
template <class P>
void paramsFromJson(P& p, const json& j, const std::string& context) {
  if (!j.is_object())
    throw ConfigError(context, "params", describe(j), "an object of parameter names to values");
  for (auto it = j.begin(); it != j.end(); ++it) {
    int matched = 0;
    std::string key = it.key();
    p.forEachField(detail::FromJsonVisitor{&it.value(), &context, &matched, &key});
    if constexpr (detail::HasRenamed<P>::value) {
      if (matched == 0)
        if (const char* now = P::renamedParam(key))
          throw ConfigError(context, key, "a parameter's old name (renamed when the parameters were grouped by stage)",
                            std::string("its new name: ") + now);
    }
    if (matched == 0)
      throw ConfigError(context, key, "an unknown parameter",
                        "one of: " + joinNames(paramNames<P>()));
  }
}

}  // namespace mabdi
