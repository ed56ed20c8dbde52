#include "core/hash.hpp"

#include <fstream>

namespace mabdi {

bool Hasher::addFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    field("missing file");
    return false;
  }
  char buf[1 << 16];
  while (in) {
    in.read(buf, sizeof buf);
    add(std::string_view(buf, static_cast<std::size_t>(in.gcount())));
  }
  return true;
}

std::string Hasher::hex(int digits) const {
  static const char* kHex = "0123456789abcdef";
  std::string out(16, '0');
  std::uint64_t v = h_;
  for (int i = 15; i >= 0; --i, v >>= 4) out[static_cast<std::size_t>(i)] = kHex[v & 0xF];
  return out.substr(0, static_cast<std::size_t>(digits < 1 ? 1 : digits > 16 ? 16 : digits));
}

}  // namespace mabdi
