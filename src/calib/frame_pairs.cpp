// Frame-to-frame disagreement: every stride-th pixel of frame i, moved into frame j through the
// poses, against frame j's depth there (bilinear between four measured pixels that lie on one
// surface; interp_w, the sum of the squared weights, is what the interpolation keeps of an
// independent noise's variance). With the normals, the point-to-plane factor g = |n . (x, y, 1)|
// (a depth error e moves the point by e g along the normal), the point and its normal.
#include <cmath>

#include "calib/calibration.hpp"

namespace mabdi {
namespace detail {
namespace {

// The depth of j at sub-pixel (u, v), bilinear over the four pixels around it; false when one is
// missing or they span more than 3% of the depth (an edge).
bool bilinear(const DepthImage& d, double u, double v, float& z, float& w2) {
  const int u0 = static_cast<int>(std::floor(u)), v0 = static_cast<int>(std::floor(v));
  if (u0 < 0 || v0 < 0 || u0 + 1 >= d.width_px || v0 + 1 >= d.height_px) return false;
  const float a = d.at(u0, v0), b = d.at(u0 + 1, v0), c = d.at(u0, v0 + 1), e = d.at(u0 + 1, v0 + 1);
  if (!isValidDepth(a) || !isValidDepth(b) || !isValidDepth(c) || !isValidDepth(e)) return false;
  const float lo = std::min(std::min(a, b), std::min(c, e)), hi = std::max(std::max(a, b), std::max(c, e));
  if (hi - lo > 0.03f * lo) return false;
  const double fu = u - u0, fv = v - v0;
  z = static_cast<float>((1 - fv) * ((1 - fu) * a + fu * b) + fv * ((1 - fu) * c + fu * e));
  w2 = static_cast<float>(((1 - fu) * (1 - fu) + fu * fu) * ((1 - fv) * (1 - fv) + fv * fv));
  return true;
}

// The unit normal of d at pixel (u, v): the plane 1/z = a + b du + c dv fitted over the 7 x 7
// pixels around it (all measured, none off the centre's depth by more than 5%), whose normal in
// the camera frame is (b fx, c fy, a - b fx x0 - c fy y0). Central differences of single pixels
// would tilt a grazing surface's normal away from the ray (their noise lies along it).
bool normalAt(const DepthImage& d, const Intrinsics& K, int u, int v, double max_rms_m, Vec3d& n) {
  constexpr int h = 3;
  if (u - h < 0 || v - h < 0 || u + h >= d.width_px || v + h >= d.height_px) return false;
  const float zc = d.at(u, v);
  if (!isValidDepth(zc)) return false;
  double sw = 0, swu = 0, swv = 0, suu = 0;
  for (int dv = -h; dv <= h; ++dv)
    for (int du = -h; du <= h; ++du) {
      const float z = d.at(u + du, v + dv);
      if (!isValidDepth(z) || std::abs(z - zc) > 0.05f * zc) return false;
      const double w = 1.0 / z;
      sw += w, swu += du * w, swv += dv * w, suu += du * du;
    }
  const double a = sw / 49.0, b = swu / suu, c = swv / suu;
  // Planar: the fit's residuals within the noise (a window across a crease gives a wrong normal).
  double ss = 0;
  for (int dv = -h; dv <= h; ++dv)
    for (int du = -h; du <= h; ++du) {
      const double fit = a + b * du + c * dv;
      if (!(fit > 0)) return false;
      const double r = d.at(u + du, v + dv) - 1.0 / fit;
      ss += r * r;
    }
  if (std::sqrt(ss / 49.0) > max_rms_m) return false;
  const double x0 = (u - K.cx) / K.fx, y0 = (v - K.cy) / K.fy;
  const double bp = b * K.fx, cp = c * K.fy;
  n = Vec3d(bp, cp, a - bp * x0 - cp * y0);
  const double len = n.norm();
  if (!(len > 0)) return false;
  n /= len;
  return true;
}

}  // namespace

void pairSamples(const DepthImage& di, const Isometry3d& T_W_i, const DepthImage& dj, const Isometry3d& T_W_j,
                 const Intrinsics& K, int stride_px, bool normals, std::vector<PairSample>& out, double occlusion_m,
                 const NoiseEstimate* noise) {
  const Isometry3d T_j_i = T_W_j.inverse() * T_W_i;
  const Eigen::Matrix3d R = T_j_i.linear();
  const Vec3d t = T_j_i.translation();
  for (int v = stride_px / 2; v < di.height_px; v += stride_px)
    for (int u = stride_px / 2; u < di.width_px; u += stride_px) {
      const float zi = di.at(u, v);
      if (!isValidDepth(zi)) continue;
      const Vec3d q = R * (K.ray_C(u, v) * zi) + t;
      if (!(q.z() > 0.05)) continue;
      const double uj = K.fx * q.x() / q.z() + K.cx, vj = K.fy * q.y() / q.z() + K.cy;
      float zj = 0, w2 = 1;
      if (!bilinear(dj, uj, vj, zj, w2)) continue;
      const double e = zj - q.z();
      if (std::abs(e) > occlusion_m) continue;
      PairSample s;
      s.e_z_m = static_cast<float>(e);
      s.z_i_m = zi;
      s.z_j_m = zj;
      s.interp_w = w2;
      if (normals) {
        // The normal from frame i, about the pixel itself (a symmetric fit: the pixel's own noise
        // does not tilt it), turned into frame j. From j's pixels it would share noise with the
        // interpolated depth and bias every pair alike. Planar within twice the noise and a
        // millimetre: its normal is the surface's.
        Vec3d n;
        const double max_rms = 2.0 * (noise && noise->valid() ? noise->at(zi) : 0.0) + 0.001;
        if (!normalAt(di, K, u, v, max_rms, n)) continue;
        n = R * n;
        const Vec3d ray = K.ray_C(uj, vj);
        s.g = static_cast<float>(std::abs(n.dot(ray)));
        const Vec3d pj = q;
        // The normal facing the camera, so that e_z g = n . (surface - moved point).
        if (n.dot(ray) > 0) n = -n;
        for (int a = 0; a < 3; ++a) s.p_m[a] = static_cast<float>(pj[a]), s.n[a] = static_cast<float>(n[a]);
      }
      out.push_back(s);
    }
}

}  // namespace detail
}  // namespace mabdi
