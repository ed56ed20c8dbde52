#include "mabdi/mabdi_mapper.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <chrono>

#include "core/errors.hpp"
#include "core/timing.hpp"
#include "sensor/noise.hpp"

namespace mabdi {

MabdiMapper::MabdiMapper(const MabdiParams& params) : params_(params) {
  params_.validate();
  reset();
}

MabdiMapper::~MabdiMapper() = default;

void MabdiMapper::reset() {
  MeshMapParams mp;
  mp.patch_px = params_.map.patch_px;
  mp.quality = params_.map.bvh_quality == "high"     ? RayScene::BuildQuality::kHigh
               : params_.map.bvh_quality == "medium" ? RayScene::BuildQuality::kMedium
                                                 : RayScene::BuildQuality::kLow;
  mp.compact = params_.map.bvh_compact;
  mp.removable = params_.removes() || params_.tracksEvidence();  // only these remove faces
  // The band pipeline's removals go through the faces' evidence: with evidence on, over frames; in
  // immediate removal with a sensor model, at the first conflict (the proposal's D_r rule, in sigmas).
  mp.evidence = params_.tracksEvidence() || (params_.removal.method == "immediate" && params_.sensor.model != "none");
  mp.gc_fraction = params_.map.gc_fraction;
  mp.vertex_state = params_.adapt.method != "none";
  mp.quadrics = params_.adapt.method == "qem";
  mp.filters = params_.adapt.method == "kalman";
  mp.merge_ratio = params_.map.merge_ratio >= 0 ? params_.map.merge_ratio : (params_.triangulate.method == "sampled" ? 0.25 : 0.0);
  mp.max_patches = static_cast<std::size_t>(params_.map.max_patches);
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
  if (params_.adapt.method == "kalman") {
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
  if (params_.adapt.method != "qem") return;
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
  if (params_.adapt.method == "kalman") {
    const std::vector<FirstObservation> first = filterFirstObservations(frame, S, params_.vertexFilterParams(&frame));
    return map_->add(S, tri_pixel_, frame.K.width_px, &first);
  }
  if (params_.adapt.method != "qem") return map_->add(S, tri_pixel_, frame.K.width_px);
  const std::vector<FirstObservation> first = firstObservations(frame, S, vertex_pixel_, params_.vertexUpdateParams(&frame));
  return map_->add(S, tri_pixel_, frame.K.width_px, &first);
}

TriangleMesh MabdiMapper::triangulate(const Frame& frame, const PixelMask& novel, const PixelMask& usable, FrameResult& r) {
  if (params_.triangulate.method == "grid")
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
  const std::vector<std::uint8_t> remembered = map_->rememberedPatches(frame_counter_, params_.removal.memory_frames);
  const bool qem = params_.adapt.method != "none";
  const bool want_ids = !remembered.empty() || qem;  // qem, kalman: every supporting ray's face
  expected_.fill_barycentrics = qem;
  expectedDepthAdaptive(map_->rays(), frame, expected_, params_.classify.threshold_zbuf, params_.classify.miss_is_free_space, want_ids);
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
  rp.classify_zbuf = params_.classify.threshold_zbuf;
  rp.min_blob_px = params_.removal.min_blob_px;
  rp.miss_is_free_space = params_.classify.miss_is_free_space;
  if (ac.removed > 0) removed = map_->removeHitFaces(frame, ac, expected_, promoted, want_ids, rp, frame_counter_);
  if (params_.removal.free_space_faces) {
    RemovalParams fp = rp;
    if (params_.removal.free_space_zbuf > 0) fp.classify_zbuf = params_.removal.free_space_zbuf;
    removed_free = map_->removeFreeSpaceFaces(frame, fp, frame_counter_);
  }
  removed += removed_free;
  r.counter("faces_removed_free_space", static_cast<double>(removed_free));
  r.counter("patches_rebuilt", static_cast<double>(map_->numRebuilds() - rebuilds_before));
  map_->collectGarbageIfDue();
  r.stage("remove", msSince(t0));

  t0 = Clock::now();
  const std::size_t n_novel = ac.unseen + ac.new_object;  // removals keep both in step
  if (params_.triangulate.method == "grid") {
    novelUsable(ac, frame.K.width_px, frame.K.height_px, params_.classifyParams(), usable_);
  } else {
    novel_.resize(ac.set.size());  // D_u and D_n are added
    for (std::size_t i = 0; i < ac.set.size(); ++i) novel_[i] = ac.set[i] == PixelSet::kUnseen || ac.set[i] == PixelSet::kNew;
  }
  const TriangleMesh S = triangulate(frame, novel_, usable_, r);
  r.stage("triangulate", msSince(t0));

  t0 = Clock::now();
  const std::size_t added = addSurface(frame, S);
  map_->mergeIfDue(map_->rememberedPatches(frame_counter_ + 1, params_.removal.memory_frames).empty());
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
  if (!params_.clean.enabled) {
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
  const double free_space = u.sigma.enabled() ? params_.classify.free_space_sigmas : mt.explained;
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

// Removal by evidence: conflicts confirmed onto trusted geometry, the evidence of every face
// updated, the faces it condemns removed (and their pixels cast again). Returns the faces removed;
// n_conflict_px: the conflict pixels after the evidence.
std::size_t MabdiMapper::removeByEvidence(const Frame& frame, const DepthUnits& u, const ModeThresholds& mt, double free_space,
                                          const EvidenceParams& evp, std::size_t& n_conflict_px, FrameResult& r) {
  AdaptiveClassification& ac = classification_;
  auto t0 = Clock::now();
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
  n_conflict_px = ac.removed;  // before the recast of the removed faces' pixels reclassifies them
  t0 = Clock::now();
  std::size_t removed = 0;
  if (params_.removes()) removed = map_->removeMarked(gone_);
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
  return removed;
}

// Temporal agreement: new geometry only where the frame before agrees; a pixel that flickers
// waits (it leaves the novel sets). Returns the pixels deferred.
std::size_t MabdiMapper::deferFlickering(const Frame& frame) {
  AdaptiveClassification& ac = classification_;
  std::size_t deferred = 0;
  if (has_previous_) {
    PixelMask novel(ac.set.size(), 0);
    for (std::size_t i = 0; i < ac.set.size(); ++i) novel[i] = ac.set[i] == PixelSet::kUnseen || ac.set[i] == PixelSet::kNew;
    const PixelMask before = novel;
    deferred = keepAgreeing(frame.depth, frame.K, frame.T_W_C, previous_.depth, previous_.K, previous_.T_W_C,
                            params_.triangulate.temporal_agreement, novel);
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
  return deferred;
}

FrameResult MabdiMapper::integrateEvidence(const Frame& frame) {
  FrameResult r;
  const ModeThresholds mt = params_.modeThresholds(&frame);
  const DepthUnits u(mt, frame.K);
  const double free_space = mt.sigma.enabled() ? params_.classify.free_space_sigmas : mt.explained;
  const bool adapt = params_.adapt.method != "none";
  // Removal by evidence: over frames (evidence), or at the first conflict (immediate removal with a
  // sensor model and no evidence: the proposal's D_r rule); none without removal or evidence.
  const bool ev = params_.tracksEvidence() || params_.removes();
  EvidenceParams evp = params_.evidenceParams();
  if (!params_.tracksEvidence()) {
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
  classifyBand(frame.depth, expected_.depth, u, mt.explained, free_space, ev ? params_.removal.min_blob_px : 1,
               ev ? params_.removal.erode_px : 0, ac);
  const std::size_t n_support_px = ac.supporting, n_unseen_px = ac.unseen, n_new_px = ac.new_object;
  std::size_t n_conflict_px = ac.removed;
  r.stage("classify", msSince(t0));
  // D_s first: removals rebuild patches, which renumbers the primitives E's rays hit.
  adaptVertices(frame, r);

  std::size_t removed = 0;
  if (ev) {
    removed = removeByEvidence(frame, u, mt, free_space, evp, n_conflict_px, r);
  } else {
    // Without evidence the thesis' rule: every pixel the map does not explain is novel.
    for (auto& v : ac.set)
      if (v == PixelSet::kRemoved) v = PixelSet::kNew;
    ac.new_object += ac.removed;
    ac.removed = 0;
  }

  const std::size_t deferred = params_.triangulate.temporal_agreement > 0 ? deferFlickering(frame) : 0;
  r.counter("novel_deferred_px", static_cast<double>(deferred));
  t0 = Clock::now();
  if (params_.triangulate.method == "grid") {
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
  const bool sigma = params_.sensor.model != "none";
  FrameResult r = params_.tracksEvidence() || sigma       ? integrateEvidence(frame)
                  : params_.removal.method == "immediate" ? integrateAdaptive(frame)
                                                          : integrateThesis(frame);
  r.stages_ms.insert(r.stages_ms.begin(), clean_r.stages_ms.begin(), clean_r.stages_ms.end());
  r.counters.insert(r.counters.end(), clean_r.counters.begin(), clean_r.counters.end());
  return r;
}

FrameResult MabdiMapper::integrateThesis(const Frame& frame) {
  FrameResult r;
  auto t0 = Clock::now();
  const ClassifyParams cp = params_.classifyParams();
  const bool qem = params_.adapt.method != "none";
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
