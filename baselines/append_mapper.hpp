#pragma once
// Append everything: the traditional mesh method. Every frame is triangulated on the image grid
// (invalid and discontinuity pixels removed, nothing classified) and appended to one OpenMesh
// mesh, so the map grows linearly with the number of frames.
#include <memory>
#include <string>

#include "core/mapper.hpp"
#include "mabdi/triangulate.hpp"
#include "mabdi/map_update.hpp"
#include "sensor/ray_scene.hpp"

namespace mabdi {

struct AppendParams {
  double discontinuity_m = 0.01;  // neighbour |dz| above this (x z^2 when scaled) is a jump
  bool scale_by_z2 = true;        // 0.01 z^2 m equals the reference's 0.01 z-buffer threshold

  template <class V>
  void forEachField(V&& v) {
    v("discontinuity_m", discontinuity_m);
    v("scale_by_z2", scale_by_z2);
  }
  void validate() const;
};

class AppendMapper : public Mapper {
 public:
  explicit AppendMapper(const AppendParams& params = {});
  FrameResult integrate(const Frame& frame) override;
  MapStats stats() const override;
  TriangleMesh extractMesh() override;
  void reset() override;
  std::string name() const override { return "append"; }
  json params() const override { return paramsToJson(params_); }
  bool meshGrowsByAppending() const override { return true; }  // each frame's triangles go at the end
  /// Ray casts of the map for a front end: at the first call the map so far becomes one Embree
  /// object, and from then on every frame's surface is added as one more (an instanced scene, one
  /// BVH build per frame over that frame's triangles, timed as the stage "rays"). A plain append
  /// run never calls it and keeps no BVH.
  bool renderExpected(const Intrinsics& K, const Isometry3d& T_W_C, DepthImage& out) override;

 private:
  AppendParams params_;
  OmMesh mesh_;
  std::unique_ptr<RayScene> rays_;
};

}  // namespace mabdi
