#pragma once
// MABDI's parameters, grouped by the stage that reads them. In JSON (suites, --set, reports) a field
// is named `stage.field`: `units` and `removal.method` are the two choices that used to be one
// `mode`; then clean, sensor, classify, removal, evidence, adapt, triangulate and map, in the order
// a frame meets them (README, "MABDI's parameters"). An old flat name is refused with its new one
// (renamedParam).
#include <string>

#include "mabdi/clean_input.hpp"
#include "mabdi/evidence.hpp"
#include "mabdi/steps.hpp"
#include "mabdi/vertex_filter.hpp"
#include "mabdi/vertex_update.hpp"

namespace mabdi {

struct MabdiParams {
  /// zbuffer | metric: the units every threshold below is stated in without a sensor model:
  /// z-buffer values of the sensor's range (the 2016 reference) or metres (times z^2 when
  /// classify.scale_by_z2). With a sensor model (sensor.model) the thresholds are in its sigmas.
  std::string units = "zbuffer";

  /// Stage 0, input cleaning, before the expected depth: the stage's own parameters
  /// (CleanParams, mabdi/clean_input.hpp, their defaults and meaning) and whether it runs.
  struct Clean : CleanParams {
    bool enabled = false;
    void validate() const;  // throws ConfigError naming the field (clean.*) and its range
  } clean;

  /// The sensor's noise, which every stage's thresholds can be stated in.
  struct Sensor {
    /// none: the thresholds in `units`. auto: the sensor model the frames come with (a simulator's
    /// noise, a recording's camera.json or its fr1/fr2/fr3 preset); or a model by name (zbuffer,
    /// kinect, kinect_nguyen, coefficients: core/sigma_model.hpp). With a model every threshold is
    /// stated in its sigma(z) at each pixel: classify.*_sigmas, triangulate.max_error_sigmas and
    /// adapt.*_move_sigmas.
    std::string model = "none";
    double sigma_zbuf = 0.002;   // the noise in z-buffer units (the sampled tolerance; model zbuffer)
    double sigma_m = 0.002;      // units metric: in metres (times z^2 when classify.scale_by_z2)
    double c0_m = 0.0012;        // model coefficients: sigma = c0 + c2 (z - z0)^2
    double c2_per_m = 0.0019;
    double z0_m = 0.4;
    double pose_sigma_mm = -1;   // the poses' error, translation; -1: as the frames say
    double pose_sigma_deg = -1;  // ... rotation; -1: as the frames say
    double sigma_floor_mm = 0.5; // the least sigma (a noise-free source: float rounding)
    void validate() const;  // throws ConfigError naming the field (sensor.*) and its range
  } sensor;

  /// Step 2, classification against the expected depth (mabdi/classify.hpp).
  struct Classify {
    double threshold_zbuf = 0.01;      // units zbuffer: a measurement this close explains the map
    double threshold_m = 0.01;         // units metric
    double discontinuity_zbuf = 0.01;  // neighbours farther apart are two surfaces (no triangle)
    double discontinuity_m = 0.01;
    double far_plane_zbuf = 0.99;      // units zbuffer: farther values are no measurement
    bool scale_by_z2 = true;           // units metric: thresholds times z^2
    /// With a sensor model: a measurement within this many sigmas of the map supports it: 5, the
    /// 2016 reference's ratio of its threshold to its noise (0.01 / 0.002 in z-buffer units).
    double threshold_sigmas = 5;
    double free_space_sigmas = 5;      // one beyond the map by more sees through it (a conflict)
    double discontinuity_sigmas = 5;   // neighbours farther apart (in the sensor's own noise) are two surfaces
    bool miss_is_free_space = false;   // removal.method immediate without a sensor model: a pixel with no measurement is free space to the far limit
    void validate() const;  // throws ConfigError naming the field (classify.*) and its range
  } classify;

  /// Removal of the map's faces that the frame sees through (D_r, the 2013 proposal).
  struct Removal {
    /// none | immediate | evidence. none: the thesis' addition only (D_r counts as new);
    /// immediate: the faces behind D_r removed at once (the proposal's rule); evidence: removed
    /// once evidence.conflict_frames frames conflict with them (mabdi/evidence.hpp).
    std::string method = "none";
    int min_blob_px = 100;   // smaller D_n / D_r regions count as supporting
    int erode_px = 2;        // D_r is opened by this many pixels before blob analysis
    /// D_r candidates that overhang a supporting pixel on a foreground edge of D at most this many
    /// pixels away are no evidence (the map's rim over a silhouette). 0 disables. (immediate)
    int edge_guard_px = 5;
    /// immediate: for this many frames after a patch lost faces to a removal, D_r pixels whose rays
    /// hit it are removals whatever their blob size (the rest of a vanished object, seen in slivers
    /// from new poses). 0 disables.
    int memory_frames = 10;
    /// immediate: after the D_r rays, also delete every face whose three vertices project onto
    /// measurements behind them (free space), hit by a ray or not (MeshMap::removeFreeSpaceFaces).
    /// Off by default: one pass over the map's vertices per frame (bunnies_noise: 8 ms, +38% frame
    /// time); the proposal suite's moving objects need it.
    bool free_space_faces = false;
    /// The free-space rule's threshold in z-buffer units; 0: classify.threshold_zbuf. Three
    /// vertices must all pass it, so it can be lower than the per-pixel classification's.
    double free_space_zbuf = 0;
    void validate() const;  // throws ConfigError naming the field (removal.*) and its range
  } removal;

  /// Evidence per face (mabdi/evidence.hpp): new faces provisional, conflicts counted over frames.
  /// The stage's own parameters (EvidenceParams, their defaults and meaning) and `track`.
  struct Evidence : EvidenceParams {
    /// With removal.method none: keep the evidence anyway (what is trusted), removing nothing, to
    /// measure what removal costs or gains. Implied by removal.method evidence.
    bool track = false;
    void validate() const;  // throws ConfigError naming the field (evidence.*) and its range
  } evidence;

  /// Step 4 for D_s: the supporting measurements refine the map's vertices.
  struct Adapt {
    /// none | qem | kalman. qem: every supporting measurement refines the vertices of the face its
    /// ray hits (probabilistic quadrics, mabdi/vertex_update.hpp), in OpenMesh and in the rays alike.
    std::string method = "none";
    int normal_px = 3;               // the normal of D from its inverse-depth gradient over +-this
    int stride_px = 2;               // a measurement every this many pixels in rows and columns
    double max_move_sigmas = 3.0;    // a vertex stays within this many axial sigmas of its creation
    double min_move_sigmas = 0.05;   // shorter moves are not made
    double min_sigma_n = 1.0;        // the least normal sigma (rad) of a measurement's quadric
    void validate() const;  // throws ConfigError naming the field (adapt.*) and its range
  } adapt;

  /// Step 3, triangulation of the novel pixels.
  struct Triangulate {
    /// grid | sampled. grid: the thesis' pixel-grid triangles (with the reference's corner rule);
    /// sampled: the proposal's feature-driven vertices with Delaunay connectivity, joined to the map.
    std::string method = "grid";
    /// > 0: a novel pixel is meshed only where the frame before measured the same within this share
    /// of its depth (SurfelMeshing: 2%, over its neighbouring frames); it waits a frame otherwise.
    double temporal_agreement = 0;
    // sampled (mabdi/triangulate_sampled.hpp):
    double max_error_sigmas = 1.5;   // greedy refinement tolerance in sensor sigmas; 0: none
    double sample_floor = 0.002;     // vertex probability of an inner novel pixel without features
    double sample_gain = 0.05;       // probability per unit of F / F_noise above 1.5
    int feature_small_px = 1;        // K_S spacing
    int feature_large_px = 4;        // K_L spacing
    double feature_sigma_px = 1.5;   // K_G
    bool smooth_vertices = true;     // vertex depth: symmetric mean of D over its surface's 8-neighbours
    int min_region_px = 4;           // smaller novel regions (8-connected) are not meshed
    bool join_borders = true;        // new regions start on the map's surface (no cracks)
    bool prune_contours = false;     // straight runs of a region's outline are no vertices
    int seed = 1;                    // of the vertex sampling
    void validate() const;  // throws ConfigError naming the field (triangulate.*) and its range
  } triangulate;

  /// Step 4, the map: OpenMesh's mesh and its ray-cast copy (mabdi/map_update.hpp).
  struct Map {
    int patch_px = 64;                   // novel surfaces enter the map's BVH as patches of patch_px^2 image pixels
    std::string bvh_quality = "medium";  // Embree build quality of the patches: low | medium | high
    bool bvh_compact = false;            // compact patch BVHs: less memory, somewhat slower rays
    /// The map's patches are merged into one BVH once those added since the last merge hold this
    /// share of its triangles (MeshMapParams::merge_ratio); 0: never; -1: 0.25 for sampled, never
    /// for grid (whose millions of pixel triangles cost more to merge than the merge saves).
    double merge_ratio = -1;
    /// ... and whenever more than this many patches are live (a bound on the Embree objects, whose
    /// per-object memory the long runs show); 0: no bound.
    int max_patches = 1024;
    double gc_fraction = 0.1;  // with removal: garbage-collect OpenMesh when this share of faces is deleted
    void validate() const;  // throws ConfigError naming the field (map.*) and its range
  } map;

  template <class V>
  void forEachField(V&& v) {
    v("units", units);
    v("clean.enabled", clean.enabled);
    v("clean.max_angle_deg", clean.max_angle_deg);
    v("clean.edge_sigmas", clean.edge_sigmas);
    v("clean.edge_slope_deg", clean.edge_slope_deg);
    v("clean.erode_px", clean.erode_px);
    v("clean.erode_both_sides", clean.erode_both_sides);
    v("clean.min_neighbours", clean.min_neighbours);
    v("clean.bilateral_px", clean.bilateral_px);
    v("clean.periphery_px", clean.periphery_px);
    v("sensor.model", sensor.model);
    v("sensor.sigma_zbuf", sensor.sigma_zbuf);
    v("sensor.sigma_m", sensor.sigma_m);
    v("sensor.c0_m", sensor.c0_m);
    v("sensor.c2_per_m", sensor.c2_per_m);
    v("sensor.z0_m", sensor.z0_m);
    v("sensor.pose_sigma_mm", sensor.pose_sigma_mm);
    v("sensor.pose_sigma_deg", sensor.pose_sigma_deg);
    v("sensor.sigma_floor_mm", sensor.sigma_floor_mm);
    v("classify.threshold_zbuf", classify.threshold_zbuf);
    v("classify.threshold_m", classify.threshold_m);
    v("classify.discontinuity_zbuf", classify.discontinuity_zbuf);
    v("classify.discontinuity_m", classify.discontinuity_m);
    v("classify.far_plane_zbuf", classify.far_plane_zbuf);
    v("classify.scale_by_z2", classify.scale_by_z2);
    v("classify.threshold_sigmas", classify.threshold_sigmas);
    v("classify.free_space_sigmas", classify.free_space_sigmas);
    v("classify.discontinuity_sigmas", classify.discontinuity_sigmas);
    v("classify.miss_is_free_space", classify.miss_is_free_space);
    v("removal.method", removal.method);
    v("removal.min_blob_px", removal.min_blob_px);
    v("removal.erode_px", removal.erode_px);
    v("removal.edge_guard_px", removal.edge_guard_px);
    v("removal.memory_frames", removal.memory_frames);
    v("removal.free_space_faces", removal.free_space_faces);
    v("removal.free_space_zbuf", removal.free_space_zbuf);
    v("evidence.track", evidence.track);
    v("evidence.trust_frames", evidence.trust_frames);
    v("evidence.expire_frames", evidence.expire_frames);
    v("evidence.conflict_frames", evidence.conflict_frames);
    v("evidence.support_cap", evidence.support_cap);
    v("evidence.stride_px", evidence.stride_px);
    v("adapt.method", adapt.method);
    v("adapt.normal_px", adapt.normal_px);
    v("adapt.stride_px", adapt.stride_px);
    v("adapt.max_move_sigmas", adapt.max_move_sigmas);
    v("adapt.min_move_sigmas", adapt.min_move_sigmas);
    v("adapt.min_sigma_n", adapt.min_sigma_n);
    v("triangulate.method", triangulate.method);
    v("triangulate.temporal_agreement", triangulate.temporal_agreement);
    v("triangulate.max_error_sigmas", triangulate.max_error_sigmas);
    v("triangulate.sample_floor", triangulate.sample_floor);
    v("triangulate.sample_gain", triangulate.sample_gain);
    v("triangulate.feature_small_px", triangulate.feature_small_px);
    v("triangulate.feature_large_px", triangulate.feature_large_px);
    v("triangulate.feature_sigma_px", triangulate.feature_sigma_px);
    v("triangulate.smooth_vertices", triangulate.smooth_vertices);
    v("triangulate.min_region_px", triangulate.min_region_px);
    v("triangulate.join_borders", triangulate.join_borders);
    v("triangulate.prune_contours", triangulate.prune_contours);
    v("triangulate.seed", triangulate.seed);
    v("map.patch_px", map.patch_px);
    v("map.bvh_quality", map.bvh_quality);
    v("map.bvh_compact", map.bvh_compact);
    v("map.merge_ratio", map.merge_ratio);
    v("map.max_patches", map.max_patches);
    v("map.gc_fraction", map.gc_fraction);
  }
  /// The new name of an old (flat, before the grouping) parameter, as the text a ConfigError
  /// expects; nullptr for a name that never was one.
  static const char* renamedParam(const std::string& old_name);
  /// The two choices and how they combine, then every group: throws ConfigError naming the field
  /// and the expected range.
  void validate() const;

  // ---- the two choices, as the stages ask them ----
  bool metricUnits() const { return units == "metric"; }
  /// Faces are removed at all (immediate or by evidence).
  bool removes() const { return removal.method != "none"; }
  /// The faces carry evidence (removal by evidence, or evidence.track).
  bool tracksEvidence() const { return removal.method == "evidence" || evidence.track; }

  // ---- each stage's parameters, derived ----
  ClassifyParams classifyParams() const;
  AdaptiveParams adaptiveParams() const;
  /// The units and thresholds, for the stages after classification; with a sensor model, in
  /// sigmas of the model for `frame` (sensorSigma).
  ModeThresholds modeThresholds(const Frame* frame = nullptr) const;
  /// The sensor model for a frame: none, the frame's own (auto) or the named one, with the pose
  /// error given or the frame's; kNone without a sensor model.
  SigmaModel sensorSigma(const Frame& frame) const;
  SampledParams sampledParams(const Frame* frame = nullptr) const;
  CrackParams crackParams(const Frame* frame = nullptr) const;
  VertexUpdateParams vertexUpdateParams(const Frame* frame = nullptr) const;
  VertexFilterParams vertexFilterParams(const Frame* frame = nullptr) const;
  const CleanParams& cleanParams() const { return clean; }
  const EvidenceParams& evidenceParams() const { return evidence; }
};

}  // namespace mabdi
