#pragma once
// The MABDI mapper, one frame as the pipeline of its stages (mabdi/steps.hpp): the frame, its
// expected depth from the map so far, classify, triangulate the novel pixels (the image grid, or
// sampled vertices with Delaunay connectivity), update the map (add; with removal, also remove).
#include <memory>
#include <string>

#include "core/mapper.hpp"
#include "mabdi/mabdi_params.hpp"

namespace mabdi {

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
  /// Its own rays (the map's Embree copy).
  bool renderExpected(const Intrinsics& K, const Isometry3d& T_W_C, DepthImage& out) override;
  /// The map's own rays.
  std::optional<double> layersAt(const Intrinsics& K, const Isometry3d& T_W_C, int stride_px, double window_m) override {
    return map_->rays().layers(K, T_W_C, stride_px, static_cast<float>(window_m));
  }

  const OmMesh& mesh() const { return map_->mesh(); }
  /// The map's ray-cast copy (per-patch Embree scenes under a top-level scene).
  const RayScene& mapRays() const { return map_->rays(); }

 private:
  /// removal.method immediate without a sensor model: the proposal's four sets, D_r removed at once.
  FrameResult integrateAdaptive(const Frame& frame);
  /// The thesis' pipeline (no removal, no evidence, no sensor model; either units).
  FrameResult integrateThesis(const Frame& frame);
  /// The pipeline with evidence or a sensor model (either units): expected depth with bounded rays, the band's sets,
  /// vertex update, evidence and its removals, triangulation, map update.
  FrameResult integrateEvidence(const Frame& frame);
  std::size_t removeByEvidence(const Frame& frame, const DepthUnits& u, const ModeThresholds& mt, double free_space,
                               const EvidenceParams& evp, std::size_t& n_conflict_px, FrameResult& r);
  std::size_t deferFlickering(const Frame& frame);
  /// Stage 0 (clean.enabled): `frame` with its depth cleaned into cleaned_, counters into `r`.
  const Frame& cleanFrame(const Frame& frame, FrameResult& r);
  /// Re-casts the conflict pixels whose faces were removed and classifies them anew.
  void recastRemoved(const Frame& frame, const DepthUnits& u, const ModeThresholds& mt);
  /// Step 3 for either triangulation, of the `novel` pixels (sampled) or the `usable` corners
  /// (grid); fills tri_pixel_ and the triangulation's counters.
  TriangleMesh triangulate(const Frame& frame, const PixelMask& novel, const PixelMask& usable, FrameResult& r);
  /// The crack pixels of the map seen from this frame, timed apart from the method (untimed_ms).
  void measureCracks(const Frame& frame, FrameResult& r) const;
  /// Step 4 for D_s (adapt.method qem or kalman): the supporting measurements refine the map's vertices.
  void adaptVertices(const Frame& frame, FrameResult& r);
  /// Step 4 for D_u and D_n: adds S (with its vertices' first observations for qem).
  std::size_t addSurface(const Frame& frame, const TriangleMesh& S);

  MabdiParams params_;
  std::unique_ptr<MeshMap> map_;
  RayHits expected_;
  ClassifyResult classified_;              // the thesis pipeline: reused from frame to frame
  AdaptiveClassification classification_;  // removal or evidence: reused from frame to frame
  PixelMask usable_;                       // removal or evidence: reused from frame to frame
  PixelMask novel_;                        // adaptive, sampled: reused from frame to frame
  std::vector<std::uint32_t> tri_pixel_;
  std::vector<std::uint32_t> vertex_pixel_;
  Frame cleaned_;                          // clean.enabled: the frame as the stages see it
  Frame previous_;                         // triangulate.temporal_agreement: the frame before, as the stages saw it
  bool has_previous_ = false;
  std::vector<float> weight_;              // clean.enabled with periphery weights
  std::vector<std::vector<std::uint8_t>> gone_;  // evidence: the faces to remove, per map object
  PixelMask confirmed_;                    // evidence: conflicts onto trusted geometry (reused)
  int frame_counter_ = 0;  // frames integrated since reset
};

}  // namespace mabdi
