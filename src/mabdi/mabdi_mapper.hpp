#pragma once
// The MABDI mapper: expected depth from the map so far, classify, triangulate the novel pixels on
// the image grid, append. Each frame's novel surface is its own Embree scene under a top-level
// scene of instances, so a frame costs O(new triangles), never a rebuild over all of M.
#include <memory>
#include <string>

#include "core/mapper.hpp"
#include "mabdi/steps.hpp"

namespace mabdi {

struct MabdiParams {
  std::string mode = "reference";  // reference | metric
  double classify_zbuf = 0.01;
  double discontinuity_zbuf = 0.01;
  double far_plane_zbuf = 0.99;
  double classify_m = 0.01;
  double discontinuity_m = 0.01;
  bool scale_by_z2 = true;
  int patch_px = 32;  // novel surfaces enter the map's BVH as patches of patch_px^2 image pixels

  template <class V>
  void forEachField(V&& v) {
    v("mode", mode);
    v("classify_zbuf", classify_zbuf);
    v("discontinuity_zbuf", discontinuity_zbuf);
    v("far_plane_zbuf", far_plane_zbuf);
    v("classify_m", classify_m);
    v("discontinuity_m", discontinuity_m);
    v("scale_by_z2", scale_by_z2);
    v("patch_px", patch_px);
  }
  /// Throws ConfigError naming the field and the expected range.
  void validate() const;
  ClassifyParams classifyParams() const;
};

class MabdiMapper : public Mapper {
 public:
  explicit MabdiMapper(const MabdiParams& params = {});
  ~MabdiMapper() override;
  FrameResult integrate(const Frame& frame) override;
  MapStats stats() const override;
  TriangleMesh extractMesh() override;
  void reset() override;
  std::string name() const override { return "mabdi"; }
  json params() const override { return paramsToJson(params_); }

  const OmMesh& mesh() const { return mesh_; }
  /// The map's ray-cast copy (per-patch Embree scenes under a top-level scene).
  const RayScene& mapRays() const { return *map_rays_; }

 private:
  MabdiParams params_;
  OmMesh mesh_;
  std::unique_ptr<RayScene> map_rays_;
  RayHits expected_;
  std::vector<std::uint32_t> tri_pixel_;
};

}  // namespace mabdi
