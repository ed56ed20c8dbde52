#pragma once
// Error kinds of mabdi-bench. Every message names the file, field or value at fault and the
// expected form, so that a user can fix the input without reading the code.
#include <stdexcept>
#include <string>

namespace mabdi {

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& what) : std::runtime_error(what) {}
};

/// Malformed or impossible configuration: scene, suite or parameter files and values.
class ConfigError : public Error {
 public:
  explicit ConfigError(const std::string& what) : Error(what) {}
  /// "<file>: field '<field>': got <got>; expected <expected>"
  ConfigError(const std::string& file, const std::string& field, const std::string& got,
              const std::string& expected);
};

/// Missing, unreadable or corrupt files.
class IoError : public Error {
 public:
  explicit IoError(const std::string& what) : Error(what) {}
};

/// An error reported by Embree's device error callback, raised after the failing call.
class EmbreeError : public Error {
 public:
  explicit EmbreeError(const std::string& what) : Error(what) {}
};

/// A map exceeded its memory budget (the harness marks the method "budget").
class BudgetExceeded : public Error {
 public:
  explicit BudgetExceeded(const std::string& what) : Error(what) {}
};

}  // namespace mabdi
