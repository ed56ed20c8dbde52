// The Embree wrapper's depth images: render() casts one 16-ray packet per 4x4 tile of pixels (with
// optional per-pixel ray ends and a continuation past them), and layers() counts the surfaces
// behind the first hit of every stride-th pixel.
#include <tbb/blocked_range2d.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <limits>

#include "sensor/embree_scene.hpp"

namespace mabdi {
using namespace embree_detail;

namespace {

// What every tile of one render reads and writes.
struct RenderJob {
  int W = 0, H = 0;
  float zmin = 0, zmax = 0, tfar = 0;
  bool clip_to_range = false, instanced = false;
  const float* max_t = nullptr;   // per-pixel ray ends (0: no ray), or none
  const float* cont_t = nullptr;  // where a ray that met nothing by its end goes on to, or none
  RTCScene scene = nullptr;
  float* depth = nullptr;
  std::uint32_t* obj_ids = nullptr;
  std::uint32_t* prim_ids = nullptr;
  float* bu = nullptr;
  float* bv = nullptr;
};

// One task's packet of 16 rays, cast tile after tile.
class TilePacket {
 public:
  TilePacket(const RenderJob& job, const PixelRays& pr) : job_(job), pr_(pr) {
    rtcInitIntersectContext(&ctx_);
    ctx_.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
    initPacket(rh_, pr.o);  // once per task
    for (int k = 0; k < 16; ++k) {  // column and row offsets of the 16 pixels of a tile
      kc_[k] = static_cast<float>(k & 3);
      kr_[k] = static_cast<float>(k >> 2);
    }
  }

  void cast(int tx, int ty) {
    col0_ = tx * kTile;
    row0_ = ty * kTile;
    full_ = col0_ + kTile <= job_.W && row0_ + kTile <= job_.H;
    aim();
    if (!setEnds()) {
      writeNoRays();
      return;
    }
    rtcIntersect16(valid_, job_.scene, &ctx_, &rh_);
    if (job_.cont_t) continuePastEnds();
    if (full_)
      writeFull();
    else
      writePartial();
  }

 private:
  // The 16 directions from the tile's corner, the hits cleared.
  void aim() {
    const Eigen::Vector3f& dir_col = pr_.dir_col;
    const Eigen::Vector3f& dir_row = pr_.dir_row;
    const Eigen::Vector3f d0 = pr_.dir_c + dir_col * static_cast<float>(col0_) + dir_row * static_cast<float>(row0_);
    for (int k = 0; k < 16; ++k) {
      rh_.ray.dir_x[k] = d0.x() + dir_col.x() * kc_[k] + dir_row.x() * kr_[k];
      rh_.ray.dir_y[k] = d0.y() + dir_col.y() * kc_[k] + dir_row.y() * kr_[k];
      rh_.ray.dir_z[k] = d0.z() + dir_col.z() * kc_[k] + dir_row.z() * kr_[k];
      rh_.hit.geomID[k] = RTC_INVALID_GEOMETRY_ID;
      rh_.hit.primID[k] = RTC_INVALID_GEOMETRY_ID;
      rh_.hit.instID[0][k] = RTC_INVALID_GEOMETRY_ID;
    }
  }

  // Which rays are cast and where they end; false when none is.
  bool setEnds() {
    if (full_ && !job_.max_t) {
      for (int k = 0; k < 16; ++k) {
        valid_[k] = -1;
        rh_.ray.tfar[k] = job_.tfar;
      }
      return true;
    }
    if (full_) {
      // Per-pixel ray ends; a pixel with none casts no ray.
      int n_valid = 0;
      for (int rr = 0; rr < kTile; ++rr) {
        const float* mt = job_.max_t + static_cast<std::size_t>(row0_ + rr) * job_.W + col0_;
        for (int cc = 0; cc < kTile; ++cc) {
          const int k = rr * kTile + cc;
          const float t_end = mt[cc];
          valid_[k] = t_end > 0.0f ? -1 : 0;
          rh_.ray.tfar[k] = t_end > 0.0f ? std::min(t_end, job_.tfar) : 0.0f;
          n_valid += t_end > 0.0f;
        }
      }
      return n_valid > 0;
    }
    bool any = false;
    for (int k = 0; k < 16; ++k) {
      const int col = col0_ + (k & 3), row = row0_ + (k >> 2);
      const float t_end =
          col < job_.W && row < job_.H ? (job_.max_t ? job_.max_t[static_cast<std::size_t>(row) * job_.W + col] : job_.tfar) : 0.0f;
      const bool in = t_end > 0.0f;
      valid_[k] = in ? -1 : 0;
      rh_.ray.tfar[k] = in ? std::min(t_end, job_.tfar) : 0.0f;
      any = any || in;
    }
    return any;
  }

  void writeNoRays() {
    for (int k = 0; k < 16; ++k) {
      const int col = col0_ + (k & 3), row = row0_ + (k >> 2);
      if (col >= job_.W || row >= job_.H) continue;
      const std::size_t p = static_cast<std::size_t>(row) * job_.W + col;
      job_.depth[p] = kInvalidDepth;
      if (job_.obj_ids) job_.obj_ids[p] = job_.prim_ids[p] = RayHits::kNoHit;
    }
  }

  // The rays that met nothing up to their end go on from there, in one more cast of the tile's
  // packet while the nodes it just visited are in cache.
  void continuePastEnds() {
    bool missed = false;
    for (int k = 0; k < 16; ++k) missed = missed || (valid_[k] && rh_.hit.geomID[k] == RTC_INVALID_GEOMETRY_ID);
    if (!missed) return;
    bool again = false;
    for (int k = 0; k < 16; ++k) {
      const int col = col0_ + (k & 3), row = row0_ + (k >> 2);
      const float t_to = valid_[k] && col < job_.W && row < job_.H ? job_.cont_t[static_cast<std::size_t>(row) * job_.W + col] : 0.0f;
      const bool go_on = valid_[k] && rh_.hit.geomID[k] == RTC_INVALID_GEOMETRY_ID && t_to > rh_.ray.tfar[k];
      valid_on_[k] = go_on ? -1 : 0;
      if (go_on) {
        rh_.ray.tnear[k] = rh_.ray.tfar[k];  // a miss leaves tfar at the ray's end
        rh_.ray.tfar[k] = std::min(t_to, job_.tfar);
        again = true;
      }
    }
    if (again) {
      rtcIntersect16(valid_on_, job_.scene, &ctx_, &rh_);
      for (int k = 0; k < 16; ++k) rh_.ray.tnear[k] = 0.0f;
    }
  }

  void writeHit(std::size_t p, int k, bool hit) {
    if (job_.obj_ids) {
      job_.obj_ids[p] = hit ? (job_.instanced ? rh_.hit.instID[0][k] : rh_.hit.geomID[k]) : RayHits::kNoHit;
      job_.prim_ids[p] = hit ? rh_.hit.primID[k] : RayHits::kNoHit;
    }
    if (job_.bu) {
      job_.bu[p] = rh_.hit.u[k];
      job_.bv[p] = rh_.hit.v[k];
    }
  }

  // Whole tile: branch-free depth (and ids) of the four rows.
  void writeFull() {
    for (int rr = 0; rr < kTile; ++rr) {
      const std::size_t p0 = static_cast<std::size_t>(row0_ + rr) * job_.W + col0_;
      for (int cc = 0; cc < kTile; ++cc) {
        const int k = rr * kTile + cc;
        const float z = rh_.ray.tfar[k];
        const bool hit = valid_[k] && rh_.hit.geomID[k] != RTC_INVALID_GEOMETRY_ID;
        const bool ok = hit && (!job_.clip_to_range || (z >= job_.zmin && z <= job_.zmax));
        job_.depth[p0 + cc] = ok ? z : kInvalidDepth;
        writeHit(p0 + cc, k, hit);
      }
    }
  }

  void writePartial() {
    for (int k = 0; k < 16; ++k) {
      const int col = col0_ + (k & 3), row = row0_ + (k >> 2);
      if (col >= job_.W || row >= job_.H) continue;
      const std::size_t p = static_cast<std::size_t>(row) * job_.W + col;
      const bool hit = valid_[k] && rh_.hit.geomID[k] != RTC_INVALID_GEOMETRY_ID;
      float z = hit ? rh_.ray.tfar[k] : kInvalidDepth;
      if (hit && job_.clip_to_range && (z < job_.zmin || z > job_.zmax)) z = kInvalidDepth;
      job_.depth[p] = z;
      writeHit(p, k, hit);
    }
  }

  const RenderJob& job_;
  const PixelRays& pr_;
  RTCIntersectContext ctx_;
  alignas(64) RTCRayHit16 rh_;
  alignas(64) int valid_[16];
  alignas(64) int valid_on_[16];  // the rays that go on past their first end
  alignas(64) float kc_[16];
  alignas(64) float kr_[16];
  int col0_ = 0, row0_ = 0;
  bool full_ = false;
};

}  // namespace

void RayScene::render(const Intrinsics& K, const Isometry3d& T_W_C, RayHits& out, bool want_ids,
                      bool clip_to_range, const std::vector<float>* ray_max_t,
                      const std::vector<float>* ray_continue_t) const {
  if (impl_->dirty)
    throw Error("RayScene::render called before commit(); hint: call commit() after changing objects");
  const int W = K.width_px, H = K.height_px;
  if (out.depth.width_px != W || out.depth.height_px != H) out.depth = DepthImage(W, H);
  const bool want_bary = want_ids && out.fill_barycentrics;
  if (want_ids) {  // every pixel is written below
    out.object_id.resize(K.numPixels());
    out.prim_id.resize(K.numPixels());
  }
  if (want_bary) {
    out.bary_u.resize(K.numPixels());
    out.bary_v.resize(K.numPixels());
  }
  const PixelRays pr(K, T_W_C);
  RenderJob job;
  job.W = W;
  job.H = H;
  job.zmin = static_cast<float>(K.min_depth_m);
  job.zmax = static_cast<float>(K.max_depth_m);
  job.clip_to_range = clip_to_range;
  // With range clipping, nothing beyond the far limit can be valid: stop the rays there (a ray
  // that would hit farther reports a miss, which is invalid all the same).
  job.tfar = clip_to_range ? job.zmax * 1.0001f : std::numeric_limits<float>::infinity();
  job.max_t = ray_max_t && ray_max_t->size() == K.numPixels() ? ray_max_t->data() : nullptr;
  job.cont_t = job.max_t && ray_continue_t && ray_continue_t->size() == K.numPixels() ? ray_continue_t->data() : nullptr;
  job.instanced = impl_->layout == Layout::kInstanced;
  job.scene = impl_->scene;
  job.depth = out.depth.depth_m.data();
  job.obj_ids = want_ids ? out.object_id.data() : nullptr;
  job.prim_ids = want_ids ? out.prim_id.data() : nullptr;
  job.bu = want_bary ? out.bary_u.data() : nullptr;
  job.bv = want_bary ? out.bary_v.data() : nullptr;
  const int tiles_x = (W + kTile - 1) / kTile, tiles_y = (H + kTile - 1) / kTile;
  tbb::parallel_for(tbb::blocked_range2d<int>(0, tiles_y, 0, tiles_x), [&](const tbb::blocked_range2d<int>& r) {
    const DenormalsOffGuard denormals_off;
    TilePacket packet(job, pr);
    for (int ty = r.rows().begin(); ty < r.rows().end(); ++ty)
      for (int tx = r.cols().begin(); tx < r.cols().end(); ++tx) packet.cast(tx, ty);
  });
  impl_->check("rtcIntersect16");
}

double RayScene::layers(const Intrinsics& K, const Isometry3d& T_W_C, int stride_px, float window_m, float min_gap_m,
                        std::size_t* rays) const {
  const int stride = std::max(1, stride_px);
  std::vector<std::uint32_t> px;
  for (int row = 0; row < K.height_px; row += stride)
    for (int col = 0; col < K.width_px; col += stride) px.push_back(static_cast<std::uint32_t>(row * K.width_px + col));
  PixelHits hits;
  std::vector<float> t_near(px.size(), static_cast<float>(K.min_depth_m)), t_far(px.size(), static_cast<float>(K.max_depth_m));
  castPixels(K, T_W_C, px, t_near, t_far, hits);
  // The rays that hit, with the end of their window; then the next surface along each, until none.
  std::vector<std::uint32_t> live, live_px;
  std::vector<float> end;
  for (std::size_t i = 0; i < px.size(); ++i) {
    if (!isValidDepth(hits.depth_m[i])) continue;
    live.push_back(static_cast<std::uint32_t>(i));
    live_px.push_back(px[i]);
    end.push_back(hits.depth_m[i] + window_m);
  }
  const std::size_t n_rays = live.size();
  if (rays) *rays = n_rays;
  if (n_rays == 0) return 0.0;
  std::size_t surfaces = n_rays;
  std::vector<float> from(n_rays);
  for (std::size_t j = 0; j < n_rays; ++j) from[j] = hits.depth_m[live[j]];
  for (int pass = 0; pass < 16 && !live_px.empty(); ++pass) {
    std::vector<float> near(live_px.size());
    for (std::size_t j = 0; j < live_px.size(); ++j) near[j] = from[j] + min_gap_m;
    castPixels(K, T_W_C, live_px, near, end, hits);
    std::vector<std::uint32_t> next_px;
    std::vector<float> next_from, next_end;
    for (std::size_t j = 0; j < live_px.size(); ++j) {
      if (!isValidDepth(hits.depth_m[j])) continue;
      ++surfaces;
      next_px.push_back(live_px[j]);
      next_from.push_back(hits.depth_m[j]);
      next_end.push_back(end[j]);
    }
    live_px.swap(next_px);
    from.swap(next_from);
    end.swap(next_end);
  }
  return static_cast<double>(surfaces) / static_cast<double>(n_rays);
}
}  // namespace mabdi
