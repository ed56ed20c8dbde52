#include "mabdi/front_end.hpp"

#include <algorithm>
#include <utility>

#include "core/errors.hpp"
#include "core/timing.hpp"
#include "mabdi/mabdi_params.hpp"
#include "sensor/ray_scene.hpp"

namespace mabdi {

const char* FrontEndParams::renamedParam(const std::string& old_name) {
  // MABDI's old flat names of the fields the filter shares with it (its classification), from
  // MABDI's own table; `mode`'s replacement here is `units` alone (the filter removes nothing).
  if (old_name == "mode") return "units (mode reference is units zbuffer, metric is units metric)";
  const char* now = MabdiParams::renamedParam(old_name);
  if (!now) return nullptr;
  const auto own = paramNames<FrontEndParams>();
  return std::find(own.begin(), own.end(), now) != own.end() ? now : nullptr;
}

void FrontEndParams::validate() const {
  const ClassifyParams& c = classify;
  if (units != "zbuffer" && units != "metric")
    throw ConfigError("filtered params", "units", "\"" + units + "\"", "\"zbuffer\" or \"metric\" (MABDI's classification)");
  if (pass != "usable" && pass != "novel")
    throw ConfigError("filtered params", "pass", "\"" + pass + "\"", "\"usable\" (MABDI's corners) or \"novel\"");
  if (inner == "filtered") throw ConfigError("filtered params", "inner", "\"filtered\"", "a method other than filtered itself");
  for (const auto& [name, v] : {std::pair<const char*, double>{"classify.threshold_zbuf", c.classify_zbuf},
                                {"classify.discontinuity_zbuf", c.discontinuity_zbuf}, {"classify.threshold_m", c.classify_m},
                                {"classify.discontinuity_m", c.discontinuity_m}})
    if (!(v > 0)) throw ConfigError("filtered params", name, std::to_string(v), "a positive threshold");
  if (!(c.far_plane_zbuf > 0 && c.far_plane_zbuf <= 1))
    throw ConfigError("filtered params", "classify.far_plane_zbuf", std::to_string(c.far_plane_zbuf), "a z-buffer value in (0, 1]");
}

namespace detail {
std::size_t maskFrame(const Frame& frame, const PixelMask& pass, Frame& out) {
  out.index = frame.index;
  out.timestamp_s = frame.timestamp_s;
  out.T_W_C = frame.T_W_C;
  out.K = frame.K;
  out.depth.width_px = frame.depth.width_px;
  out.depth.height_px = frame.depth.height_px;
  out.depth.depth_m.resize(frame.depth.size());
  std::size_t passed = 0;
  const float* d = frame.depth.depth_m.data();
  float* o = out.depth.depth_m.data();
  for (std::size_t i = 0; i < frame.depth.size(); ++i) {
    const bool keep = pass[i] && isValidDepth(d[i]);
    o[i] = keep ? d[i] : kInvalidDepth;
    passed += keep;
  }
  return passed;
}
}  // namespace detail

FilteredMapper::FilteredMapper(const FrontEndParams& params, std::unique_ptr<Mapper> inner)
    : params_(params), inner_(std::move(inner)) {
  params_.validate();
  if (!inner_) throw ConfigError("filtered params", "inner", "none", "an inner method");
}

json FilteredMapper::params() const {
  json j = paramsToJson(params_);
  j["inner_params"] = inner_->params();
  return j;
}

FrameResult FilteredMapper::integrate(const Frame& frame) {
  FrameResult r;
  // 1. What the inner map predicts: its own render, or a ray cast of its mesh through a fresh BVH.
  auto t0 = Clock::now();
  bool own = inner_->renderExpected(frame.K, frame.T_W_C, expected_);
  if (!own) {
    RayScene rs(RayScene::Layout::kFlat, RayScene::BuildQuality::kLow);
    rs.addMesh(inner_->extractMesh());
    rs.commit();
    RayHits hits;
    rs.render(frame.K, frame.T_W_C, hits, false, true);
    expected_ = std::move(hits.depth);
  }
  r.stage("filter_expected", msSince(t0));
  // 2. MABDI's classification of the frame against it.
  t0 = Clock::now();
  classify(frame.depth, expected_, frame.K, params_.classifyParams(), classified_);
  r.stage("filter_classify", msSince(t0));
  // 3. The frame the inner method sees.
  t0 = Clock::now();
  const std::size_t passed =
      detail::maskFrame(frame, params_.pass == "usable" ? classified_.usable : classified_.novel, masked_);
  r.stage("filter_mask", msSince(t0));
  // 4. The inner method, its stages and counters as its own.
  FrameResult in = inner_->integrate(masked_);
  for (const auto& s : in.stages_ms) r.stage(s.first, s.second);
  for (const auto& c : in.counters) r.counter(c.first, c.second);
  r.untimed_ms += in.untimed_ms;
  r.counter("pixels_passed", static_cast<double>(passed));
  r.counter("pixels_dropped", static_cast<double>(classified_.valid_pixels - passed));
  r.counter("expected_from_mesh", own ? 0.0 : 1.0);
  return r;
}

}  // namespace mabdi
