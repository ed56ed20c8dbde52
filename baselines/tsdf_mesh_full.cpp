// The full extraction: volumeToMesh of the whole grid under the min_weight surface mask.
#include <openvdb/tools/VolumeToMesh.h>

#include "baselines/tsdf_vdb.hpp"

namespace mabdi {
using namespace tsdf_detail;

namespace {
// volumeToMesh (isovalue 0, no adaptivity) of `grid` under `mask`; quads are split into two
// triangles (a0 a1 a2, a0 a2 a3). `emit(corners, n)` gets each polygon's n = 3 or 4 corner indices
// into `points`, in the mesher's order.
template <class Emit>
void meshUnderMask(const FloatGrid& grid, const BoolGrid::Ptr& mask, std::vector<Vec3f>& points, Emit&& emit) {
  points.clear();
  if (mask->tree().empty()) return;
  openvdb::tools::VolumeToMesh mesher(0.0, 0.0);
  mesher.setSurfaceMask(mask);
  mesher(grid);
  points.resize(mesher.pointListSize());
  const auto& pts = mesher.pointList();
  for (std::size_t i = 0; i < mesher.pointListSize(); ++i) points[i] = Vec3f(pts[i].x(), pts[i].y(), pts[i].z());
  auto& pools = mesher.polygonPoolList();
  for (std::size_t n = 0; n < mesher.polygonPoolListSize(); ++n) {
    const auto& pool = pools[n];
    for (std::size_t q = 0; q < pool.numQuads(); ++q) {
      const auto& a = pool.quad(q);
      const std::uint32_t c[4] = {a[0], a[1], a[2], a[3]};
      emit(c, 4);
    }
    for (std::size_t t = 0; t < pool.numTriangles(); ++t) {
      const auto& a = pool.triangle(t);
      const std::uint32_t c[4] = {a[0], a[1], a[2], 0};
      emit(c, 3);
    }
  }
}
}  // namespace

TriangleMesh TsdfMapper::meshOfGrid() const {
  const float min_w = static_cast<float>(params_.min_weight);
  std::vector<const FloatLeaf*> wleaves;
  impl_->weight->tree().getNodes(wleaves);
  std::vector<VoxelMask> masks(wleaves.size());
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, wleaves.size(), 8), [&](const tbb::blocked_range<std::size_t>& br) {
    auto acc = impl_->weight->getConstUnsafeAccessor();
    for (std::size_t b = br.begin(); b < br.end(); ++b) masks[b] = surfaceMaskOfLeaf(*wleaves[b], acc, min_w);
  });
  BoolGrid::Ptr mask = BoolGrid::create(false);
  mask->setTransform(impl_->tsdf->transform().copy());
  {
    auto ma = mask->getAccessor();
    for (std::size_t b = 0; b < wleaves.size(); ++b)
      if (!masks[b].isOff()) ma.touchLeaf(wleaves[b]->origin())->setValueMask(masks[b]);
  }
  TriangleMesh out;
  meshUnderMask(*impl_->tsdf, mask, out.vertices_W, [&](const std::uint32_t* c, int n) {
    out.triangles.push_back({c[0], c[1], c[2]});
    if (n == 4) out.triangles.push_back({c[0], c[2], c[3]});
  });
  // volumeToMesh may leave points that no polygon uses; drop them.
  std::vector<std::uint32_t> remap(out.vertices_W.size(), 0);
  for (const auto& t : out.triangles)
    for (auto id : t) remap[id] = 1;
  std::vector<Vec3f> kept;
  for (std::size_t i = 0; i < remap.size(); ++i)
    if (remap[i]) {
      remap[i] = static_cast<std::uint32_t>(kept.size());
      kept.push_back(out.vertices_W[i]);
    }
  for (auto& t : out.triangles)
    for (auto& id : t) id = remap[id];
  out.vertices_W = std::move(kept);
  return out;
}

}  // namespace mabdi
