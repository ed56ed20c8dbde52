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
  if (vertex_update != "none" && vertex_update != "qem")
    throw ConfigError("mabdi params", "vertex_update", "\"" + vertex_update + "\"", "one of: none, qem");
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

ModeThresholds MabdiParams::modeThresholds() const {
  ModeThresholds t;
  const bool zbuf = mode != "metric";
  t.zbuffer_units = zbuf;
  t.scale_by_z2 = scale_by_z2;
  t.explained = zbuf ? classify_zbuf : classify_m;
  t.discontinuity = zbuf ? discontinuity_zbuf : discontinuity_m;
  t.sensor_sigma = zbuf ? sensor_sigma_zbuf : sensor_sigma_m;
  return t;
}

SampledParams MabdiParams::sampledParams() const {
  SampledParams s;
  static_cast<ModeThresholds&>(s) = modeThresholds();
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
  s.seed = static_cast<std::uint64_t>(seed);
  return s;
}

CrackParams MabdiParams::crackParams() const {
  CrackParams c;
  static_cast<ModeThresholds&>(c) = modeThresholds();
  return c;
}

VertexUpdateParams MabdiParams::vertexUpdateParams() const {
  VertexUpdateParams v;
  static_cast<ModeThresholds&>(v) = modeThresholds();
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
  mp.removable = params_.mode == "adaptive";  // only the adaptive mode removes faces
  mp.gc_fraction = params_.gc_fraction;
  mp.vertex_state = params_.vertex_update == "qem";
  mp.merge_ratio = params_.merge_ratio >= 0 ? params_.merge_ratio : (params_.triangulation == "sampled" ? 0.25 : 0.0);
  mp.max_patches = static_cast<std::size_t>(params_.max_patches);
  map_ = std::make_unique<MeshMap>(mp);
  frame_counter_ = 0;
}

void MabdiMapper::measureCracks(const Frame& frame, FrameResult& r) const {
  const auto t0 = Clock::now();
  r.counter("crack_pixels", static_cast<double>(countCrackPixels(frame.depth, expected_.depth, frame.K, params_.crackParams())));
  r.untimed_ms += msSince(t0);
}

void MabdiMapper::adaptVertices(const Frame& frame, FrameResult& r) {
  if (params_.vertex_update != "qem") return;
  const auto t0 = Clock::now();
  const VertexUpdateStats st = updateVertices(*map_, frame, expected_, params_.vertexUpdateParams(), frame_counter_);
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
  if (params_.vertex_update != "qem") return map_->add(S, tri_pixel_, frame.K.width_px);
  const std::vector<FirstObservation> first = firstObservations(frame, S, vertex_pixel_, params_.vertexUpdateParams());
  return map_->add(S, tri_pixel_, frame.K.width_px, &first);
}

TriangleMesh MabdiMapper::triangulate(const Frame& frame, const PixelMask& novel, const PixelMask& usable, FrameResult& r) {
  if (params_.triangulation == "grid")
    return triangulateGrid(frame.depth, usable, frame.K, frame.T_W_C, &tri_pixel_, &vertex_pixel_);
  SampledStats st;
  TriangleMesh S = triangulateSampled(frame.depth, expected_.depth, novel, frame.K, frame.T_W_C, params_.sampledParams(),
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
  const bool qem = params_.vertex_update == "qem";
  const bool want_ids = !remembered.empty() || qem;  // qem: every supporting ray's face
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

FrameResult MabdiMapper::integrate(const Frame& frame) {
  if (params_.mode == "adaptive") return integrateAdaptive(frame);
  FrameResult r;
  auto t0 = Clock::now();
  const ClassifyParams cp = params_.classifyParams();
  const bool qem = params_.vertex_update == "qem";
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
  s.map_bytes = map_->bytes();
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
