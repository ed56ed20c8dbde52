#pragma once
// The store of the TSDF's incremental meshing (tsdf_mapper.cpp), apart from OpenVDB: a leaf's
// share of the mesh, and the rule that gives a polygon's voxel (the points' table is
// core/key_counts.hpp).
#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "core/key_counts.hpp"
#include "core/types.hpp"

namespace mabdi {

/// One leaf's share of the mesh: its polygons' triangles over the points they use (each point
/// once per leaf, in the mesher's order).
struct LeafMesh {
  std::vector<Vec3f> points;
  std::vector<std::array<std::uint32_t, 3>> tris;
  std::size_t bytes() const { return points.capacity() * sizeof(Vec3f) + tris.capacity() * sizeof(tris[0]); }
};

namespace detail {
/// The voxel whose edge made a quad of volumeToMesh, from its corners (world, `inv_vs` = 1 / voxel
/// size). The mesher makes a quad for a voxel edge with a sign change, from the points of the four
/// cells around that edge (a cell spans voxels v .. v + 1, and its point lies inside it): along the
/// edge's axis the four cells share their coordinate, across it they take two neighbouring values,
/// and the edge's voxel has the larger of each. Returns false for a triangle (n = 3) or if the
/// corners' cells do not show that pattern (a point on a cell face).
bool polygonVoxel(const Vec3f* corners, int n, double inv_vs, int voxel[3]);
}  // namespace detail

}  // namespace mabdi
