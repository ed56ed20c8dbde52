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

float viewCosine(const DepthImage& Z, const Intrinsics& K, int col, int row, int r, float max_step_m) {
  const int W = Z.width_px, H = Z.height_px;
  const float z = Z.at(col, row);
  if (!(z > 0)) return -1.0f;
  auto point = [&](int c, int rr, float zz) {
    return Vec3f(static_cast<float>((c - K.cx) / K.fx) * zz, static_cast<float>((rr - K.cy) / K.fy) * zz, zz);
  };
  const Vec3f p0 = point(col, row, z);
  // A tangent from the two sides (either one where the other is off the surface or unmeasured).
  auto tangent = [&](int dc, int dr, Vec3f& t) {
    const int c1 = col + dc * r, r1 = row + dr * r, c0 = col - dc * r, r0 = row - dr * r;
    const float lim = max_step_m * static_cast<float>(r);
    const bool ok1 = c1 >= 0 && r1 >= 0 && c1 < W && r1 < H && Z.at(c1, r1) > 0 && std::abs(Z.at(c1, r1) - z) <= lim;
    const bool ok0 = c0 >= 0 && r0 >= 0 && c0 < W && r0 < H && Z.at(c0, r0) > 0 && std::abs(Z.at(c0, r0) - z) <= lim;
    if (ok1 && ok0)
      t = point(c1, r1, Z.at(c1, r1)) - point(c0, r0, Z.at(c0, r0));
    else if (ok1)
      t = point(c1, r1, Z.at(c1, r1)) - p0;
    else if (ok0)
      t = p0 - point(c0, r0, Z.at(c0, r0));
    else
      return false;
    return true;
  };
  Vec3f tu, tv;
  if (!tangent(1, 0, tu) || !tangent(0, 1, tv)) return -1.0f;
  const Vec3f n = tu.cross(tv);
  const float nn = n.norm(), pn = p0.norm();
  if (!(nn > 0) || !(pn > 0)) return -1.0f;
  return std::abs(n.dot(p0)) / (nn * pn);
}

}  // namespace mabdi
