// MABDI's parameters: their checks, and the parameters of each stage derived from them (the
// thresholds in the run's units, from the frame's sensor model where there is one).
#include <algorithm>

#include "core/errors.hpp"
#include "mabdi/mabdi_mapper.hpp"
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

}  // namespace mabdi
