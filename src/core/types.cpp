#include "core/types.hpp"

#include <cmath>

#include "core/errors.hpp"

namespace mabdi {

Intrinsics Intrinsics::fromVerticalFov(int width_px, int height_px, double vfov_deg,
                                       double min_depth_m, double max_depth_m) {
  Intrinsics K;
  K.width_px = width_px;
  K.height_px = height_px;
  K.fy = (height_px / 2.0) / std::tan(vfov_deg * M_PI / 360.0);
  K.fx = K.fy;
  K.cx = (width_px - 1) / 2.0;
  K.cy = (height_px - 1) / 2.0;
  K.min_depth_m = min_depth_m;
  K.max_depth_m = max_depth_m;
  return K;
}

void Intrinsics::validate(const std::string& context) const {
  auto bad = [&](const char* field, double v, const char* expected) {
    throw ConfigError(context, field, std::to_string(v), expected);
  };
  if (width_px < 2 || width_px > 16384) bad("width_px", width_px, "an integer in [2, 16384]");
  if (height_px < 2 || height_px > 16384) bad("height_px", height_px, "an integer in [2, 16384]");
  if (!(fx > 0) || !std::isfinite(fx)) bad("fx", fx, "a positive focal length in pixels");
  if (!(fy > 0) || !std::isfinite(fy)) bad("fy", fy, "a positive focal length in pixels");
  if (!std::isfinite(cx)) bad("cx", cx, "a finite principal point in pixels");
  if (!std::isfinite(cy)) bad("cy", cy, "a finite principal point in pixels");
  if (!(min_depth_m > 0)) bad("min_depth_m", min_depth_m, "a positive depth in metres");
  if (!(max_depth_m > min_depth_m) || !std::isfinite(max_depth_m))
    bad("max_depth_m", max_depth_m, "a finite depth in metres greater than min_depth_m");
}

std::size_t DepthImage::countValid() const {
  std::size_t n = 0;
  for (float z : depth_m) n += isValidDepth(z) ? 1 : 0;
  return n;
}

}  // namespace mabdi
