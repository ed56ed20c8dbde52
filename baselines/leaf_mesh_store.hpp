#pragma once
// The store of the TSDF's incremental meshing (tsdf_mapper.cpp), apart from OpenVDB: a leaf's
// share of the mesh (the points' table is core/key_counts.hpp).
#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "core/key_counts.hpp"
#include "core/types.hpp"

namespace mabdi {

/// One leaf's share of the mesh: its polygons' triangles over the points they use (each point
/// once per leaf, in the order the polygons first use them), and each point's identity: the
/// mesher's cell and edge group that made it, so that a point that several leaves use counts once,
/// as the one point that volumeToMesh makes for it.
struct LeafMesh {
  std::vector<Vec3f> points;
  std::vector<PointKey> keys;  // per point: (cell x, cell y, 4 cell z + group)
  std::vector<std::array<std::uint32_t, 3>> tris;
  std::size_t bytes() const {
    return points.capacity() * sizeof(Vec3f) + keys.capacity() * sizeof(PointKey) + tris.capacity() * sizeof(tris[0]);
  }
};

}  // namespace mabdi
