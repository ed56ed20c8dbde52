#include "mabdi/mabdi_mapper.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <chrono>

#include "core/errors.hpp"
#include "core/timing.hpp"
#include "sensor/noise.hpp"

namespace mabdi {

void MabdiParams::validate() const {
  auto bad = [](const char* field, double v, const char* expected) {
    throw ConfigError("mabdi params", field, std::to_string(v), expected);
  };
  if (mode != "reference" && mode != "metric" && mode != "adaptive")
    throw ConfigError("mabdi params", "mode", "\"" + mode + "\"", "one of: reference, metric, adaptive");
  if (min_blob_px < 1) bad("min_blob_px", min_blob_px, "a blob size >= 1 pixel");
  if (removal_erode_px < 0 || removal_erode_px > 8) bad("removal_erode_px", removal_erode_px, "an integer in [0, 8]");
  if (removal_edge_guard_px < 0 || removal_edge_guard_px > 32)
    bad("removal_edge_guard_px", removal_edge_guard_px, "an integer in [0, 32]");
  if (removal_memory_frames < 0 || removal_memory_frames > 1000)
    bad("removal_memory_frames", removal_memory_frames, "a number of frames in [0, 1000]");
  if (!(gc_fraction > 0 && gc_fraction <= 1)) bad("gc_fraction", gc_fraction, "a fraction in (0, 1]");
  if (!(removal_free_space_zbuf >= 0 && removal_free_space_zbuf < 1))
    bad("removal_free_space_zbuf", removal_free_space_zbuf, "a z-buffer threshold in [0, 1) (0: classify_zbuf)");
  if (!(classify_zbuf > 0 && classify_zbuf < 1)) bad("classify_zbuf", classify_zbuf, "a z-buffer threshold in (0, 1)");
  if (!(discontinuity_zbuf > 0 && discontinuity_zbuf < 1))
    bad("discontinuity_zbuf", discontinuity_zbuf, "a z-buffer threshold in (0, 1)");
  if (!(far_plane_zbuf > 0 && far_plane_zbuf <= 1)) bad("far_plane_zbuf", far_plane_zbuf, "a z-buffer value in (0, 1]");
  if (!(classify_m > 0)) bad("classify_m", classify_m, "a positive threshold (m, or m per m^2 when scale_by_z2)");
  if (bvh_quality != "low" && bvh_quality != "medium" && bvh_quality != "high")
    throw ConfigError("mabdi params", "bvh_quality", "\"" + bvh_quality + "\"", "one of: low, medium, high");
  if (patch_px < 2 || patch_px > 4096) bad("patch_px", patch_px, "an image tile size in [2, 4096] pixels");
  if (!(discontinuity_m > 0)) bad("discontinuity_m", discontinuity_m, "a positive threshold (m, or m per m^2 when scale_by_z2)");
  if (triangulation != "grid" && triangulation != "sampled")
    throw ConfigError("mabdi params", "triangulation", "\"" + triangulation + "\"", "one of: grid, sampled");
  if (!(sensor_sigma_zbuf > 0 && sensor_sigma_zbuf < 1)) bad("sensor_sigma_zbuf", sensor_sigma_zbuf, "a noise sigma in (0, 1) z-buffer units");
  if (!(sensor_sigma_m > 0 && sensor_sigma_m < 1)) bad("sensor_sigma_m", sensor_sigma_m, "a noise sigma in (0, 1) m (m per m^2 when scale_by_z2)");
  if (!(max_error_sigmas >= 0 && max_error_sigmas <= 100)) bad("max_error_sigmas", max_error_sigmas, "a tolerance in [0, 100] sigmas (0: no refinement)");
  if (!(sample_floor >= 0 && sample_floor <= 1)) bad("sample_floor", sample_floor, "a probability in [0, 1]");
  if (!(sample_gain >= 0 && sample_gain <= 1000)) bad("sample_gain", sample_gain, "a gain in [0, 1000]");
  if (feature_small_px < 1 || feature_small_px > 16) bad("feature_small_px", feature_small_px, "a stencil spacing in [1, 16] pixels");
  if (feature_large_px < 1 || feature_large_px > 16) bad("feature_large_px", feature_large_px, "a stencil spacing in [1, 16] pixels");
  if (!(feature_sigma_px >= 0.3 && feature_sigma_px <= 5)) bad("feature_sigma_px", feature_sigma_px, "a Gaussian sigma in [0.3, 5] pixels");
  if (qem_normal_px < 1 || qem_normal_px > 16) bad("qem_normal_px", qem_normal_px, "a gradient reach in [1, 16] pixels");
  if (qem_stride_px < 1 || qem_stride_px > 16) bad("qem_stride_px", qem_stride_px, "a stride in [1, 16] pixels");
  if (!(qem_max_move_sigmas > 0 && qem_max_move_sigmas <= 100))
    bad("qem_max_move_sigmas", qem_max_move_sigmas, "a bound in (0, 100] sigmas");
  if (!(qem_min_move_sigmas >= 0 && qem_min_move_sigmas < qem_max_move_sigmas))
    bad("qem_min_move_sigmas", qem_min_move_sigmas, "a threshold in [0, qem_max_move_sigmas) sigmas");
  if (!(qem_min_sigma_n >= 0 && qem_min_sigma_n <= 1)) bad("qem_min_sigma_n", qem_min_sigma_n, "a normal sigma in [0, 1] rad");
  if (!(merge_ratio == -1 || (merge_ratio >= 0 && merge_ratio <= 100)))
    bad("merge_ratio", merge_ratio, "-1 (automatic), 0 (never) or a ratio in (0, 100]");
  if (max_patches < 0 || max_patches > 1000000) bad("max_patches", max_patches, "a patch count in [0, 1000000] (0: no bound)");
  if (min_region_px < 1 || min_region_px > 100000) bad("min_region_px", min_region_px, "a region size in [1, 100000] pixels");
  if (vertex_update != "none" && vertex_update != "qem" && vertex_update != "kalman")
    throw ConfigError("mabdi params", "vertex_update", "\"" + vertex_update + "\"", "one of: none, qem, kalman");
  if (sensor_model != "none" && sensor_model != "auto") parseSigmaKind(sensor_model, "mabdi params", "sensor_model");
  if (!(sensor_c0_m >= 0 && sensor_c0_m < 1)) bad("sensor_c0_m", sensor_c0_m, "a sigma in [0, 1) m");
  if (!(sensor_c2_per_m >= 0 && sensor_c2_per_m < 1)) bad("sensor_c2_per_m", sensor_c2_per_m, "a coefficient in [0, 1) per m");
  if (!(sensor_z0_m >= 0 && sensor_z0_m < 100)) bad("sensor_z0_m", sensor_z0_m, "a depth in [0, 100) m");
  if (!(pose_sigma_mm == -1 || (pose_sigma_mm >= 0 && pose_sigma_mm <= 1000)))
    bad("pose_sigma_mm", pose_sigma_mm, "-1 (as the frames say) or a sigma in [0, 1000] mm");
  if (!(pose_sigma_deg == -1 || (pose_sigma_deg >= 0 && pose_sigma_deg <= 90)))
    bad("pose_sigma_deg", pose_sigma_deg, "-1 (as the frames say) or a sigma in [0, 90] degrees");
  if (!(sigma_floor_mm > 0 && sigma_floor_mm <= 100)) bad("sigma_floor_mm", sigma_floor_mm, "a sigma in (0, 100] mm");
  if (!(classify_sigmas > 0 && classify_sigmas <= 100)) bad("classify_sigmas", classify_sigmas, "a band in (0, 100] sigmas");
  if (!(free_space_sigmas >= classify_sigmas && free_space_sigmas <= 100))
    bad("free_space_sigmas", free_space_sigmas, "a threshold in [classify_sigmas, 100] sigmas");
  if (!(discontinuity_sigmas > 0 && discontinuity_sigmas <= 1000))
    bad("discontinuity_sigmas", discontinuity_sigmas, "a threshold in (0, 1000] sigmas");
  if (!(clean_max_angle_deg > 0 && clean_max_angle_deg <= 90)) bad("clean_max_angle_deg", clean_max_angle_deg, "an angle in (0, 90] degrees (90: no test)");
  if (!(clean_edge_sigmas >= 0 && clean_edge_sigmas <= 100)) bad("clean_edge_sigmas", clean_edge_sigmas, "an allowance in [0, 100] sigmas");
  if (!(clean_edge_slope_deg >= 0 && clean_edge_slope_deg < 90)) bad("clean_edge_slope_deg", clean_edge_slope_deg, "an angle in [0, 90) degrees");
  if (clean_erode_px < 0 || clean_erode_px > 16) bad("clean_erode_px", clean_erode_px, "an integer in [0, 16] pixels");
  if (clean_min_neighbours < 0 || clean_min_neighbours > 8) bad("clean_min_neighbours", clean_min_neighbours, "a count in [0, 8]");
  if (!(clean_bilateral_px >= 0 && clean_bilateral_px <= 10)) bad("clean_bilateral_px", clean_bilateral_px, "a sigma in [0, 10] pixels (0: none)");
  if (!(temporal_agreement >= 0 && temporal_agreement <= 1))
    bad("temporal_agreement", temporal_agreement, "a share of the depth in [0, 1] (0: no test)");
  if (!(clean_periphery_px >= 0 && clean_periphery_px <= 10000)) bad("clean_periphery_px", clean_periphery_px, "a radius in [0, 10000] pixels (0: none)");
  if (trust_frames < 1 || trust_frames > 255) bad("trust_frames", trust_frames, "a number of frames in [1, 255]");
  if (expire_frames < 1 || expire_frames > 255) bad("expire_frames", expire_frames, "a number of frames in [1, 255]");
  if (conflict_frames < 2 || conflict_frames > 255)
    bad("conflict_frames", conflict_frames, "a number of frames in [2, 255] (removal never follows one frame)");
  if (support_cap < 0 || support_cap > 255) bad("support_cap", support_cap, "a cap in [0, 255] frames (0: a support clears the conflicts)");
  if (evidence_stride_px < 1 || evidence_stride_px > 16) bad("evidence_stride_px", evidence_stride_px, "a stride in [1, 16] pixels");
  if (triangulation == "sampled" && max_error_sigmas == 0 && sample_floor == 0 && sample_gain == 0)
    throw ConfigError("mabdi params", "sample_floor", "0 (with sample_gain 0 and max_error_sigmas 0)",
                      "a positive sample_floor, sample_gain or max_error_sigmas: sampled would mesh the outlines only");
}

ClassifyParams MabdiParams::classifyParams() const {
  ClassifyParams c;
  c.mode = mode == "adaptive" ? "reference" : mode;
  c.classify_zbuf = classify_zbuf;
  c.discontinuity_zbuf = discontinuity_zbuf;
  c.far_plane_zbuf = far_plane_zbuf;
  c.classify_m = classify_m;
  c.discontinuity_m = discontinuity_m;
  c.scale_by_z2 = scale_by_z2;
  c.corners = triangulation == "grid";
  return c;
}

AdaptiveParams MabdiParams::adaptiveParams() const {
  AdaptiveParams a;
  a.classify_zbuf = classify_zbuf;
  a.min_blob_px = min_blob_px;
  a.removal_erode_px = removal_erode_px;
  a.removal_edge_guard_px = removal_edge_guard_px;
  a.miss_is_free_space = miss_is_free_space;
  return a;
}

SigmaModel MabdiParams::sensorSigma(const Frame& frame) const {
  SigmaModel m;
  if (sensor_model == "none") return m;
  if (sensor_model == "auto") {
    m = frame.sensor;
    if (!m.enabled()) {  // the source says nothing (a noise-free simulation): the floor only
      m.kind = SigmaModel::Kind::kCoefficients;
      m.c0_m = m.c2_per_m = 0;
    }
  } else {
    m.kind = parseSigmaKind(sensor_model, "mabdi params", "sensor_model");
    m.zbuffer_sigma = sensor_sigma_zbuf;
    m.c0_m = sensor_c0_m;
    m.c2_per_m = sensor_c2_per_m;
    m.z0_m = sensor_z0_m;
    if (m.kind == SigmaModel::Kind::kNguyen) {
      const SigmaModel nguyen;  // its defaults are Nguyen's coefficients
      m.c0_m = nguyen.c0_m, m.c2_per_m = nguyen.c2_per_m, m.z0_m = nguyen.z0_m;
    }
    m.pose_t_m = frame.sensor.pose_t_m;
    m.pose_rot_rad = frame.sensor.pose_rot_rad;
  }
  m.near_m = frame.K.min_depth_m;
  m.far_m = frame.K.max_depth_m;
  if (pose_sigma_mm >= 0) m.pose_t_m = pose_sigma_mm / 1000.0;
  if (pose_sigma_deg >= 0) m.pose_rot_rad = pose_sigma_deg * SigmaModel::kPi / 180.0;
  return m;
}

ModeThresholds MabdiParams::modeThresholds(const Frame* frame) const {
  ModeThresholds t;
  const bool zbuf = mode != "metric";
  t.zbuffer_units = zbuf;
  t.scale_by_z2 = scale_by_z2;
  t.explained = zbuf ? classify_zbuf : classify_m;
  t.discontinuity = zbuf ? discontinuity_zbuf : discontinuity_m;
  t.sensor_sigma = zbuf ? sensor_sigma_zbuf : sensor_sigma_m;
  if (frame) t.sigma = sensorSigma(*frame);
  t.sigma_floor_m = sigma_floor_mm / 1000.0;
  if (t.sigma.enabled()) {
    t.explained = classify_sigmas;
    t.discontinuity = discontinuity_sigmas;
    t.sensor_sigma = 1.0;
  }
  return t;
}

SampledParams MabdiParams::sampledParams(const Frame* frame) const {
  SampledParams s;
  static_cast<ModeThresholds&>(s) = modeThresholds(frame);
  s.far_plane = far_plane_zbuf;
  s.max_error_sigmas = max_error_sigmas;
  s.sample_floor = sample_floor;
  s.sample_gain = sample_gain;
  s.feature_small_px = feature_small_px;
  s.feature_large_px = feature_large_px;
  s.feature_sigma_px = feature_sigma_px;
  s.smooth_vertices = smooth_vertices;
  s.min_region_px = min_region_px;
  s.join_borders = join_borders;
  s.prune_contours = prune_contours;
  s.seed = static_cast<std::uint64_t>(seed);
  return s;
}

CrackParams MabdiParams::crackParams(const Frame* frame) const {
  CrackParams c;
  static_cast<ModeThresholds&>(c) = modeThresholds(frame);
  return c;
}

VertexFilterParams MabdiParams::vertexFilterParams(const Frame* frame) const {
  VertexFilterParams v;
  static_cast<ModeThresholds&>(v) = modeThresholds(frame);
  v.stride_px = qem_stride_px;
  v.refine_band = v.sigma.enabled() ? free_space_sigmas : 0.0;
  v.max_move_sigmas = qem_max_move_sigmas;
  v.min_move_sigmas = qem_min_move_sigmas;
  return v;
}

CleanParams MabdiParams::cleanParams() const {
  CleanParams c;
  c.max_angle_deg = clean_max_angle_deg;
  c.edge_sigmas = clean_edge_sigmas;
  c.edge_slope_deg = clean_edge_slope_deg;
  c.erode_px = clean_erode_px;
  c.erode_both_sides = clean_erode_both_sides;
  c.min_neighbours = clean_min_neighbours;
  c.bilateral_px = clean_bilateral_px;
  c.periphery_px = clean_periphery_px;
  return c;
}

EvidenceParams MabdiParams::evidenceParams() const {
  EvidenceParams e;
  e.trust_frames = trust_frames;
  e.expire_frames = expire_frames;
  e.conflict_frames = conflict_frames;
  e.support_cap = support_cap;
  e.stride_px = evidence_stride_px;
  return e;
}

VertexUpdateParams MabdiParams::vertexUpdateParams(const Frame* frame) const {
  VertexUpdateParams v;
  static_cast<ModeThresholds&>(v) = modeThresholds(frame);
  v.normal_px = qem_normal_px;
  v.stride_px = qem_stride_px;
  v.max_move_sigmas = qem_max_move_sigmas;
  v.min_move_sigmas = qem_min_move_sigmas;
  v.min_sigma_n = qem_min_sigma_n;
  return v;
}

MabdiMapper::MabdiMapper(const MabdiParams& params) : params_(params) {
  params_.validate();
  reset();
}

MabdiMapper::~MabdiMapper() = default;

void MabdiMapper::reset() {
  MeshMapParams mp;
  mp.patch_px = params_.patch_px;
  mp.quality = params_.bvh_quality == "high"     ? RayScene::BuildQuality::kHigh
               : params_.bvh_quality == "medium" ? RayScene::BuildQuality::kMedium
                                                 : RayScene::BuildQuality::kLow;
  mp.compact = params_.bvh_compact;
  mp.removable = params_.mode == "adaptive" || params_.evidence;  // only these remove faces
  // The band pipeline's removals go through the faces' evidence: with evidence on, over frames; in
  // the adaptive mode without it, at the first conflict (the proposal's D_r rule, in sigmas).
  mp.evidence = params_.evidence || (params_.mode == "adaptive" && params_.sensor_model != "none");
  mp.gc_fraction = params_.gc_fraction;
  mp.vertex_state = params_.vertex_update != "none";
  mp.quadrics = params_.vertex_update == "qem";
  mp.filters = params_.vertex_update == "kalman";
  mp.merge_ratio = params_.merge_ratio >= 0 ? params_.merge_ratio : (params_.triangulation == "sampled" ? 0.25 : 0.0);
  mp.max_patches = static_cast<std::size_t>(params_.max_patches);
  map_ = std::make_unique<MeshMap>(mp);
  frame_counter_ = 0;
  has_previous_ = false;
  previous_.depth = DepthImage();
}

void MabdiMapper::measureCracks(const Frame& frame, FrameResult& r) const {
  const auto t0 = Clock::now();
  r.counter("crack_pixels", static_cast<double>(countCrackPixels(frame.depth, expected_.depth, frame.K, params_.crackParams(&frame))));
  r.untimed_ms += msSince(t0);
}

void MabdiMapper::adaptVertices(const Frame& frame, FrameResult& r) {
  if (params_.vertex_update == "kalman") {
    const auto t0 = Clock::now();
    const VertexFilterStats st = filterVertices(*map_, frame, expected_, params_.vertexFilterParams(&frame), frame_counter_,
                                                weight_.empty() ? nullptr : &weight_);
    r.stage("adapt", msSince(t0));
    r.counter("filter_measurements", static_cast<double>(st.measurements));
    r.counter("vertices_touched", static_cast<double>(st.vertices_touched));
    r.counter("vertices_updated", static_cast<double>(st.vertices_moved));
    r.counter("vertices_clamped", static_cast<double>(st.vertices_clamped));
    r.counter("vertex_move_mean_mm", st.mean_move_m * 1000.0);
    r.counter("patches_recommitted", static_cast<double>(st.patches_updated));
    r.counter("filter_gather_ms", st.gather_ms);
    r.counter("filter_accumulate_ms", st.accumulate_ms);
    r.counter("filter_solve_ms", st.solve_ms);
    r.counter("filter_move_ms", st.move_ms);
    return;
  }
  if (params_.vertex_update != "qem") return;
  const auto t0 = Clock::now();
  const VertexUpdateStats st = updateVertices(*map_, frame, expected_, params_.vertexUpdateParams(&frame), frame_counter_);
  r.stage("adapt", msSince(t0));
  r.counter("qem_measurements", static_cast<double>(st.measurements));
  r.counter("vertices_touched", static_cast<double>(st.vertices_touched));
  r.counter("vertices_updated", static_cast<double>(st.vertices_moved));
  r.counter("vertices_clamped", static_cast<double>(st.vertices_clamped));
  r.counter("vertex_move_mean_mm", st.mean_move_m * 1000.0);
  r.counter("patches_recommitted", static_cast<double>(st.patches_updated));
  r.counter("qem_gather_ms", st.gather_ms);
  r.counter("qem_accumulate_ms", st.accumulate_ms);
  r.counter("qem_solve_ms", st.solve_ms);
  r.counter("qem_move_ms", st.move_ms);
}

std::size_t MabdiMapper::addSurface(const Frame& frame, const TriangleMesh& S) {
  if (params_.vertex_update == "kalman") {
    const std::vector<FirstObservation> first = filterFirstObservations(frame, S, params_.vertexFilterParams(&frame));
    return map_->add(S, tri_pixel_, frame.K.width_px, &first);
  }
  if (params_.vertex_update != "qem") return map_->add(S, tri_pixel_, frame.K.width_px);
  const std::vector<FirstObservation> first = firstObservations(frame, S, vertex_pixel_, params_.vertexUpdateParams(&frame));
  return map_->add(S, tri_pixel_, frame.K.width_px, &first);
}

TriangleMesh MabdiMapper::triangulate(const Frame& frame, const PixelMask& novel, const PixelMask& usable, FrameResult& r) {
  if (params_.triangulation == "grid")
    return triangulateGrid(frame.depth, usable, frame.K, frame.T_W_C, &tri_pixel_, &vertex_pixel_);
  SampledStats st;
  TriangleMesh S = triangulateSampled(frame.depth, expected_.depth, novel, frame.K, frame.T_W_C, params_.sampledParams(&frame),
                                      frame.index, &tri_pixel_, &st, &vertex_pixel_);
  r.counter("silhouette_pixels", static_cast<double>(st.silhouette_px));
  r.counter("ring_pixels", static_cast<double>(st.ring_px));
  r.counter("vertices_forced", static_cast<double>(st.forced_vertices));
  r.counter("vertices_sampled", static_cast<double>(st.sampled_vertices));
  r.counter("vertices_inserted", static_cast<double>(st.inserted_vertices));
  r.counter("uncovered_pixels", static_cast<double>(st.uncovered_px));
  r.counter("select_ms", st.select_ms);
  r.counter("feature_ms", st.feature_ms);
  r.counter("domain_ms", st.domain_ms);
  r.counter("sample_ms", st.sample_ms);
  r.counter("delaunay_ms", st.delaunay_ms);
  r.counter("refine_ms", st.refine_ms);
  r.counter("filter_ms", st.filter_ms);
  return S;
}

FrameResult MabdiMapper::integrateAdaptive(const Frame& frame) {
  FrameResult r;
  auto t0 = Clock::now();
  // Ids are rendered only while the removal memory needs them for every candidate; otherwise the
  // D_r rays are cast again for theirs (a static scene has few D_r pixels, often none).
  const std::vector<std::uint8_t> remembered = map_->rememberedPatches(frame_counter_, params_.removal_memory_frames);
  const bool qem = params_.vertex_update != "none";
  const bool want_ids = !remembered.empty() || qem;  // qem, kalman: every supporting ray's face
  expected_.fill_barycentrics = qem;
  expectedDepthAdaptive(map_->rays(), frame, expected_, params_.classify_zbuf, params_.miss_is_free_space, want_ids);
  r.stage("expected", msSince(t0));
  measureCracks(frame, r);

  t0 = Clock::now();
  AdaptiveClassification& ac = classification_;  // buffers reused from frame to frame
  classifyAdaptive(frame.depth, expected_.depth, frame.K, params_.adaptiveParams(), ac);
  PixelMask promoted;
  const std::size_t n_remembered_px = promoteRemembered(ac, expected_, remembered, promoted);
  const std::size_t n_removed_px = ac.removed, n_new_px = ac.new_object, n_unseen_px = ac.unseen,
                    n_support_px = ac.supporting;
  r.stage("classify", msSince(t0));
  // D_s before D_r: the removal rebuilds patches, which renumbers the primitives E's rays hit.
  adaptVertices(frame, r);

  t0 = Clock::now();
  std::size_t removed = 0, removed_free = 0;
  const std::size_t rebuilds_before = map_->numRebuilds();
  RemovalParams rp;
  rp.classify_zbuf = params_.classify_zbuf;
  rp.min_blob_px = params_.min_blob_px;
  rp.miss_is_free_space = params_.miss_is_free_space;
  if (ac.removed > 0) removed = map_->removeHitFaces(frame, ac, expected_, promoted, want_ids, rp, frame_counter_);
  if (params_.removal_free_space_faces) {
    RemovalParams fp = rp;
    if (params_.removal_free_space_zbuf > 0) fp.classify_zbuf = params_.removal_free_space_zbuf;
    removed_free = map_->removeFreeSpaceFaces(frame, fp, frame_counter_);
  }
  removed += removed_free;
  r.counter("faces_removed_free_space", static_cast<double>(removed_free));
  r.counter("patches_rebuilt", static_cast<double>(map_->numRebuilds() - rebuilds_before));
  map_->collectGarbageIfDue();
  r.stage("remove", msSince(t0));

  t0 = Clock::now();
  const std::size_t n_novel = ac.unseen + ac.new_object;  // removals keep both in step
  if (params_.triangulation == "grid") {
    novelUsable(ac, frame.K.width_px, frame.K.height_px, params_.classifyParams(), usable_);
  } else {
    novel_.resize(ac.set.size());  // D_u and D_n are added
    for (std::size_t i = 0; i < ac.set.size(); ++i) novel_[i] = ac.set[i] == PixelSet::kUnseen || ac.set[i] == PixelSet::kNew;
  }
  const TriangleMesh S = triangulate(frame, novel_, usable_, r);
  r.stage("triangulate", msSince(t0));

  t0 = Clock::now();
  const std::size_t added = addSurface(frame, S);
  map_->mergeIfDue(map_->rememberedPatches(frame_counter_ + 1, params_.removal_memory_frames).empty());
  r.stage("append", msSince(t0));

  r.counter("valid_pixels", static_cast<double>(frame.depth.countValid()));
  r.counter("pixels_unseen", static_cast<double>(n_unseen_px));
  r.counter("pixels_supporting", static_cast<double>(n_support_px));
  r.counter("pixels_new", static_cast<double>(n_new_px));
  r.counter("pixels_removed", static_cast<double>(n_removed_px));
  r.counter("pixels_removed_remembered", static_cast<double>(n_remembered_px));
  r.counter("novel_pixels", static_cast<double>(n_novel));
  r.counter("faces_added", static_cast<double>(added));
  r.counter("faces_removed", static_cast<double>(removed));
  r.counter("vertices_added", static_cast<double>(S.numVertices()));
  r.counter("surfaces", static_cast<double>(map_->rays().numLiveObjects()));
  ++frame_counter_;
  return r;
}

const Frame& MabdiMapper::cleanFrame(const Frame& frame, FrameResult& r) {
  if (!params_.clean_input) {
    weight_.clear();
    return frame;
  }
  const auto t0 = Clock::now();
  cleaned_.index = frame.index;
  cleaned_.timestamp_s = frame.timestamp_s;
  cleaned_.T_W_C = frame.T_W_C;
  cleaned_.K = frame.K;
  cleaned_.sensor = frame.sensor;
  SigmaModel sigma = params_.sensorSigma(frame);
  if (!sigma.enabled()) sigma = frame.sensor;  // the edge test's noise allowance, as the source says
  const CleanStats cs = cleanInput(frame.depth, frame.K, sigma, params_.cleanParams(), cleaned_.depth, &weight_);
  r.stage("clean", msSince(t0));
  r.counter("clean_edge_px", static_cast<double>(cs.edge_px));
  r.counter("clean_eroded_px", static_cast<double>(cs.eroded_px));
  r.counter("clean_isolated_px", static_cast<double>(cs.isolated_px));
  r.counter("clean_grazing_px", static_cast<double>(cs.grazing_px));
  r.counter("clean_dropped_px", static_cast<double>(cs.edge_px + cs.eroded_px + cs.isolated_px + cs.grazing_px));
  return cleaned_;
}

void MabdiMapper::recastRemoved(const Frame& frame, const DepthUnits& u, const ModeThresholds& mt) {
  // The conflict pixels whose faces are gone see the map anew, to the end of their band.
  AdaptiveClassification& ac = classification_;
  const std::size_t n = ac.set.size();
  std::vector<std::uint32_t> px;
  std::vector<float> t_far;
  for (std::size_t i = 0; i < n; ++i) {
    if (ac.set[i] != PixelSet::kRemoved) continue;
    const std::uint32_t obj = expected_.object_id[i], prim = expected_.prim_id[i];
    if (map_->isLiveFace(obj, prim)) continue;
    const float z = frame.depth.depth_m[i];
    const float d_end = u.code(z) + u.thr(mt.explained, z);
    const float end = u.zbuf ? (d_end < u.za ? u.zb / (u.za - d_end) : 1e30f) : d_end;
    px.push_back(static_cast<std::uint32_t>(i));
    t_far.push_back(std::min(end * 1.0001f + 1e-4f, 1e30f));
  }
  if (px.empty()) return;
  RayScene::PixelHits again;
  map_->rays().castPixels(frame.K, frame.T_W_C, px, {}, t_far, again);
  const double free_space = u.sigma.enabled() ? params_.free_space_sigmas : mt.explained;
  for (std::size_t j = 0; j < px.size(); ++j) {
    const std::size_t i = px[j];
    expected_.depth.depth_m[i] = again.depth_m[j];
    expected_.object_id[i] = again.object_id[j];
    expected_.prim_id[i] = again.prim_id[j];
    const float z = frame.depth.depth_m[i], e = again.depth_m[j];
    --ac.removed;
    PixelSet v = PixelSet::kUnseen;
    if (isValidDepth(e)) {
      const float ch = u.code(e) - u.code(z);
      v = std::abs(ch) <= u.thr(mt.explained, z) ? PixelSet::kSupporting
          : ch < -u.thr(free_space, z)           ? PixelSet::kRemoved
                                                 : PixelSet::kInvalid;
    }
    ac.set[i] = v;
    ac.unseen += v == PixelSet::kUnseen;
    ac.supporting += v == PixelSet::kSupporting;
    ac.removed += v == PixelSet::kRemoved;
  }
}

FrameResult MabdiMapper::integrateEvidence(const Frame& frame) {
  FrameResult r;
  const ModeThresholds mt = params_.modeThresholds(&frame);
  const DepthUnits u(mt, frame.K);
  const double free_space = mt.sigma.enabled() ? params_.free_space_sigmas : mt.explained;
  const bool adapt = params_.vertex_update != "none";
  // Removal by evidence: over frames (evidence), or at the first conflict (the adaptive mode with a
  // sensor model and no evidence: the proposal's D_r rule); none in the thesis' modes without it.
  const bool ev = params_.evidence || params_.mode == "adaptive";
  EvidenceParams evp = params_.evidenceParams();
  if (!params_.evidence) {
    evp.conflict_frames = 1;
    evp.expire_frames = 0;  // nothing expires
  }
  auto t0 = Clock::now();
  expected_.fill_barycentrics = adapt;
  expectedDepthBand(map_->rays(), frame, expected_, u, mt.explained, adapt || ev);
  r.stage("expected", msSince(t0));
  measureCracks(frame, r);

  t0 = Clock::now();
  AdaptiveClassification& ac = classification_;
  // Without evidence (the thesis' rule) every pixel the map does not explain is novel: no blobs.
  classifyBand(frame.depth, expected_.depth, u, mt.explained, free_space, ev ? params_.min_blob_px : 1,
               ev ? params_.removal_erode_px : 0, ac);
  const std::size_t n_support_px = ac.supporting, n_unseen_px = ac.unseen, n_new_px = ac.new_object;
  std::size_t n_conflict_px = ac.removed;
  r.stage("classify", msSince(t0));
  // D_s first: removals rebuild patches, which renumbers the primitives E's rays hit.
  adaptVertices(frame, r);

  std::size_t removed = 0;
  if (ev) {
    t0 = Clock::now();
    PixelMask& confirmed = confirmed_;
    confirmedConflicts(*map_, frame, expected_, ac.set, u, mt.explained, confirmed);
    // Only trusted geometry removes other geometry at once: seen through onto it, beyond the band
    // is enough (an unconfirmed conflict needs the free-space threshold).
    for (std::size_t i = 0; i < confirmed.size(); ++i)
      if (confirmed[i] && ac.set[i] == PixelSet::kInvalid) {
        ac.set[i] = PixelSet::kRemoved;
        ++ac.removed;
      }
    const EvidenceStats es = updateEvidence(*map_, frame, expected_, ac.set, confirmed, u, mt.explained, free_space, evp,
                                            frame_counter_, gone_);
    r.stage("evidence", msSince(t0));
    n_conflict_px = ac.removed;
    t0 = Clock::now();
    if (!params_.evidence || params_.evidence_removal) removed = map_->removeMarked(gone_);
    if (removed > 0) recastRemoved(frame, u, mt);
    map_->collectGarbageIfDue();
    r.stage("remove", msSince(t0));
    r.counter("faces_supported", static_cast<double>(es.faces_supported));
    r.counter("faces_conflicted", static_cast<double>(es.faces_conflicted));
    r.counter("faces_trusted_now", static_cast<double>(es.faces_trusted_now));
    r.counter("faces_condemned", static_cast<double>(es.faces_condemned));
    r.counter("faces_confirmed", static_cast<double>(es.faces_confirmed));
    r.counter("faces_expired", static_cast<double>(es.faces_expired));
    r.counter("faces_provisional", static_cast<double>(es.faces_provisional));
    r.counter("faces_trusted", static_cast<double>(es.faces_trusted));
  } else {
    // Without evidence the thesis' rule: every pixel the map does not explain is novel.
    for (auto& v : ac.set)
      if (v == PixelSet::kRemoved) v = PixelSet::kNew;
    ac.new_object += ac.removed;
    ac.removed = 0;
  }

  std::size_t deferred = 0;
  if (params_.temporal_agreement > 0) {
    // New geometry only where the frame before agrees: a pixel that flickers waits.
    if (has_previous_) {
      PixelMask novel(ac.set.size(), 0);
      for (std::size_t i = 0; i < ac.set.size(); ++i) novel[i] = ac.set[i] == PixelSet::kUnseen || ac.set[i] == PixelSet::kNew;
      const PixelMask before = novel;
      deferred = keepAgreeing(frame.depth, frame.K, frame.T_W_C, previous_.depth, previous_.K, previous_.T_W_C,
                              params_.temporal_agreement, novel);
      for (std::size_t i = 0; i < ac.set.size(); ++i) {
        if (!before[i] || novel[i]) continue;
        (ac.set[i] == PixelSet::kUnseen ? ac.unseen : ac.new_object) -= 1;
        ac.set[i] = PixelSet::kInvalid;
      }
    }
    previous_.K = frame.K;
    previous_.T_W_C = frame.T_W_C;
    previous_.depth = frame.depth;
    has_previous_ = true;
  }
  r.counter("novel_deferred_px", static_cast<double>(deferred));
  t0 = Clock::now();
  if (params_.triangulation == "grid") {
    novelCorners(ac, frame.depth, u, mt.discontinuity, usable_);
  } else {
    novel_.resize(ac.set.size());
    for (std::size_t i = 0; i < ac.set.size(); ++i) novel_[i] = ac.set[i] == PixelSet::kUnseen || ac.set[i] == PixelSet::kNew;
  }
  const TriangleMesh S = triangulate(frame, novel_, usable_, r);
  r.stage("triangulate", msSince(t0));

  t0 = Clock::now();
  const std::size_t added = addSurface(frame, S);
  map_->mergeIfDue(true);
  r.stage("append", msSince(t0));

  r.counter("valid_pixels", static_cast<double>(frame.depth.countValid()));
  r.counter("pixels_unseen", static_cast<double>(n_unseen_px));
  r.counter("pixels_supporting", static_cast<double>(n_support_px));
  r.counter("pixels_conflict", static_cast<double>(n_conflict_px));
  r.counter("pixels_new", static_cast<double>(n_new_px));
  r.counter("novel_pixels", static_cast<double>(ac.unseen + ac.new_object));
  r.counter("faces_added", static_cast<double>(added));
  r.counter("faces_removed", static_cast<double>(removed));
  r.counter("vertices_added", static_cast<double>(S.numVertices()));
  r.counter("surfaces", static_cast<double>(map_->rays().numLiveObjects()));
  ++frame_counter_;
  return r;
}

FrameResult MabdiMapper::integrate(const Frame& frame_in) {
  FrameResult clean_r;
  const Frame& frame = cleanFrame(frame_in, clean_r);
  const bool sigma = params_.sensor_model != "none";
  FrameResult r = params_.evidence || sigma ? integrateEvidence(frame)
                  : params_.mode == "adaptive"                            ? integrateAdaptive(frame)
                                                                          : integrateThesis(frame);
  r.stages_ms.insert(r.stages_ms.begin(), clean_r.stages_ms.begin(), clean_r.stages_ms.end());
  r.counters.insert(r.counters.end(), clean_r.counters.begin(), clean_r.counters.end());
  return r;
}

FrameResult MabdiMapper::integrateThesis(const Frame& frame) {
  FrameResult r;
  auto t0 = Clock::now();
  const ClassifyParams cp = params_.classifyParams();
  const bool qem = params_.vertex_update != "none";
  expected_.fill_barycentrics = qem;  // qem: every supporting ray's face and where it hit it
  expectedDepth(map_->rays(), frame, expected_, qem, &cp);
  r.stage("expected", msSince(t0));
  measureCracks(frame, r);

  t0 = Clock::now();
  ClassifyResult& c = classified_;  // buffers reused from frame to frame
  classify(frame.depth, expected_.depth, frame.K, cp, c);
  r.stage("classify", msSince(t0));
  adaptVertices(frame, r);

  t0 = Clock::now();
  const TriangleMesh S = triangulate(frame, c.novel, c.usable, r);
  r.stage("triangulate", msSince(t0));

  t0 = Clock::now();
  const std::size_t added = addSurface(frame, S);
  map_->mergeIfDue(true);
  r.stage("append", msSince(t0));

  r.counter("valid_pixels", static_cast<double>(c.valid_pixels));
  r.counter("novel_pixels", static_cast<double>(c.novel_pixels));
  r.counter("usable_pixels", static_cast<double>(c.usable_pixels));
  r.counter("faces_added", static_cast<double>(added));
  r.counter("vertices_added", static_cast<double>(S.numVertices()));
  r.counter("surfaces", static_cast<double>(map_->rays().numLiveObjects()));
  ++frame_counter_;
  return r;
}

MapStats MabdiMapper::stats() const {
  MapStats s;
  s.vertices = map_->numVertices();
  s.faces = map_->numFaces();
  s.map_bytes = map_->bytes() + previous_.depth.depth_m.capacity() * sizeof(float);
  s.index_bytes = map_->rays().embreeBytes();
  return s;
}

TriangleMesh MabdiMapper::extractMesh() { return toTriangleMesh(map_->mesh()); }

bool MabdiMapper::renderExpected(const Intrinsics& K, const Isometry3d& T_W_C, DepthImage& out) {
  RayHits hits;
  map_->rays().render(K, T_W_C, hits, false, true);
  out = std::move(hits.depth);
  return true;
}

}  // namespace mabdi
