#include "core/key_counts.hpp"

#include <algorithm>
#include <cstring>

namespace mabdi {

PointKey pointKey(const Vec3f& p) {
  PointKey k;
  std::memcpy(&k.x, &p.x(), 4);
  std::memcpy(&k.y, &p.y(), 4);
  std::memcpy(&k.z, &p.z(), 4);
  return k;
}

std::size_t PointCounts::home(const PointKey& k) const {
  std::uint64_t h = (static_cast<std::uint64_t>(k.x) << 32) ^ (static_cast<std::uint64_t>(k.y) << 16) ^ k.z;
  h ^= h >> 33;
  h *= 0xff51afd7ed558ccdull;
  h ^= h >> 33;
  return static_cast<std::size_t>(h) & mask();
}

std::size_t PointCounts::find(const PointKey& k) const {
  std::size_t i = home(k);
  while (slots_[i].count && !(slots_[i].key == k)) i = (i + 1) & mask();
  return i;
}

void PointCounts::add(const PointKey& k) {
  if ((size_ + 1) * 2 > slots_.size()) grow();
  const std::size_t i = find(k);
  if (!slots_[i].count) {
    slots_[i].key = k;
    ++size_;
  }
  ++slots_[i].count;
}

void PointCounts::remove(const PointKey& k) {
  if (slots_.empty()) return;
  std::size_t i = find(k);
  if (!slots_[i].count || --slots_[i].count) return;
  --size_;
  for (std::size_t j = (i + 1) & mask(); slots_[j].count; j = (j + 1) & mask()) {
    const std::size_t h = home(slots_[j].key);
    // Slot j may fill the hole at i unless its home lies cyclically in (i, j].
    const bool stays = i <= j ? (h > i && h <= j) : (h > i || h <= j);
    if (stays) continue;
    slots_[i] = slots_[j];
    i = j;
  }
  slots_[i].count = 0;
}

namespace {
constexpr std::size_t kPrefetchAhead = 8;
}

void PointCounts::addAll(const std::vector<PointKey>& keys) {
  if (keys.empty()) return;
  if (slots_.empty()) grow();  // the first add() would: a slot must exist to be fetched
  for (std::size_t i = 0; i < keys.size(); ++i) {
    if (i + kPrefetchAhead < keys.size()) __builtin_prefetch(&slots_[home(keys[i + kPrefetchAhead])], 1);
    add(keys[i]);
  }
}

void PointCounts::removeAll(const std::vector<PointKey>& keys) {
  if (slots_.empty()) return;
  for (std::size_t i = 0; i < keys.size(); ++i) {
    if (i + kPrefetchAhead < keys.size()) __builtin_prefetch(&slots_[home(keys[i + kPrefetchAhead])], 1);
    remove(keys[i]);
  }
}

std::uint32_t PointCounts::getOrSet(const PointKey& k, std::uint32_t value) {
  if ((size_ + 1) * 2 > slots_.size()) grow();
  const std::size_t i = find(k);
  if (slots_[i].count) return slots_[i].count;
  slots_[i].key = k;
  slots_[i].count = value;
  ++size_;
  return value;
}

void PointCounts::reserve(std::size_t n) {
  while (slots_.size() < 2 * n) grow();
}

void PointCounts::clear() {
  slots_.clear();
  size_ = 0;
}

void PointCounts::grow() {
  std::vector<Slot> old = std::move(slots_);
  slots_.assign(std::max<std::size_t>(1024, old.size() * 2), Slot());
  size_ = 0;
  for (const Slot& s : old)
    if (s.count) {
      slots_[find(s.key)] = s;
      ++size_;
    }
}

}  // namespace mabdi
