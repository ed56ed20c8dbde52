#pragma once
// Step 3 of a MABDI frame: the novel surface S as triangles, back-projected to the world.
//   * triangulateGrid (the 2016 thesis, and the append-everything baseline): the image grid;
//   * triangulateSampled (the 2013 proposal, mabdi/triangulate_sampled.hpp): sampled vertices,
//     Delaunay connectivity, borders joined to the map.
#include <cstdint>
#include <vector>

#include "core/mesh.hpp"
#include "core/types.hpp"
#include "mabdi/classify.hpp"

namespace mabdi {

/// Step 3 (grid): every 2x2 block gives (p, p+1, p+W) and (p+1, p+W+1, p+W), p = row*W + col; a
/// triangle is kept iff its three pixels are usable. Unreferenced vertices are dropped. World frame.
/// If `tri_pixel` is given it receives, per triangle, the index p of its 2x2 block's top-left pixel;
/// `vertex_pixel`, per vertex, its pixel.
TriangleMesh triangulateGrid(const DepthImage& D, const PixelMask& usable, const Intrinsics& K,
                             const Isometry3d& T_W_C, std::vector<std::uint32_t>* tri_pixel = nullptr,
                             std::vector<std::uint32_t>* vertex_pixel = nullptr);

}  // namespace mabdi
