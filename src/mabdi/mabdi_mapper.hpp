#pragma once
// The MABDI mapper, one frame as the pipeline of its stages (mabdi/steps.hpp): the frame, its
// expected depth from the map so far, classify, triangulate the novel pixels (the image grid, or
// sampled vertices with Delaunay connectivity), update the map (add; adaptive mode also removes).
#include <memory>
#include <string>

#include "core/mapper.hpp"
#include "mabdi/clean_input.hpp"
#include "mabdi/evidence.hpp"
#include "mabdi/steps.hpp"
#include "mabdi/vertex_filter.hpp"
#include "mabdi/vertex_update.hpp"

namespace mabdi {

struct MabdiParams {
  /// reference | metric | adaptive. adaptive = reference's additions plus the 2013 proposal's
  /// removals: D_u and D_n are triangulated and appended, the map triangles behind D_r removed.
  std::string mode = "reference";
  double classify_zbuf = 0.01;
  double discontinuity_zbuf = 0.01;
  double far_plane_zbuf = 0.99;
  double classify_m = 0.01;
  double discontinuity_m = 0.01;
  bool scale_by_z2 = true;
  int patch_px = 64;   // novel surfaces enter the map's BVH as patches of patch_px^2 image pixels
  std::string bvh_quality = "medium";  // Embree build quality of the patches: low | medium | high
  bool bvh_compact = false;            // compact patch BVHs: less memory, somewhat slower rays
  int min_blob_px = 100;      // adaptive: smaller D_n / D_r regions count as supporting
  int removal_erode_px = 2;   // adaptive: D_r is opened by this many pixels before blob analysis
  /// adaptive: D_r candidates that overhang a supporting pixel on a foreground edge of D at most
  /// this many pixels away are no evidence (the map's rim over a silhouette). 0 disables.
  int removal_edge_guard_px = 5;
  /// adaptive: for this many frames after a patch lost faces to a removal, D_r pixels whose rays hit
  /// it are removals whatever their blob size (the rest of a vanished object, seen in slivers
  /// from new poses). 0 disables.
  int removal_memory_frames = 10;
  /// adaptive: after the D_r rays, also delete every face whose three vertices project onto
  /// measurements behind them (free space), hit by a ray or not (MeshMap::removeFreeSpaceFaces).
  /// Off by default: one pass over the map's vertices per frame (bunnies_noise: 8 ms, +38% frame
  /// time); the proposal suite's moving objects need it.
  bool removal_free_space_faces = false;
  /// The free-space rule's threshold in z-buffer units; 0: classify_zbuf. Three vertices must all
  /// pass it, so it can be lower than the per-pixel classification's.
  double removal_free_space_zbuf = 0;
  double gc_fraction = 0.1;   // adaptive: garbage-collect OpenMesh when this share of faces is deleted
  bool miss_is_free_space = false;  // adaptive: a pixel with no measurement is free space to the far limit
  /// grid | sampled. grid: the thesis' pixel-grid triangles (with reference's corner rule);
  /// sampled: the proposal's feature-driven vertices with Delaunay connectivity, joined to the map.
  std::string triangulation = "grid";
  // sampled (mabdi/triangulate_sampled.hpp):
  double sensor_sigma_zbuf = 0.002;  // the sensor's noise in z-buffer units (reference, adaptive)
  double sensor_sigma_m = 0.002;     // metric: in metres (times z^2 when scale_by_z2)
  double max_error_sigmas = 1.5;     // greedy refinement tolerance in sensor sigmas; 0: none
  double sample_floor = 0.002;       // vertex probability of an inner novel pixel without features
  double sample_gain = 0.05;         // probability per unit of F / F_noise above 1.5
  int feature_small_px = 1;          // K_S spacing
  int feature_large_px = 4;          // K_L spacing
  double feature_sigma_px = 1.5;     // K_G
  bool smooth_vertices = true;       // vertex depth: symmetric mean of D over its surface's 8-neighbours
  int min_region_px = 4;             // smaller novel regions (8-connected) are not meshed
  bool join_borders = true;          // new regions start on the map's surface (no cracks)
  bool prune_contours = false;       // straight runs of a region's outline are no vertices
  int seed = 1;                      // of the vertex sampling
  /// The map's patches are merged into one BVH once those added since the last merge hold this
  /// share of its triangles (MeshMapParams::merge_ratio); 0: never; -1: 0.25 for sampled, never
  /// for grid (whose millions of pixel triangles cost more to merge than the merge saves).
  double merge_ratio = -1;
  /// ... and whenever more than this many patches are live (a bound on the Embree objects, whose
  /// per-object memory the long runs show); 0: no bound.
  int max_patches = 1024;
  /// none | qem. qem: every supporting measurement refines the vertices of the face its ray hits
  /// (probabilistic quadrics, mabdi/vertex_update.hpp), in OpenMesh and in the rays alike.
  std::string vertex_update = "none";
  int qem_normal_px = 3;            // the normal of D from its inverse-depth gradient over +-this
  int qem_stride_px = 2;            // a measurement every this many pixels in rows and columns
  double qem_max_move_sigmas = 3.0; // a vertex stays within this many axial sigmas of its creation
  double qem_min_move_sigmas = 0.05;  // shorter moves are not made
  double qem_min_sigma_n = 1.0;     // the least normal sigma (rad) of a measurement's quadric
  // ---- real sensors (the sensor's noise, input cleaning, evidence): every mode can use them ----
  /// none: the thresholds above, in the mode's units. auto: the sensor model the frames come with
  /// (a simulator's noise, a recording's camera.json or its fr1/fr2/fr3 preset); or a model by name
  /// (zbuffer, kinect, kinect_nguyen, coefficients: core/sigma_model.hpp). With a model every
  /// threshold is stated in its sigma(z) at each pixel: classification (classify_sigmas), free
  /// space (free_space_sigmas), discontinuities (discontinuity_sigmas), the greedy tolerance
  /// (max_error_sigmas) and the vertex move bounds (qem_*_move_sigmas).
  std::string sensor_model = "none";
  double sensor_c0_m = 0.0012;     // coefficients: sigma = c0 + c2 (z - z0)^2
  double sensor_c2_per_m = 0.0019;
  double sensor_z0_m = 0.4;
  double pose_sigma_mm = -1;       // the poses' error, translation; -1: as the frames say
  double pose_sigma_deg = -1;      // ... rotation; -1: as the frames say
  double sigma_floor_mm = 0.5;     // the least sigma (a noise-free source: float rounding)
  /// A measurement within this many sigmas of the map supports it: 5, the 2016 reference's ratio of
  /// its threshold to its noise (0.01 / 0.002 in z-buffer units).
  double classify_sigmas = 5;
  double free_space_sigmas = 5;    // one beyond the map by more sees through it (a conflict)
  double discontinuity_sigmas = 5; // neighbours farther apart (in the sensor's own noise) are two surfaces
  /// Input cleaning (mabdi/clean_input.hpp), a stage before the expected depth.
  bool clean_input = false;
  double clean_max_angle_deg = 85;   // SurfelMeshing
  double clean_edge_sigmas = 3;
  double clean_edge_slope_deg = 75;
  int clean_erode_px = 2;            // SurfelMeshing
  bool clean_erode_both_sides = false;  // false: only the far side of an edge is dropped and eroded
  int clean_min_neighbours = 5;
  double clean_bilateral_px = 0;     // > 0: normals from a bilateral-smoothed copy (SurfelMeshing: 3)
  double clean_periphery_px = 0;     // > 0: weights fall off past this radius (ScalableFusion: 300)
  /// > 0: a novel pixel is meshed only where the frame before measured the same within this share
  /// of its depth (SurfelMeshing: 2%, over its neighbouring frames); it waits a frame otherwise.
  double temporal_agreement = 0;
  /// Evidence per face (mabdi/evidence.hpp): new faces provisional, removal by conflicts over frames.
  bool evidence = false;
  int trust_frames = 10;     // ElasticFusion
  int expire_frames = 20;    // ElasticFusion
  int conflict_frames = 2;
  int support_cap = 5;       // conflicts must outnumber supports (up to this cap: SurfelMeshing 5) to remove; 0: a support clears them
  int evidence_stride_px = 2;
  /// With evidence: remove the faces it condemns or lets expire; false: keep every face (the
  /// evidence still decides what is trusted), to measure what removal costs or gains.
  bool evidence_removal = true;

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
    v("bvh_quality", bvh_quality);
    v("bvh_compact", bvh_compact);
    v("min_blob_px", min_blob_px);
    v("removal_erode_px", removal_erode_px);
    v("removal_edge_guard_px", removal_edge_guard_px);
    v("removal_memory_frames", removal_memory_frames);
    v("removal_free_space_faces", removal_free_space_faces);
    v("removal_free_space_zbuf", removal_free_space_zbuf);
    v("gc_fraction", gc_fraction);
    v("miss_is_free_space", miss_is_free_space);
    v("triangulation", triangulation);
    v("sensor_sigma_zbuf", sensor_sigma_zbuf);
    v("sensor_sigma_m", sensor_sigma_m);
    v("max_error_sigmas", max_error_sigmas);
    v("sample_floor", sample_floor);
    v("sample_gain", sample_gain);
    v("feature_small_px", feature_small_px);
    v("feature_large_px", feature_large_px);
    v("feature_sigma_px", feature_sigma_px);
    v("smooth_vertices", smooth_vertices);
    v("min_region_px", min_region_px);
    v("join_borders", join_borders);
    v("prune_contours", prune_contours);
    v("seed", seed);
    v("merge_ratio", merge_ratio);
    v("max_patches", max_patches);
    v("vertex_update", vertex_update);
    v("qem_normal_px", qem_normal_px);
    v("qem_stride_px", qem_stride_px);
    v("qem_max_move_sigmas", qem_max_move_sigmas);
    v("qem_min_move_sigmas", qem_min_move_sigmas);
    v("qem_min_sigma_n", qem_min_sigma_n);
    v("sensor_model", sensor_model);
    v("sensor_c0_m", sensor_c0_m);
    v("sensor_c2_per_m", sensor_c2_per_m);
    v("sensor_z0_m", sensor_z0_m);
    v("pose_sigma_mm", pose_sigma_mm);
    v("pose_sigma_deg", pose_sigma_deg);
    v("sigma_floor_mm", sigma_floor_mm);
    v("classify_sigmas", classify_sigmas);
    v("free_space_sigmas", free_space_sigmas);
    v("discontinuity_sigmas", discontinuity_sigmas);
    v("clean_input", clean_input);
    v("clean_max_angle_deg", clean_max_angle_deg);
    v("clean_edge_sigmas", clean_edge_sigmas);
    v("clean_edge_slope_deg", clean_edge_slope_deg);
    v("clean_erode_px", clean_erode_px);
    v("clean_erode_both_sides", clean_erode_both_sides);
    v("clean_min_neighbours", clean_min_neighbours);
    v("clean_bilateral_px", clean_bilateral_px);
    v("clean_periphery_px", clean_periphery_px);
    v("temporal_agreement", temporal_agreement);
    v("evidence", evidence);
    v("trust_frames", trust_frames);
    v("expire_frames", expire_frames);
    v("conflict_frames", conflict_frames);
    v("support_cap", support_cap);
    v("evidence_stride_px", evidence_stride_px);
    v("evidence_removal", evidence_removal);
  }
  /// Throws ConfigError naming the field and the expected range.
  void validate() const;
  ClassifyParams classifyParams() const;
  AdaptiveParams adaptiveParams() const;
  /// The units and thresholds of the mode, for the stages after classification; with a sensor
  /// model, in sigmas of the model for `frame` (sensorSigma).
  ModeThresholds modeThresholds(const Frame* frame = nullptr) const;
  /// The sensor model for a frame: none, the frame's own (auto) or the named one, with the pose
  /// error given or the frame's; kNone without a sensor model.
  SigmaModel sensorSigma(const Frame& frame) const;
  SampledParams sampledParams(const Frame* frame = nullptr) const;
  CrackParams crackParams(const Frame* frame = nullptr) const;
  VertexUpdateParams vertexUpdateParams(const Frame* frame = nullptr) const;
  VertexFilterParams vertexFilterParams(const Frame* frame = nullptr) const;
  CleanParams cleanParams() const;
  EvidenceParams evidenceParams() const;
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
  FrameResult integrateAdaptive(const Frame& frame);
  /// The thesis' pipeline (reference and metric modes without a sensor model).
  FrameResult integrateThesis(const Frame& frame);
  /// The pipeline with evidence (any mode): expected depth with bounded rays, the band's sets,
  /// vertex update, evidence and its removals, triangulation, map update.
  FrameResult integrateEvidence(const Frame& frame);
  std::size_t removeByEvidence(const Frame& frame, const DepthUnits& u, const ModeThresholds& mt, double free_space,
                               const EvidenceParams& evp, std::size_t& n_conflict_px, FrameResult& r);
  std::size_t deferFlickering(const Frame& frame);
  /// Stage 0 (clean_input): `frame` with its depth cleaned into cleaned_, counters into `r`.
  const Frame& cleanFrame(const Frame& frame, FrameResult& r);
  /// Re-casts the conflict pixels whose faces were removed and classifies them anew.
  void recastRemoved(const Frame& frame, const DepthUnits& u, const ModeThresholds& mt);
  /// Step 3 for either triangulation, of the `novel` pixels (sampled) or the `usable` corners
  /// (grid); fills tri_pixel_ and the triangulation's counters.
  TriangleMesh triangulate(const Frame& frame, const PixelMask& novel, const PixelMask& usable, FrameResult& r);
  /// The crack pixels of the map seen from this frame, timed apart from the method (untimed_ms).
  void measureCracks(const Frame& frame, FrameResult& r) const;
  /// Step 4 for D_s (vertex_update qem): the supporting measurements refine the map's vertices.
  void adaptVertices(const Frame& frame, FrameResult& r);
  /// Step 4 for D_u and D_n: adds S (with its vertices' first observations for qem).
  std::size_t addSurface(const Frame& frame, const TriangleMesh& S);

  MabdiParams params_;
  std::unique_ptr<MeshMap> map_;
  RayHits expected_;
  ClassifyResult classified_;              // reference / metric: reused from frame to frame
  AdaptiveClassification classification_;  // adaptive: reused from frame to frame
  PixelMask usable_;                       // adaptive: reused from frame to frame
  PixelMask novel_;                        // adaptive, sampled: reused from frame to frame
  std::vector<std::uint32_t> tri_pixel_;
  std::vector<std::uint32_t> vertex_pixel_;
  Frame cleaned_;                          // clean_input: the frame as the stages see it
  Frame previous_;                         // temporal_agreement: the frame before, as the stages saw it
  bool has_previous_ = false;
  std::vector<float> weight_;              // clean_input with periphery weights
  std::vector<std::vector<std::uint8_t>> gone_;  // evidence: the faces to remove, per map object
  PixelMask confirmed_;                    // evidence: conflicts onto trusted geometry (reused)
  int frame_counter_ = 0;  // frames integrated since reset
};

}  // namespace mabdi
