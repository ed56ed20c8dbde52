#pragma once
// A 64-bit FNV-1a hash of bytes, strings and files: the ids and cache keys of cells
// (harness/sweep/cells.hpp). Not cryptographic: it tells versions apart, it does not defend against
// collisions made on purpose.
#include <cstdint>
#include <string>
#include <string_view>

namespace mabdi {

class Hasher {
 public:
  Hasher& add(std::string_view bytes) {
    for (unsigned char c : bytes) {
      h_ ^= c;
      h_ *= 0x100000001b3ULL;
    }
    return *this;
  }
  /// A field: its length first, so that ("ab", "c") and ("a", "bc") differ.
  Hasher& field(std::string_view bytes) { return add(std::to_string(bytes.size()) + ":").add(bytes); }
  /// The file's bytes (false when it cannot be read: nothing is added but its name's absence).
  bool addFile(const std::string& path);
  std::uint64_t value() const { return h_; }
  /// The hash as `digits` lower-case hex digits (at most 16).
  std::string hex(int digits = 16) const;

 private:
  std::uint64_t h_ = 0xcbf29ce484222325ULL;
};

}  // namespace mabdi
