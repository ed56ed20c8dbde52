// MABDI's parameters: their checks, and the parameters of each stage derived from them (the
// thresholds in the run's units, from the frame's sensor model where there is one).
#include <algorithm>
#include <utility>

#include "core/errors.hpp"
#include "mabdi/mabdi_mapper.hpp"
#include "sensor/noise.hpp"

namespace mabdi {

const char* MabdiParams::renamedParam(const std::string& old_name) {
  // The flat names before the grouping by stage (issue 34), and what replaced them.
  static const std::pair<const char*, const char*> kRenamed[] = {
      {"mode", "units (zbuffer | metric) and removal.method (none | immediate | evidence): mode reference is units zbuffer, "
               "metric is units metric, adaptive is units zbuffer with removal.method immediate (with evidence "
               "true, whatever the mode: removal.method evidence)"},
      {"evidence", "removal.method \"evidence\" (evidence true), or evidence.track true with removal.method \"none\" "
                   "(evidence true with evidence_removal false)"},
      {"evidence_removal", "removal.method: \"evidence\" (evidence_removal true) or \"none\" with evidence.track true (false)"},
      {"classify_zbuf", "classify.threshold_zbuf"},
      {"discontinuity_zbuf", "classify.discontinuity_zbuf"},
      {"far_plane_zbuf", "classify.far_plane_zbuf"},
      {"classify_m", "classify.threshold_m"},
      {"discontinuity_m", "classify.discontinuity_m"},
      {"scale_by_z2", "classify.scale_by_z2"},
      {"patch_px", "map.patch_px"},
      {"bvh_quality", "map.bvh_quality"},
      {"bvh_compact", "map.bvh_compact"},
      {"min_blob_px", "removal.min_blob_px"},
      {"removal_erode_px", "removal.erode_px"},
      {"removal_edge_guard_px", "removal.edge_guard_px"},
      {"removal_memory_frames", "removal.memory_frames"},
      {"removal_free_space_faces", "removal.free_space_faces"},
      {"removal_free_space_zbuf", "removal.free_space_zbuf"},
      {"gc_fraction", "map.gc_fraction"},
      {"miss_is_free_space", "classify.miss_is_free_space"},
      {"triangulation", "triangulate.method"},
      {"sensor_sigma_zbuf", "sensor.sigma_zbuf"},
      {"sensor_sigma_m", "sensor.sigma_m"},
      {"max_error_sigmas", "triangulate.max_error_sigmas"},
      {"sample_floor", "triangulate.sample_floor"},
      {"sample_gain", "triangulate.sample_gain"},
      {"feature_small_px", "triangulate.feature_small_px"},
      {"feature_large_px", "triangulate.feature_large_px"},
      {"feature_sigma_px", "triangulate.feature_sigma_px"},
      {"smooth_vertices", "triangulate.smooth_vertices"},
      {"min_region_px", "triangulate.min_region_px"},
      {"join_borders", "triangulate.join_borders"},
      {"prune_contours", "triangulate.prune_contours"},
      {"seed", "triangulate.seed"},
      {"merge_ratio", "map.merge_ratio"},
      {"max_patches", "map.max_patches"},
      {"vertex_update", "adapt.method"},
      {"qem_normal_px", "adapt.normal_px"},
      {"qem_stride_px", "adapt.stride_px"},
      {"qem_max_move_sigmas", "adapt.max_move_sigmas"},
      {"qem_min_move_sigmas", "adapt.min_move_sigmas"},
      {"qem_min_sigma_n", "adapt.min_sigma_n"},
      {"sensor_model", "sensor.model"},
      {"sensor_c0_m", "sensor.c0_m"},
      {"sensor_c2_per_m", "sensor.c2_per_m"},
      {"sensor_z0_m", "sensor.z0_m"},
      {"pose_sigma_mm", "sensor.pose_sigma_mm"},
      {"pose_sigma_deg", "sensor.pose_sigma_deg"},
      {"sigma_floor_mm", "sensor.sigma_floor_mm"},
      {"classify_sigmas", "classify.threshold_sigmas"},
      {"free_space_sigmas", "classify.free_space_sigmas"},
      {"discontinuity_sigmas", "classify.discontinuity_sigmas"},
      {"clean_input", "clean.enabled"},
      {"clean_max_angle_deg", "clean.max_angle_deg"},
      {"clean_edge_sigmas", "clean.edge_sigmas"},
      {"clean_edge_slope_deg", "clean.edge_slope_deg"},
      {"clean_erode_px", "clean.erode_px"},
      {"clean_erode_both_sides", "clean.erode_both_sides"},
      {"clean_min_neighbours", "clean.min_neighbours"},
      {"clean_bilateral_px", "clean.bilateral_px"},
      {"clean_periphery_px", "clean.periphery_px"},
      {"temporal_agreement", "triangulate.temporal_agreement"},
      {"trust_frames", "evidence.trust_frames"},
      {"expire_frames", "evidence.expire_frames"},
      {"conflict_frames", "evidence.conflict_frames"},
      {"support_cap", "evidence.support_cap"},
      {"evidence_stride_px", "evidence.stride_px"},
  };
  for (const auto& [old_n, new_n] : kRenamed)
    if (old_name == old_n) return new_n;
  return nullptr;
}

namespace {
[[noreturn]] void bad(const char* field, double v, const char* expected) {
  throw ConfigError("mabdi params", field, std::to_string(v), expected);
}
}  // namespace

void MabdiParams::Clean::validate() const {
  if (!(max_angle_deg > 0 && max_angle_deg <= 90)) bad("clean.max_angle_deg", max_angle_deg, "an angle in (0, 90] degrees (90: no test)");
  if (!(edge_sigmas >= 0 && edge_sigmas <= 100)) bad("clean.edge_sigmas", edge_sigmas, "an allowance in [0, 100] sigmas");
  if (!(edge_slope_deg >= 0 && edge_slope_deg < 90)) bad("clean.edge_slope_deg", edge_slope_deg, "an angle in [0, 90) degrees");
  if (erode_px < 0 || erode_px > 16) bad("clean.erode_px", erode_px, "an integer in [0, 16] pixels");
  if (min_neighbours < 0 || min_neighbours > 8) bad("clean.min_neighbours", min_neighbours, "a count in [0, 8]");
  if (!(bilateral_px >= 0 && bilateral_px <= 10)) bad("clean.bilateral_px", bilateral_px, "a sigma in [0, 10] pixels (0: none)");
  if (!(periphery_px >= 0 && periphery_px <= 10000)) bad("clean.periphery_px", periphery_px, "a radius in [0, 10000] pixels (0: none)");
}

void MabdiParams::Sensor::validate() const {
  if (!(sigma_zbuf > 0 && sigma_zbuf < 1)) bad("sensor.sigma_zbuf", sigma_zbuf, "a noise sigma in (0, 1) z-buffer units");
  if (!(sigma_m > 0 && sigma_m < 1)) bad("sensor.sigma_m", sigma_m, "a noise sigma in (0, 1) m (m per m^2 when classify.scale_by_z2)");
  if (model != "none" && model != "auto") parseSigmaKind(model, "mabdi params", "sensor.model");
  if (!(c0_m >= 0 && c0_m < 1)) bad("sensor.c0_m", c0_m, "a sigma in [0, 1) m");
  if (!(c2_per_m >= 0 && c2_per_m < 1)) bad("sensor.c2_per_m", c2_per_m, "a coefficient in [0, 1) per m");
  if (!(z0_m >= 0 && z0_m < 100)) bad("sensor.z0_m", z0_m, "a depth in [0, 100) m");
  if (!(pose_sigma_mm == -1 || (pose_sigma_mm >= 0 && pose_sigma_mm <= 1000)))
    bad("sensor.pose_sigma_mm", pose_sigma_mm, "-1 (as the frames say) or a sigma in [0, 1000] mm");
  if (!(pose_sigma_deg == -1 || (pose_sigma_deg >= 0 && pose_sigma_deg <= 90)))
    bad("sensor.pose_sigma_deg", pose_sigma_deg, "-1 (as the frames say) or a sigma in [0, 90] degrees");
  if (!(sigma_floor_mm > 0 && sigma_floor_mm <= 100)) bad("sensor.sigma_floor_mm", sigma_floor_mm, "a sigma in (0, 100] mm");
}

void MabdiParams::Classify::validate() const {
  if (!(threshold_zbuf > 0 && threshold_zbuf < 1)) bad("classify.threshold_zbuf", threshold_zbuf, "a z-buffer threshold in (0, 1)");
  if (!(discontinuity_zbuf > 0 && discontinuity_zbuf < 1))
    bad("classify.discontinuity_zbuf", discontinuity_zbuf, "a z-buffer threshold in (0, 1)");
  if (!(far_plane_zbuf > 0 && far_plane_zbuf <= 1)) bad("classify.far_plane_zbuf", far_plane_zbuf, "a z-buffer value in (0, 1]");
  if (!(threshold_m > 0)) bad("classify.threshold_m", threshold_m, "a positive threshold (m, or m per m^2 when classify.scale_by_z2)");
  if (!(discontinuity_m > 0)) bad("classify.discontinuity_m", discontinuity_m, "a positive threshold (m, or m per m^2 when classify.scale_by_z2)");
  if (!(threshold_sigmas > 0 && threshold_sigmas <= 100)) bad("classify.threshold_sigmas", threshold_sigmas, "a band in (0, 100] sigmas");
  if (!(free_space_sigmas >= threshold_sigmas && free_space_sigmas <= 100))
    bad("classify.free_space_sigmas", free_space_sigmas, "a threshold in [classify.threshold_sigmas, 100] sigmas");
  if (!(discontinuity_sigmas > 0 && discontinuity_sigmas <= 1000))
    bad("classify.discontinuity_sigmas", discontinuity_sigmas, "a threshold in (0, 1000] sigmas");
}

void MabdiParams::Removal::validate() const {
  if (min_blob_px < 1) bad("removal.min_blob_px", min_blob_px, "a blob size >= 1 pixel");
  if (erode_px < 0 || erode_px > 8) bad("removal.erode_px", erode_px, "an integer in [0, 8]");
  if (edge_guard_px < 0 || edge_guard_px > 32)
    bad("removal.edge_guard_px", edge_guard_px, "an integer in [0, 32]");
  if (memory_frames < 0 || memory_frames > 1000)
    bad("removal.memory_frames", memory_frames, "a number of frames in [0, 1000]");
  if (!(free_space_zbuf >= 0 && free_space_zbuf < 1))
    bad("removal.free_space_zbuf", free_space_zbuf, "a z-buffer threshold in [0, 1) (0: classify.threshold_zbuf)");
}

void MabdiParams::Evidence::validate() const {
  if (trust_frames < 1 || trust_frames > 255) bad("evidence.trust_frames", trust_frames, "a number of frames in [1, 255]");
  if (expire_frames < 1 || expire_frames > 255) bad("evidence.expire_frames", expire_frames, "a number of frames in [1, 255]");
  if (conflict_frames < 2 || conflict_frames > 255)
    bad("evidence.conflict_frames", conflict_frames, "a number of frames in [2, 255] (removal never follows one frame)");
  if (support_cap < 0 || support_cap > 255) bad("evidence.support_cap", support_cap, "a cap in [0, 255] frames (0: a support clears the conflicts)");
  if (stride_px < 1 || stride_px > 16) bad("evidence.stride_px", stride_px, "a stride in [1, 16] pixels");
}

void MabdiParams::Adapt::validate() const {
  if (normal_px < 1 || normal_px > 16) bad("adapt.normal_px", normal_px, "a gradient reach in [1, 16] pixels");
  if (stride_px < 1 || stride_px > 16) bad("adapt.stride_px", stride_px, "a stride in [1, 16] pixels");
  if (!(max_move_sigmas > 0 && max_move_sigmas <= 100))
    bad("adapt.max_move_sigmas", max_move_sigmas, "a bound in (0, 100] sigmas");
  if (!(min_move_sigmas >= 0 && min_move_sigmas < max_move_sigmas))
    bad("adapt.min_move_sigmas", min_move_sigmas, "a threshold in [0, adapt.max_move_sigmas) sigmas");
  if (!(min_sigma_n >= 0 && min_sigma_n <= 1)) bad("adapt.min_sigma_n", min_sigma_n, "a normal sigma in [0, 1] rad");
  if (method != "none" && method != "qem" && method != "kalman")
    throw ConfigError("mabdi params", "adapt.method", "\"" + method + "\"", "one of: none, qem, kalman");
}

void MabdiParams::Triangulate::validate() const {
  if (method != "grid" && method != "sampled")
    throw ConfigError("mabdi params", "triangulate.method", "\"" + method + "\"", "one of: grid, sampled");
  if (!(max_error_sigmas >= 0 && max_error_sigmas <= 100)) bad("triangulate.max_error_sigmas", max_error_sigmas, "a tolerance in [0, 100] sigmas (0: no refinement)");
  if (!(sample_floor >= 0 && sample_floor <= 1)) bad("triangulate.sample_floor", sample_floor, "a probability in [0, 1]");
  if (!(sample_gain >= 0 && sample_gain <= 1000)) bad("triangulate.sample_gain", sample_gain, "a gain in [0, 1000]");
  if (feature_small_px < 1 || feature_small_px > 16) bad("triangulate.feature_small_px", feature_small_px, "a stencil spacing in [1, 16] pixels");
  if (feature_large_px < 1 || feature_large_px > 16) bad("triangulate.feature_large_px", feature_large_px, "a stencil spacing in [1, 16] pixels");
  if (!(feature_sigma_px >= 0.3 && feature_sigma_px <= 5)) bad("triangulate.feature_sigma_px", feature_sigma_px, "a Gaussian sigma in [0.3, 5] pixels");
  if (min_region_px < 1 || min_region_px > 100000) bad("triangulate.min_region_px", min_region_px, "a region size in [1, 100000] pixels");
  if (!(temporal_agreement >= 0 && temporal_agreement <= 1))
    bad("triangulate.temporal_agreement", temporal_agreement, "a share of the depth in [0, 1] (0: no test)");
}

void MabdiParams::Map::validate() const {
  if (!(gc_fraction > 0 && gc_fraction <= 1)) bad("map.gc_fraction", gc_fraction, "a fraction in (0, 1]");
  if (bvh_quality != "low" && bvh_quality != "medium" && bvh_quality != "high")
    throw ConfigError("mabdi params", "map.bvh_quality", "\"" + bvh_quality + "\"", "one of: low, medium, high");
  if (patch_px < 2 || patch_px > 4096) bad("map.patch_px", patch_px, "an image tile size in [2, 4096] pixels");
  if (!(merge_ratio == -1 || (merge_ratio >= 0 && merge_ratio <= 100)))
    bad("map.merge_ratio", merge_ratio, "-1 (automatic), 0 (never) or a ratio in (0, 100]");
  if (max_patches < 0 || max_patches > 1000000) bad("map.max_patches", max_patches, "a patch count in [0, 1000000] (0: no bound)");
}

void MabdiParams::validate() const {
  if (units != "zbuffer" && units != "metric")
    throw ConfigError("mabdi params", "units", "\"" + units + "\"", "one of: zbuffer, metric");
  if (removal.method != "none" && removal.method != "immediate" && removal.method != "evidence")
    throw ConfigError("mabdi params", "removal.method", "\"" + removal.method + "\"", "one of: none, immediate, evidence");
  if (removal.method == "immediate" && metricUnits() && sensor.model == "none")
    throw ConfigError("mabdi params", "removal.method", "\"immediate\" with units metric and no sensor model",
                      "units zbuffer (the proposal's removal rule is stated in z-buffer values), or a sensor.model");
  if (evidence.track && removal.method == "immediate")
    throw ConfigError("mabdi params", "evidence.track", "true with removal.method \"immediate\"",
                      "removal.method \"evidence\" (removal over frames, evidence kept) or \"none\" (evidence kept, nothing "
                      "removed); immediate removal keeps no evidence");
  clean.validate();
  sensor.validate();
  classify.validate();
  removal.validate();
  evidence.validate();
  adapt.validate();
  triangulate.validate();
  map.validate();
  if (triangulate.method == "sampled" && triangulate.max_error_sigmas == 0 && triangulate.sample_floor == 0 && triangulate.sample_gain == 0)
    throw ConfigError("mabdi params", "triangulate.sample_floor", "0 (with triangulate.sample_gain 0 and triangulate.max_error_sigmas 0)",
                      "a positive triangulate.sample_floor, triangulate.sample_gain or triangulate.max_error_sigmas: sampled would mesh the outlines only");
}

ClassifyParams MabdiParams::classifyParams() const {
  ClassifyParams c;
  c.mode = metricUnits() ? "metric" : "reference";
  c.classify_zbuf = classify.threshold_zbuf;
  c.discontinuity_zbuf = classify.discontinuity_zbuf;
  c.far_plane_zbuf = classify.far_plane_zbuf;
  c.classify_m = classify.threshold_m;
  c.discontinuity_m = classify.discontinuity_m;
  c.scale_by_z2 = classify.scale_by_z2;
  c.corners = triangulate.method == "grid";
  return c;
}

AdaptiveParams MabdiParams::adaptiveParams() const {
  AdaptiveParams a;
  a.classify_zbuf = classify.threshold_zbuf;
  a.min_blob_px = removal.min_blob_px;
  a.removal_erode_px = removal.erode_px;
  a.removal_edge_guard_px = removal.edge_guard_px;
  a.miss_is_free_space = classify.miss_is_free_space;
  return a;
}

SigmaModel MabdiParams::sensorSigma(const Frame& frame) const {
  SigmaModel m;
  if (sensor.model == "none") return m;
  if (sensor.model == "auto") {
    m = frame.sensor;
    if (!m.enabled()) {  // the source says nothing (a noise-free simulation): the floor only
      m.kind = SigmaModel::Kind::kCoefficients;
      m.c0_m = m.c2_per_m = 0;
    }
  } else {
    m.kind = parseSigmaKind(sensor.model, "mabdi params", "sensor.model");
    m.zbuffer_sigma = sensor.sigma_zbuf;
    m.c0_m = sensor.c0_m;
    m.c2_per_m = sensor.c2_per_m;
    m.z0_m = sensor.z0_m;
    if (m.kind == SigmaModel::Kind::kNguyen) {
      const SigmaModel nguyen;  // its defaults are Nguyen's coefficients
      m.c0_m = nguyen.c0_m, m.c2_per_m = nguyen.c2_per_m, m.z0_m = nguyen.z0_m;
    }
    m.pose_t_m = frame.sensor.pose_t_m;
    m.pose_rot_rad = frame.sensor.pose_rot_rad;
  }
  m.near_m = frame.K.min_depth_m;
  m.far_m = frame.K.max_depth_m;
  if (sensor.pose_sigma_mm >= 0) m.pose_t_m = sensor.pose_sigma_mm / 1000.0;
  if (sensor.pose_sigma_deg >= 0) m.pose_rot_rad = sensor.pose_sigma_deg * SigmaModel::kPi / 180.0;
  return m;
}

ModeThresholds MabdiParams::modeThresholds(const Frame* frame) const {
  ModeThresholds t;
  const bool zbuf = !metricUnits();
  t.zbuffer_units = zbuf;
  t.scale_by_z2 = classify.scale_by_z2;
  t.explained = zbuf ? classify.threshold_zbuf : classify.threshold_m;
  t.discontinuity = zbuf ? classify.discontinuity_zbuf : classify.discontinuity_m;
  t.sensor_sigma = zbuf ? sensor.sigma_zbuf : sensor.sigma_m;
  if (frame) t.sigma = sensorSigma(*frame);
  t.sigma_floor_m = sensor.sigma_floor_mm / 1000.0;
  if (t.sigma.enabled()) {
    t.explained = classify.threshold_sigmas;
    t.discontinuity = classify.discontinuity_sigmas;
    t.sensor_sigma = 1.0;
  }
  return t;
}

SampledParams MabdiParams::sampledParams(const Frame* frame) const {
  SampledParams s;
  static_cast<ModeThresholds&>(s) = modeThresholds(frame);
  s.far_plane = classify.far_plane_zbuf;
  s.max_error_sigmas = triangulate.max_error_sigmas;
  s.sample_floor = triangulate.sample_floor;
  s.sample_gain = triangulate.sample_gain;
  s.feature_small_px = triangulate.feature_small_px;
  s.feature_large_px = triangulate.feature_large_px;
  s.feature_sigma_px = triangulate.feature_sigma_px;
  s.smooth_vertices = triangulate.smooth_vertices;
  s.min_region_px = triangulate.min_region_px;
  s.join_borders = triangulate.join_borders;
  s.prune_contours = triangulate.prune_contours;
  s.seed = static_cast<std::uint64_t>(triangulate.seed);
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
  v.stride_px = adapt.stride_px;
  v.refine_band = v.sigma.enabled() ? classify.free_space_sigmas : 0.0;
  v.max_move_sigmas = adapt.max_move_sigmas;
  v.min_move_sigmas = adapt.min_move_sigmas;
  return v;
}

VertexUpdateParams MabdiParams::vertexUpdateParams(const Frame* frame) const {
  VertexUpdateParams v;
  static_cast<ModeThresholds&>(v) = modeThresholds(frame);
  v.normal_px = adapt.normal_px;
  v.stride_px = adapt.stride_px;
  v.max_move_sigmas = adapt.max_move_sigmas;
  v.min_move_sigmas = adapt.min_move_sigmas;
  v.min_sigma_n = adapt.min_sigma_n;
  return v;
}

}  // namespace mabdi
