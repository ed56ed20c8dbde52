#include "core/errors.hpp"

namespace mabdi {

ConfigError::ConfigError(const std::string& file, const std::string& field, const std::string& got,
                         const std::string& expected)
    : Error((file.empty() ? std::string("<input>") : file) + ": field '" + field + "': got " + got +
            "; expected " + expected) {}

}  // namespace mabdi
