// Step 4 of a MABDI frame, the supporting set's 1-D Kalman filter along the ray
// (mabdi/vertex_filter.hpp).
#include "mabdi/vertex_filter.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <cmath>

#include "core/timing.hpp"

namespace mabdi {
namespace detail {

double filterSigma(const VertexFilterParams& p, const Intrinsics& K, double z_m) {
  if (p.sigma.enabled()) return std::max(p.sigma.at(z_m), p.sigma_floor_m);
  if (p.zbuffer_units) {
    const double b = K.max_depth_m / (K.max_depth_m - K.min_depth_m) * K.min_depth_m;  // d = a - b / z
    return p.sensor_sigma * z_m * z_m / b;
  }
  return p.scale_by_z2 ? p.sensor_sigma * z_m * z_m : p.sensor_sigma;
}

}  // namespace detail

namespace {

// The axial (per pixel) and pose (per frame) parts of a vertex's measurement sigma at depth z.
struct SigmaParts {
  double axial, pose;
};
SigmaParts sigmaParts(const VertexFilterParams& p, const Intrinsics& K, double z_m) {
  if (!p.sigma.enabled()) return {detail::filterSigma(p, K, z_m), 0.0};
  return {std::max(p.sigma.axial(z_m), p.sigma_floor_m), p.sigma.pose(z_m)};
}

struct Contribution {
  OmMesh::VertexHandle vh;
  float sn, swr;
};
using Bands = std::vector<std::vector<Contribution>>;

// The supporting measurements of every stride-th pixel, summed per face along each row into its
// three vertices' contributions; bands of rows in parallel.
std::size_t gather(const MeshMap& map, const Frame& frame, const RayHits& E, const VertexFilterParams& p,
                   const std::vector<float>* weight, Bands& bands) {
  const int W = frame.K.width_px, H = frame.K.height_px;
  const DepthUnits u(p, frame.K);
  const int stride = std::max(p.stride_px, 1);
  const int n_rows = (H + stride - 1) / stride;
  std::vector<RayScene::MeshView> views(map.rays().numObjects());
  for (std::uint32_t obj = 0; obj < views.size(); ++obj) views[obj] = map.rays().meshView(obj);
  constexpr int kBand = 8;
  const int n_bands = (n_rows + kBand - 1) / kBand;
  bands.resize(static_cast<std::size_t>(n_bands));
  for (auto& b : bands) b.clear();
  std::vector<std::size_t> counts(static_cast<std::size_t>(n_bands), 0);
  tbb::parallel_for(tbb::blocked_range<int>(0, n_bands, 1), [&](const tbb::blocked_range<int>& rg) {
    for (int band = rg.begin(); band < rg.end(); ++band) {
      auto& out = bands[band];
      std::uint32_t cur_obj = RayHits::kNoHit, cur_prim = RayHits::kNoHit;
      std::array<OmMesh::VertexHandle, 3> corners;
      Contribution sums[3];
      auto flush = [&] {
        for (int k = 0; k < 3; ++k)
          if (corners[k].is_valid() && sums[k].sn > 0) out.push_back(sums[k]);
        cur_obj = cur_prim = RayHits::kNoHit;
      };
      for (int rr = band * kBand; rr < std::min(n_rows, (band + 1) * kBand); ++rr) {
        const int row = rr * stride;
        for (int col = 0; col < W; col += stride) {
          const std::size_t i = static_cast<std::size_t>(row) * W + col;
          const float z = frame.depth.depth_m[i], e = E.depth.depth_m[i];
          if (!isValidDepth(z) || !isValidDepth(e) || E.object_id[i] == RayHits::kNoHit) continue;
          const float dc = std::abs(u.code(z) - u.code(e)), t_s = u.thr(p.explained, z);
          const float t_r = p.refine_band > p.explained ? u.thr(p.refine_band, z) : t_s;
          if (dc > t_r) continue;  // too far off to speak for this surface
          const float huber = dc > t_s ? t_s / dc : 1.0f;
          if (E.object_id[i] != cur_obj || E.prim_id[i] != cur_prim) {
            flush();
            cur_obj = E.object_id[i];
            cur_prim = E.prim_id[i];
            corners = map.corners(cur_obj, cur_prim, views);
            for (int k = 0; k < 3; ++k) sums[k] = Contribution{corners[k], 0.0f, 0.0f};
          }
          const float wpx = (weight ? (*weight)[i] : 1.0f) * huber;
          const float lambda[3] = {1.0f - E.bary_u[i] - E.bary_v[i], E.bary_u[i], E.bary_v[i]};
          const float r = z - e;
          ++counts[band];
          for (int k = 0; k < 3; ++k) {
            if (!(lambda[k] > 0)) continue;
            sums[k].sn += lambda[k] * wpx;
            sums[k].swr += lambda[k] * wpx * r;
          }
        }
        flush();
      }
    }
  });
  std::size_t n = 0;
  for (std::size_t c : counts) n += c;
  return n;
}

// The contributions into the vertices' sums, in parallel by vertex (part k takes the vertices of
// index k mod kParts, in band order: the same sums whatever the threads). Returns those touched.
std::vector<OmMesh::VertexHandle> accumulate(MeshMap& map, const Bands& bands, int stamp) {
  constexpr int kParts = 4;
  std::vector<OmMesh::VertexHandle> touched_of[kParts];
  tbb::parallel_for(tbb::blocked_range<int>(0, kParts, 1), [&](const tbb::blocked_range<int>& rg) {
    for (int part = rg.begin(); part < rg.end(); ++part)
      for (const auto& band : bands)
        for (const Contribution& c : band) {
          if (c.vh.idx() % kParts != part || map.isDeleted(c.vh)) continue;
          VertexFilter& f = map.filter(c.vh);
          if (f.touched != stamp) {
            f.touched = stamp;
            f.sn = f.swr = 0;
            touched_of[part].push_back(c.vh);
          }
          f.sn += c.sn;
          f.swr += c.swr;
        }
  });
  std::vector<OmMesh::VertexHandle> touched;
  for (const auto& t : touched_of) touched.insert(touched.end(), t.begin(), t.end());
  return touched;
}

}  // namespace

std::vector<FirstObservation> filterFirstObservations(const Frame& frame, const TriangleMesh& S,
                                                      const VertexFilterParams& p) {
  std::vector<FirstObservation> out(S.vertices_W.size());
  const Isometry3d T_C_W = frame.T_W_C.inverse();
  for (std::size_t v = 0; v < S.vertices_W.size(); ++v) {
    const double z = (T_C_W * S.vertices_W[v].cast<double>()).z();
    if (z > 0) out[v].sigma_z_m = static_cast<float>(detail::filterSigma(p, frame.K, z));
  }
  return out;
}

VertexFilterStats filterVertices(MeshMap& map, const Frame& frame, const RayHits& E, const VertexFilterParams& p, int stamp,
                                 const std::vector<float>* weight) {
  VertexFilterStats st;
  const std::size_t n_px = frame.depth.size();
  if (E.depth.size() != n_px || E.object_id.size() != n_px || E.bary_u.size() != n_px) return st;
  auto t0 = Clock::now();
  auto lap = [&](double& ms) {
    ms = msSince(t0);
    t0 = Clock::now();
  };
  thread_local Bands bands_scratch;
  Bands& bands = bands_scratch;
  st.measurements = gather(map, frame, E, p, weight, bands);
  lap(st.gather_ms);
  const std::vector<OmMesh::VertexHandle> touched = accumulate(map, bands, stamp);
  st.vertices_touched = touched.size();
  lap(st.accumulate_ms);
  const Isometry3d T_C_W = frame.T_W_C.inverse();
  const Vec3d c_W = frame.T_W_C.translation();
  std::vector<MeshMap::Move> moves;
  double moved_m = 0;
  for (const OmMesh::VertexHandle vh : touched) {
    VertexFilter& f = map.filter(vh);
    const Vec3d v = map.point(vh).cast<double>();
    const double z = (T_C_W * v).z();
    if (!(z > 0) || !(f.sn > 0) || !(f.sigma0_m > 0)) continue;
    const SigmaParts s = sigmaParts(p, frame.K, z);
    const double R = s.axial * s.axial / f.sn + s.pose * s.pose;
    double P = f.var_m2;
    const double dz = detail::kalmanStep(P, f.swr / f.sn, R);
    f.var_m2 = static_cast<float>(std::max(P, 1e-12));
    const Vec3d ray = v - c_W;
    const double range = ray.norm();
    double d = dz * range / z;  // along the ray
    const double bound = p.max_move_sigmas * f.sigma0_m;
    if (std::abs(f.moved_m + d) > bound) {
      d = std::copysign(bound, f.moved_m + d) - f.moved_m;
      ++st.vertices_clamped;
    }
    if (!(std::abs(d) > p.min_move_sigmas * f.sigma0_m)) continue;
    f.moved_m += static_cast<float>(d);
    moves.push_back({vh, (v + ray / range * d).cast<float>()});
    moved_m += std::abs(d);
  }
  st.vertices_moved = moves.size();
  st.mean_move_m = moves.empty() ? 0.0 : moved_m / static_cast<double>(moves.size());
  lap(st.solve_ms);
  st.patches_updated = map.moveVertices(moves, stamp);
  lap(st.move_ms);
  return st;
}

}  // namespace mabdi
