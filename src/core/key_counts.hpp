#pragma once
// A flat hash table of three-word keys with a count each (TSDF mesh points, reference-cloud cells).
#include <cstddef>
#include <cstdint>
#include <vector>

#include "core/types.hpp"

namespace mabdi {

/// Three 32-bit words: a point's coordinates bit for bit (pointKey), or a grid cell's indices.
struct PointKey {
  std::uint32_t x, y, z;
  bool operator==(const PointKey& o) const { return x == o.x && y == o.y && z == o.z; }
};
/// A position bit for bit: the same TSDF cell meshed in two extractions gives the same point.
PointKey pointKey(const Vec3f& p);

/// Distinct keys and a count for each: open addressing with linear probing, deletion by backward
/// shift (no tombstones). Hot tables: the TSDF's incremental mesh counts the leaves that use each
/// point (300,000 updates a frame on bunnies_noise), the reference cloud looks up each hit point's
/// block of cells (300,000 a frame at 640 x 480); a node-based map paid for each with an allocation.
class PointCounts {
 public:
  void add(const PointKey& k);     // count + 1 (k enters with 1)
  void remove(const PointKey& k);  // count - 1; k leaves at 0
  /// add() / remove() of each key in turn, with each key's home slot fetched a few keys ahead: a
  /// table of 800,000 points is larger than the cache, and a lookup that waits for memory costs
  /// most of its time (the TSDF's store step, 600,000 updates a frame).
  void addAll(const std::vector<PointKey>& keys);
  void removeAll(const std::vector<PointKey>& keys);
  /// True if k was absent (it enters with count 1); false, and nothing changes, if present.
  bool insert(const PointKey& k) {
    const std::size_t before = size_;
    getOrSet(k, 1);
    return size_ > before;
  }
  /// The count of k if k is present; else k enters with `value` (non-zero), which is returned.
  std::uint32_t getOrSet(const PointKey& k, std::uint32_t value);
  void reserve(std::size_t n);
  std::size_t size() const { return size_; }
  std::size_t bytes() const { return slots_.capacity() * sizeof(Slot); }
  void clear();

 private:
  struct Slot {
    PointKey key{0, 0, 0};
    std::uint32_t count = 0;  // 0: empty
  };
  std::vector<Slot> slots_;
  std::size_t size_ = 0;
  std::size_t mask() const { return slots_.size() - 1; }
  std::size_t home(const PointKey& k) const;
  std::size_t find(const PointKey& k) const;  // k's slot, or the empty slot where it would go
  void grow();
};

}  // namespace mabdi
