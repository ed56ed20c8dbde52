#pragma once
// MABDI as a front end (the thesis' closing claim): MABDI's classification in front of any mapper.
// Per frame, the inner mapper's map predicts the depth image (Mapper::renderExpected, or a ray cast
// of its extractMesh() where it offers none), MABDI classifies the frame against it, and the inner
// mapper integrates a copy of the frame in which every pixel MABDI would not add is invalid.
#include <memory>
#include <string>

#include "core/mapper.hpp"
#include "mabdi/classify.hpp"

namespace mabdi {

struct FrontEndParams {
  std::string inner = "append";  // the registered method behind the filter
  /// zbuffer | metric: the classification's units, as MABDI's `units`.
  std::string units = "zbuffer";
  /// MABDI's classification (classify.hpp), under MABDI's names (classify.*); `mode` follows
  /// `units`, `corners` follows `pass`.
  ClassifyParams classify;
  /// usable: the pixels MABDI's grid triangulation would use as corners (what MABDI adds);
  /// novel: every novel pixel (borders and discontinuities too).
  std::string pass = "usable";

  template <class V>
  void forEachField(V&& v) {
    v("inner", inner);
    v("units", units);
    v("classify.threshold_zbuf", classify.classify_zbuf);
    v("classify.discontinuity_zbuf", classify.discontinuity_zbuf);
    v("classify.far_plane_zbuf", classify.far_plane_zbuf);
    v("classify.threshold_m", classify.classify_m);
    v("classify.discontinuity_m", classify.discontinuity_m);
    v("classify.scale_by_z2", classify.scale_by_z2);
    v("pass", pass);
  }
  /// The new name of an old (flat) parameter, as MabdiParams::renamedParam; nullptr if none.
  static const char* renamedParam(const std::string& old_name);
  void validate() const;
  ClassifyParams classifyParams() const {
    ClassifyParams c = classify;
    c.mode = units == "metric" ? "metric" : "reference";
    c.corners = pass == "usable";
    return c;
  }
};

namespace detail {
/// The frame the inner mapper is given: `frame` with every pixel outside `pass` invalid. Returns
/// the pixels passed (valid and in `pass`).
std::size_t maskFrame(const Frame& frame, const PixelMask& pass, Frame& out);
}  // namespace detail

class FilteredMapper : public Mapper {
 public:
  /// `inner` is built by the caller (the registry) from FrontEndParams::inner and its parameters.
  FilteredMapper(const FrontEndParams& params, std::unique_ptr<Mapper> inner);
  FrameResult integrate(const Frame& frame) override;
  MapStats stats() const override { return inner_->stats(); }
  TriangleMesh extractMesh() override { return inner_->extractMesh(); }
  void finish() override { inner_->finish(); }
  void reset() override { inner_->reset(); }
  bool meshGrowsByAppending() const override { return inner_->meshGrowsByAppending(); }
  TriangleMesh snapshotMesh() override { return inner_->snapshotMesh(); }
  bool renderExpected(const Intrinsics& K, const Isometry3d& T_W_C, DepthImage& out) override {
    return inner_->renderExpected(K, T_W_C, out);
  }
  std::string name() const override { return "filtered"; }
  json params() const override;

 private:
  FrontEndParams params_;
  std::unique_ptr<Mapper> inner_;
  DepthImage expected_;
  ClassifyResult classified_;
  Frame masked_;
};

}  // namespace mabdi
