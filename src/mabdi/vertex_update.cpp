// Step 4 of a MABDI frame, the supporting set: vertices refined by probabilistic quadrics (see
// vertex_update.hpp for the formulas, the first observation and the move bound).
#include "mabdi/vertex_update.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <cmath>

#include "core/timing.hpp"
#include "mabdi/depth_units.hpp"

namespace mabdi {
namespace detail {

double axialSigma(const VertexUpdateParams& p, const Intrinsics& K, double z_m) {
  if (p.sigma.enabled()) return std::max(p.sigma.at(z_m), p.sigma_floor_m);
  if (p.zbuffer_units) {
    const double b = K.max_depth_m / (K.max_depth_m - K.min_depth_m) * K.min_depth_m;  // d = a - b / z
    return p.sensor_sigma * z_m * z_m / b;
  }
  return p.scale_by_z2 ? p.sensor_sigma * z_m * z_m : p.sensor_sigma;
}

bool depthNormalIn(const DepthImage& D, const Intrinsics& K, const DepthUnits& u, int col, int row, int r,
                   const VertexUpdateParams& p, double sigma_z, Vec3d& n_C, double& sigma_n2, const float* inv_z) {
  const int W = D.width_px, H = D.height_px;
  if (col - r < 0 || col + r >= W || row - r < 0 || row + r >= H || col < 1 || row < 1 || col + 1 >= W || row + 1 >= H)
    return false;
  const float z0 = D.at(col, row);
  if (!isValidDepth(z0)) return false;
  // Continuity in the run's units: z-buffer values differ by b |1/z - 1/z0| (d = a - b / z).
  const double t = u.thrJump(p.discontinuity, z0) * static_cast<double>(r + 1);
  const double inv0 = inv_z ? inv_z[static_cast<std::size_t>(row) * W + col] : 1.0 / z0, b = static_cast<double>(u.zb);
  double du = 0, dv = 0;  // sums of 1/z differences over three rows / columns
  auto tap = [&](int c, int rr, double& inv) {
    const std::size_t i = static_cast<std::size_t>(rr) * W + c;
    const float z = D.depth_m[i];
    if (!isValidDepth(z)) return false;
    inv = inv_z ? inv_z[i] : 1.0 / z;
    return u.zbuf ? b * std::abs(inv - inv0) <= t : std::abs(static_cast<double>(z) - z0) <= t;
  };
  for (int k = -1; k <= 1; ++k) {
    double ia, ib, ic, id;
    if (!tap(col + r, row + k, ia) || !tap(col - r, row + k, ib) || !tap(col + k, row + r, ic) || !tap(col + k, row - r, id))
      return false;
    du += ia - ib;
    dv += ic - id;
  }
  const double wu = du / (6.0 * r), wv = dv / (6.0 * r), w0 = inv0;
  const double up = (col - K.cx) / K.fx, vp = (row - K.cy) / K.fy;
  n_C = Vec3d(K.fx * wu, K.fy * wv, w0 - up * K.fx * wu - vp * K.fy * wv);
  const double len = n_C.norm();
  if (!(len > 0)) return false;
  n_C /= len;
  if (n_C.dot(Vec3d(up, vp, 1.0)) > 0) n_C = -n_C;  // towards the camera
  const double baseline_m = 2.0 * r * z0 / std::sqrt(K.fx * K.fy);
  sigma_n2 = std::min(1.0, std::max(p.min_sigma_n * p.min_sigma_n, 2.0 * sigma_z * sigma_z / (3.0 * baseline_m * baseline_m)));
  return true;
}

bool depthNormal(const DepthImage& D, const Intrinsics& K, int col, int row, int r, const VertexUpdateParams& p,
                 double sigma_z, Vec3d& n_C, double& sigma_n2, const float* inv_z) {
  return depthNormalIn(D, K, DepthUnits(p, K), col, row, r, p, sigma_z, n_C, sigma_n2, inv_z);
}

void addPlane(VertexState& s, const Vec3d& n, const Vec3d& a_W, double sigma_n2, double w) {
  addPlaneAt(s, n, a_W - Vec3d(s.x0[0], s.x0[1], s.x0[2]), sigma_n2, w);
}

void addPlaneAt(VertexState& s, const Vec3d& n, const Vec3d& d, double sigma_n2, double w) {
  // M = n n^T + sigma_n^2 I; A += w M; g += w M d, with d = a - x0.
  const double nd = n.dot(d);
  addPlaneMatrix(s.A, n, sigma_n2, w);
  for (int k = 0; k < 3; ++k) s.g[k] += static_cast<float>(w * (n[k] * nd + sigma_n2 * d[k]));
}

void addFootPointSums(VertexState& s, const float A[6], const float rn[3]) {
  // Each plane's anchor is the vertex now, moved by -n r: g += w M (offset - n r) = A offset - rn,
  // since M n = (1 + sigma_n^2) n.
  const float* o = s.offset;
  for (int k = 0; k < 6; ++k) s.A[k] += A[k];
  s.g[0] += A[0] * o[0] + A[1] * o[1] + A[2] * o[2] - rn[0];
  s.g[1] += A[1] * o[0] + A[3] * o[1] + A[4] * o[2] - rn[1];
  s.g[2] += A[2] * o[0] + A[4] * o[1] + A[5] * o[2] - rn[2];
}

Vec3d minimiser(const VertexState& s) {
  // A symmetric positive definite 3x3 solve in closed form (the adjugate), in double.
  const Vec3d x0(s.x0[0], s.x0[1], s.x0[2]);
  const double a = s.A[0], b = s.A[1], c = s.A[2], d = s.A[3], e = s.A[4], f = s.A[5];
  const double c00 = d * f - e * e, c01 = c * e - b * f, c02 = b * e - c * d;
  const double c11 = a * f - c * c, c12 = b * c - a * e, c22 = a * d - b * b;
  const double det = a * c00 + b * c01 + c * c02;
  // Sylvester: every leading minor positive (an empty or degenerate quadric keeps x0).
  if (!(a > 0) || !(c22 > 0) || !(det > 1e-12 * a * c22 * std::max(a, std::max(d, f)))) return x0;
  const double g0 = s.g[0], g1 = s.g[1], g2 = s.g[2];
  const Vec3d delta(c00 * g0 + c01 * g1 + c02 * g2, c01 * g0 + c11 * g1 + c12 * g2, c02 * g0 + c12 * g1 + c22 * g2);
  const Vec3d x = x0 + delta / det;
  return x.allFinite() ? x : x0;
}

}  // namespace detail

std::vector<FirstObservation> firstObservations(const Frame& frame, const TriangleMesh& S,
                                                const std::vector<std::uint32_t>& vertex_pixel, const VertexUpdateParams& p) {
  std::vector<FirstObservation> out(S.vertices_W.size());
  const Isometry3d T_C_W = frame.T_W_C.inverse();
  const Eigen::Matrix3d R = frame.T_W_C.linear();
  const int W = frame.K.width_px;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, out.size(), 1024), [&](const tbb::blocked_range<std::size_t>& rg) {
    for (std::size_t v = rg.begin(); v < rg.end(); ++v) {
      FirstObservation& fo = out[v];
      const double z = (T_C_W * S.vertices_W[v].cast<double>()).z();
      fo.sigma_z_m = static_cast<float>(detail::axialSigma(p, frame.K, z));
      if (v >= vertex_pixel.size() || !(z > 0)) continue;
      const std::uint32_t px = vertex_pixel[v];
      Vec3d n_C;
      double sn2 = 0;
      if (!detail::depthNormal(frame.depth, frame.K, static_cast<int>(px % W), static_cast<int>(px / W), p.normal_px, p,
                               fo.sigma_z_m, n_C, sn2))
        continue;
      fo.n_W = (R * n_C).cast<float>();
      fo.sigma_n2 = static_cast<float>(sn2);
      fo.weight = static_cast<float>(1.0 / (static_cast<double>(fo.sigma_z_m) * fo.sigma_z_m));
    }
  });
  return out;
}

namespace {
// The measurements of a run of pixels whose rays hit the same face, summed for one of its
// vertices: sum w (n n^T + sigma_n^2 I) (symmetric: xx xy xz yy yz zz) and sum w (1 + sigma_n^2) r n,
// so that the vertex's quadric gains A += A_sum and g += A_sum offset - rn_sum (the foot point of
// each plane is the vertex as it stands, moved by -n r).
struct Contribution {
  OmMesh::VertexHandle vh;
  float A[6];
  float rn[3];
};
}  // namespace

namespace {

using Bands = std::vector<std::vector<Contribution>>;

// Every measurement's contributions, computed in parallel per band of rows (reads only). Returns
// the number of measurements.
std::size_t gatherMeasurements(const MeshMap& map, const Frame& frame, const RayHits& E, const VertexUpdateParams& p,
                               Bands& bands) {
  const int W = frame.K.width_px, H = frame.K.height_px;
  const DepthUnits u(p, frame.K);
  const Eigen::Matrix3d R = frame.T_W_C.linear();
  const int stride = std::max(p.stride_px, 1);
  const int n_rows = (H + stride - 1) / stride;
  // Each object's triangles, looked up once for the frame.
  std::vector<RayScene::MeshView> views(map.rays().numObjects());
  for (std::uint32_t obj = 0; obj < views.size(); ++obj) views[obj] = map.rays().meshView(obj);
  constexpr int kBand = 8;
  const int n_bands = (n_rows + kBand - 1) / kBand;
  if (bands.size() < static_cast<std::size_t>(n_bands)) bands.resize(n_bands);
  for (auto& b : bands) b.clear();
  std::vector<std::size_t> band_measurements(n_bands, 0);
  // sigma_z = sigma_per_z2 z^2 + sigma_const (axialSigma, without its divisions per pixel).
  const double s1 = detail::axialSigma(p, frame.K, 1.0), s2 = detail::axialSigma(p, frame.K, 2.0);
  const double sigma_per_z2 = (s2 - s1) / 3.0, sigma_const = s1 - sigma_per_z2;
  // 1/z of every pixel once: each normal reads twelve of them.
  thread_local std::vector<float> inv_scratch;
  std::vector<float>& inv_z = inv_scratch;
  inv_z.resize(frame.depth.size());
  const float* z_px = frame.depth.depth_m.data();
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, inv_z.size(), 16384), [&](const tbb::blocked_range<std::size_t>& rg) {
    for (std::size_t i = rg.begin(); i < rg.end(); ++i) inv_z[i] = z_px[i] > 0.0f ? 1.0f / z_px[i] : 0.0f;
  });
  tbb::parallel_for(tbb::blocked_range<int>(0, n_bands, 1), [&](const tbb::blocked_range<int>& rg) {
    for (int band = rg.begin(); band < rg.end(); ++band) {
      auto& out = bands[band];
      // The face being summed, and its three vertices' sums.
      std::uint32_t cur_obj = RayHits::kNoHit, cur_prim = RayHits::kNoHit;
      std::array<OmMesh::VertexHandle, 3> corners;
      Contribution sums[3];
      auto flush = [&] {
        for (int k = 0; k < 3; ++k)
          if (corners[k].is_valid() && sums[k].A[0] + sums[k].A[3] + sums[k].A[5] > 0) out.push_back(sums[k]);
        cur_obj = cur_prim = RayHits::kNoHit;
      };
      for (int rr = band * kBand; rr < std::min(n_rows, (band + 1) * kBand); ++rr) {
        const int row = rr * stride;
        for (int col = 0; col < W; col += stride) {
          const std::size_t i = static_cast<std::size_t>(row) * W + col;
          const float z = frame.depth.depth_m[i], e = E.depth.depth_m[i];
          if (!isValidDepth(z) || !isValidDepth(e) || E.object_id[i] == RayHits::kNoHit) continue;
          if (std::abs(u.code(z) - u.code(e)) > u.thr(p.explained, z)) continue;  // not supporting
          if (E.object_id[i] != cur_obj || E.prim_id[i] != cur_prim) {
            flush();
            cur_obj = E.object_id[i];
            cur_prim = E.prim_id[i];
            corners = map.corners(cur_obj, cur_prim, views);
            for (int k = 0; k < 3; ++k) sums[k] = Contribution{corners[k], {0, 0, 0, 0, 0, 0}, {0, 0, 0}};
          }
          const double sigma_z = u.sigma.enabled() ? u.sigmaM(z) : sigma_per_z2 * static_cast<double>(z) * z + sigma_const;
          Vec3d n_C;
          double sn2 = 0;
          if (!detail::depthNormalIn(frame.depth, frame.K, u, col, row, p.normal_px, p, sigma_z, n_C, sn2, inv_z.data())) continue;
          const Vec3d n = R * n_C;
          // The hit h and the measured point p lie on the pixel's ray: the map's offset from the
          // measured plane at the hit, r = n^T (h - p), needs no normal of the map.
          const Vec3d ray_W = R * frame.K.ray_C(col, row);
          const double r = n.dot(ray_W) * (static_cast<double>(e) - static_cast<double>(z));
          const double lambda[3] = {1.0 - E.bary_u[i] - E.bary_v[i], E.bary_u[i], E.bary_v[i]};
          const double w = 1.0 / (sigma_z * sigma_z);
          ++band_measurements[band];
          for (int k = 0; k < 3; ++k) {
            if (!(lambda[k] > 0)) continue;
            const double wk = w * lambda[k];
            addPlaneMatrix(sums[k].A, n, sn2, wk);
            for (int m = 0; m < 3; ++m) sums[k].rn[m] += static_cast<float>(wk * (1.0 + sn2) * r * n[m]);
          }
        }
        flush();  // faces are summed along a row only (bands are the parallel unit)
      }
    }
  });
  std::size_t n = 0;
  for (std::size_t m : band_measurements) n += m;
  return n;
}

// The contributions summed into the vertices' quadrics, in parallel by vertex: part k takes the
// vertices with index k modulo kParts, in the order the bands list them (the same sums whatever
// the thread count). Returns the vertices touched.
std::vector<OmMesh::VertexHandle> accumulate(MeshMap& map, const Bands& bands, int stamp) {
  constexpr int kParts = 4;
  std::vector<OmMesh::VertexHandle> touched_of[kParts];
  tbb::parallel_for(tbb::blocked_range<int>(0, kParts, 1), [&](const tbb::blocked_range<int>& rg) {
    for (int part = rg.begin(); part < rg.end(); ++part)
      for (const auto& band : bands)
        for (const Contribution& c : band) {
          if (c.vh.idx() % kParts != part || map.isDeleted(c.vh)) continue;
          VertexState& s = map.state(c.vh);
          detail::addFootPointSums(s, c.A, c.rn);
          if (s.touched != stamp) {
            s.touched = stamp;
            touched_of[part].push_back(c.vh);
          }
        }
  });
  std::vector<OmMesh::VertexHandle> touched;
  for (const auto& t : touched_of) touched.insert(touched.end(), t.begin(), t.end());
  return touched;
}

// Each touched vertex to its minimiser, within the bound about x0; short moves are skipped.
std::vector<MeshMap::Move> solve(MeshMap& map, const std::vector<OmMesh::VertexHandle>& touched, const VertexUpdateParams& p,
                                 VertexUpdateStats& st) {
  std::vector<MeshMap::Move> moves;
  double moved_m = 0;
  for (const OmMesh::VertexHandle vh : touched) {
    const VertexState& s = map.state(vh);
    const Vec3d x0(s.x0[0], s.x0[1], s.x0[2]);
    Vec3d x = detail::minimiser(s);
    const double bound = p.max_move_sigmas * s.sigma0_m;
    if ((x - x0).norm() > bound) {
      x = x0 + (x - x0).normalized() * bound;
      ++st.vertices_clamped;
    }
    const double d = (x - map.point(vh).cast<double>()).norm();
    if (!(d > p.min_move_sigmas * s.sigma0_m)) continue;
    moves.push_back({vh, x.cast<float>()});
    moved_m += d;
  }
  st.vertices_moved = moves.size();
  st.mean_move_m = moves.empty() ? 0.0 : moved_m / static_cast<double>(moves.size());
  return moves;
}

}  // namespace

VertexUpdateStats updateVertices(MeshMap& map, const Frame& frame, const RayHits& E, const VertexUpdateParams& p, int stamp) {
  VertexUpdateStats st;
  const std::size_t n_px = frame.depth.size();
  if (E.depth.size() != n_px || E.object_id.size() != n_px || E.bary_u.size() != n_px) return st;
  auto t0 = Clock::now();
  auto lap = [&](double& ms) {
    ms = msSince(t0);
    t0 = Clock::now();
  };
  thread_local Bands bands_scratch;  // reused: capacity stays
  st.measurements = gatherMeasurements(map, frame, E, p, bands_scratch);
  lap(st.gather_ms);
  const std::vector<OmMesh::VertexHandle> touched = accumulate(map, bands_scratch, stamp);
  st.vertices_touched = touched.size();
  lap(st.accumulate_ms);
  const std::vector<MeshMap::Move> moves = solve(map, touched, p, st);
  lap(st.solve_ms);
  st.patches_updated = map.moveVertices(moves, stamp);
  lap(st.move_ms);
  return st;
}

}  // namespace mabdi
