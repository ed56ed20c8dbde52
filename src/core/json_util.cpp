#include "core/json_util.hpp"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>

#include "core/atomic_file.hpp"

namespace mabdi {

json readJsonFile(const std::string& path) {
  // A device or a fifo could be read forever: only regular files are JSON files here.
  requireRegularFile(path, "file", "a JSON file");
  std::ifstream in(path);
  if (!in) throw IoError(path + ": cannot be read");
  std::stringstream ss;
  ss << in.rdbuf();
  try {
    return json::parse(ss.str());
  } catch (const json::exception& e) {  // a syntax error, or a number out of range (out_of_range.406)
    throw ConfigError(path + ": not valid JSON (" + std::string(e.what()) +
                      "); expected a JSON object");
  }
}

void writeJsonFileAtomic(const std::string& path, const json& j, int indent) {
  const std::string text = j.dump(indent);
  writeFileAtomic(path, [&](std::ostream& out) { out << text << '\n'; });
}

std::string describe(const json& j) {
  std::string s = j.dump();
  if (s.size() > 60) s = s.substr(0, 57) + "...";
  return s + " (" + j.type_name() + ")";
}

std::string joinNames(const std::vector<std::string>& names) {
  std::string s;
  for (std::size_t i = 0; i < names.size(); ++i) s += (i ? ", " : "") + names[i];
  return s;
}

JsonObject::JsonObject(const json& j, std::string file, std::string path)
    : j_(j), file_(std::move(file)), path_(std::move(path)) {
  if (!j_.is_object())
    throw ConfigError(file_, path_.empty() ? "<top level>" : path_, describe(j_), "a JSON object");
}

std::string JsonObject::fieldPath(const std::string& key) const {
  return path_.empty() ? key : path_ + "." + key;
}

bool JsonObject::has(const std::string& key) const { return j_.contains(key); }

const json& JsonObject::raw(const std::string& key) const {
  if (!j_.contains(key)) fail(key, "a value (the field is required)");
  return j_.at(key);
}

void JsonObject::allowOnly(std::initializer_list<const char*> allowed) const {
  for (auto it = j_.begin(); it != j_.end(); ++it) {
    bool ok = false;
    for (const char* a : allowed) ok = ok || it.key() == a;
    if (!ok) {
      std::vector<std::string> names(allowed.begin(), allowed.end());
      throw ConfigError(file_, fieldPath(it.key()), "an unknown key",
                        "one of: " + joinNames(names));
    }
  }
}

void JsonObject::fail(const std::string& key, const std::string& expected) const {
  std::string got = j_.contains(key) ? describe(j_.at(key)) : std::string("nothing");
  throw ConfigError(file_, fieldPath(key), got, expected);
}

double JsonObject::number(const std::string& key) const {
  const json& v = raw(key);
  if (!v.is_number() || !std::isfinite(v.get<double>())) fail(key, "a finite number");
  return v.get<double>();
}
double JsonObject::number(const std::string& key, double def) const {
  return has(key) ? number(key) : def;
}
namespace {
// Beyond int, a value would wrap around (2^32 + 1 frames would read as 1).
bool fitsInt(const json& v) {
  if (v.is_number_unsigned()) return v.get<std::uint64_t>() <= static_cast<std::uint64_t>(std::numeric_limits<int>::max());
  const std::int64_t i = v.get<std::int64_t>();
  return i >= std::numeric_limits<int>::min() && i <= std::numeric_limits<int>::max();
}
}  // namespace

int JsonObject::integer(const std::string& key) const {
  const json& v = raw(key);
  if (!v.is_number_integer()) fail(key, "an integer");
  if (!fitsInt(v)) fail(key, "an integer within +-2147483647");
  return v.get<int>();
}
int JsonObject::integer(const std::string& key, int def) const {
  return has(key) ? integer(key) : def;
}
bool JsonObject::boolean(const std::string& key, bool def) const {
  if (!has(key)) return def;
  const json& v = raw(key);
  if (!v.is_boolean()) fail(key, "true or false");
  return v.get<bool>();
}
std::string JsonObject::string(const std::string& key) const {
  const json& v = raw(key);
  if (!v.is_string()) fail(key, "a string");
  return v.get<std::string>();
}
std::string JsonObject::string(const std::string& key, const std::string& def) const {
  return has(key) ? string(key) : def;
}
Vec3d JsonObject::vec3(const std::string& key) const {
  const json& v = raw(key);
  if (!v.is_array() || v.size() != 3) fail(key, "an array of three numbers [x, y, z]");
  Vec3d out;
  for (int i = 0; i < 3; ++i) {
    if (!v[i].is_number()) fail(key, "an array of three numbers [x, y, z]");
    out[i] = v[i].get<double>();
  }
  return out;
}
Vec3d JsonObject::vec3(const std::string& key, const Vec3d& def) const {
  return has(key) ? vec3(key) : def;
}
JsonObject JsonObject::object(const std::string& key) const {
  const json& v = raw(key);
  if (!v.is_object()) fail(key, "a JSON object");
  return JsonObject(v, file_, fieldPath(key));
}
std::vector<JsonObject> JsonObject::objects(const std::string& key) const {
  const json& v = raw(key);
  if (!v.is_array()) fail(key, "an array of objects");
  std::vector<JsonObject> out;
  for (std::size_t i = 0; i < v.size(); ++i) {
    std::string p = fieldPath(key) + "[" + std::to_string(i) + "]";
    out.emplace_back(v[i], file_, p);
  }
  return out;
}

namespace detail {
namespace {
[[noreturn]] void badParam(const std::string& context, const char* name, const json& v,
                           const char* expected) {
  throw ConfigError(context, name, describe(v), expected);
}
}  // namespace
void assignParam(const std::string& context, const char* name, const json& v, double& out) {
  if (!v.is_number()) badParam(context, name, v, "a number");
  out = v.get<double>();
}
void assignParam(const std::string& context, const char* name, const json& v, float& out) {
  if (!v.is_number() || std::abs(v.get<double>()) > std::numeric_limits<float>::max())
    badParam(context, name, v, "a number within the range of a float");
  out = v.get<float>();
}
void assignParam(const std::string& context, const char* name, const json& v, int& out) {
  if (!v.is_number_integer() || !fitsInt(v)) badParam(context, name, v, "an integer within +-2147483647");
  out = v.get<int>();
}
void assignParam(const std::string& context, const char* name, const json& v, bool& out) {
  if (!v.is_boolean()) badParam(context, name, v, "true or false");
  out = v.get<bool>();
}
void assignParam(const std::string& context, const char* name, const json& v, std::string& out) {
  if (!v.is_string()) badParam(context, name, v, "a string");
  out = v.get<std::string>();
}
}  // namespace detail

}  // namespace mabdi
