// A stage of a MABDI frame on a real sensor: the faces' evidence over frames (mabdi/evidence.hpp).
#include "mabdi/evidence.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>

namespace mabdi {
namespace detail {

bool settleFace(FaceEvidence& ev, const EvidenceParams& p, std::size_t* trusted_now) {
  if (ev.now_conflict > ev.now_support) {
    if (ev.conflict < 255) ++ev.conflict;
  } else if (ev.now_support > 0) {
    if (ev.support < 255) ++ev.support;
    if (p.support_cap == 0) ev.conflict = 0;  // a support frame clears the conflicts
    if (!ev.trusted() && ev.support >= p.trust_frames) {
      ev.flags |= FaceEvidence::kTrusted;
      ev.idle = 0;
      if (trusted_now) ++*trusted_now;
    }
  }
  // With support_cap, the conflicts must also outnumber the supports (counted up to the cap).
  return ev.conflict >= p.conflict_frames && (p.support_cap == 0 || ev.conflict > std::min<int>(ev.support, p.support_cap));
}

}  // namespace detail

namespace {

struct FaceRef {
  std::uint32_t obj, prim;
};

// What a face whose centroid is `c_W` sees at the pixel it projects to: nothing (outside the image,
// no measurement there, or the face is hidden: the ray of that pixel meets another surface in front
// of it, or the sensor sees something in front of it), support (the measurement lies within the
// band of the face), a conflict (beyond it by more than the free-space threshold) or neither
// (in view, between the two).
enum class Look { kNone, kSupport, kConflict, kConfirmedConflict, kIdle };
struct Projector {
  const Frame& frame;
  const RayHits& E;
  const DepthUnits& u;
  double explained, free_space;
  const PixelMask& confirmed;
  Eigen::Matrix4f T_C_W;
  Look operator()(const Vec3f& c_W) const {
    const Eigen::Vector4f c = T_C_W * Eigen::Vector4f(c_W.x(), c_W.y(), c_W.z(), 1.0f);
    if (!(c.z() > 0)) return Look::kNone;
    const Intrinsics& K = frame.K;
    const int col = static_cast<int>(std::floor(K.fx * c.x() / c.z() + K.cx + 0.5));
    const int row = static_cast<int>(std::floor(K.fy * c.y() / c.z() + K.cy + 0.5));
    if (col < 0 || row < 0 || col >= K.width_px || row >= K.height_px) return Look::kNone;
    const std::size_t i = static_cast<std::size_t>(row) * K.width_px + col;
    const float z = frame.depth.depth_m[i];
    if (!isValidDepth(z)) return Look::kNone;
    const float cf = u.code(c.z()), cz = u.code(z), band = u.thr(explained, z);
    if (cf > cz + band) return Look::kNone;  // behind what the sensor sees there
    // The front-most surface on that pixel's ray: no other map surface in front of the face.
    const float e = i < E.depth.depth_m.size() ? E.depth.depth_m[i] : kInvalidDepth;
    if (isValidDepth(e) && u.code(e) < cf - band) return Look::kNone;
    if (std::abs(cf - cz) <= band) return Look::kSupport;
    // Seen through onto trusted geometry there (the pixel's own ray confirmed it): beyond the band
    // is enough. Otherwise beyond the free-space threshold.
    if (!confirmed.empty() && confirmed[i] && cz - cf > band) return Look::kConfirmedConflict;
    return cz - cf > u.thr(free_space, z) ? Look::kConflict : Look::kIdle;
  }
};

}  // namespace

void confirmedConflicts(const MeshMap& map, const Frame& frame, const RayHits& E, const std::vector<PixelSet>& set,
                        const DepthUnits& u, double explained, PixelMask& confirmed) {
  confirmed.clear();
  const int W = frame.K.width_px, H = frame.K.height_px;
  // Every pixel, not only every stride-th: faces no ray met read the mask at their centroid's pixel.
  const int stride = 1;
  std::vector<std::uint32_t> px;
  std::vector<float> t_near, t_far;
  for (int row = 0; row < H; row += stride)
    for (int col = 0; col < W; col += stride) {
      const std::size_t i = static_cast<std::size_t>(row) * W + col;
      const float z = frame.depth.depth_m[i], e0 = E.depth.depth_m[i];
      // A conflict, or a measurement behind the face beyond the band but within the free-space
      // threshold: confirmed, either counts.
      const bool behind = set[i] == PixelSet::kRemoved ||
                          (set[i] == PixelSet::kInvalid && isValidDepth(z) && isValidDepth(e0) && u.code(e0) < u.code(z) - u.thr(explained, z));
      if (!behind || !isValidDepth(e0)) continue;
      const float d_end = u.code(z) + u.thr(explained, z);
      const float end = u.zbuf ? (d_end < u.za ? u.zb / (u.za - d_end) : 1e30f) : d_end;
      px.push_back(static_cast<std::uint32_t>(i));
      t_near.push_back(E.depth.depth_m[i] * 1.0001f + 1e-4f);  // just past the face it sees through
      t_far.push_back(std::min(end * 1.0001f + 1e-4f, 1e30f));
    }
  if (px.empty()) return;
  RayScene::PixelHits behind;
  map.rays().castPixels(frame.K, frame.T_W_C, px, t_near, t_far, behind);
  confirmed.assign(set.size(), 0);
  for (std::size_t j = 0; j < px.size(); ++j) {
    const float e = behind.depth_m[j], z = frame.depth.depth_m[px[j]];
    if (!isValidDepth(e) || std::abs(u.code(e) - u.code(z)) > u.thr(explained, z)) continue;
    const std::uint32_t obj = behind.object_id[j], prim = behind.prim_id[j];
    if (obj < map.numEvidenceObjects() && map.isLiveFace(obj, prim) && map.evidenceOf(obj)[prim].trusted()) confirmed[px[j]] = 1;
  }
}

namespace {

// 1. The pixels speak for the faces their rays meet first (serial: faces are shared by pixels):
//    the faces they touched.
std::vector<FaceRef> pixelsSpeak(MeshMap& map, const Frame& frame, const RayHits& E, const std::vector<PixelSet>& set,
                                 const PixelMask& confirmed, const EvidenceParams& p, std::uint16_t now, EvidenceStats& st) {
  const int W = frame.K.width_px, H = frame.K.height_px;
  const std::size_t n_obj = map.numEvidenceObjects();
  std::vector<FaceRef> touched;
  const int stride = std::max(1, p.stride_px);
  if (E.object_id.size() == set.size() && E.prim_id.size() == set.size()) {
    for (int row = 0; row < H; row += stride)
      for (int col = 0; col < W; col += stride) {
        const std::size_t i = static_cast<std::size_t>(row) * W + col;
        const PixelSet s = set[i];
        if (s != PixelSet::kSupporting && s != PixelSet::kRemoved) continue;
        const std::uint32_t obj = E.object_id[i], prim = E.prim_id[i];
        if (obj >= n_obj || !map.isLiveFace(obj, prim)) continue;
        FaceEvidence& ev = map.evidence(obj)[prim];
        if (ev.stamp != now) {
          ev.stamp = now;
          ev.now_support = ev.now_conflict = 0;
          ev.flags &= static_cast<std::uint8_t>(~FaceEvidence::kConfirmedNow);
          touched.push_back({obj, prim});
        }
        if (s == PixelSet::kSupporting) {
          ++st.support_px;
          if (ev.now_support < 255) ++ev.now_support;
        } else {
          ++st.conflict_px;
          if (ev.now_conflict < 255) ++ev.now_conflict;
          if (!confirmed.empty() && confirmed[i]) ev.flags |= FaceEvidence::kConfirmedNow;
        }
      }
  }
  return touched;
}

// 2. Each face the pixels spoke for settles its frame.
void settleTouched(MeshMap& map, const std::vector<FaceRef>& touched, const EvidenceParams& p,
                   std::vector<std::vector<std::uint8_t>>& gone, EvidenceStats& st) {
  auto mark = [&](std::uint32_t obj, std::uint32_t prim) {
    auto& g = gone[obj];
    if (g.empty()) g.assign(map.evidence(obj).size(), 0);
    g[prim] = 1;
  };
  for (const FaceRef& f : touched) {
    FaceEvidence& ev = map.evidence(f.obj)[f.prim];
    const bool supported = ev.now_support > 0 && ev.now_support >= ev.now_conflict;
    st.faces_supported += supported;
    st.faces_conflicted += ev.now_conflict > ev.now_support;
    const bool confirmed_now = (ev.flags & FaceEvidence::kConfirmedNow) && ev.now_conflict > ev.now_support;
    const bool condemned = detail::settleFace(ev, p, &st.faces_trusted_now) || confirmed_now;
    const bool expired = !supported && detail::idleFace(ev, p);
    if (condemned || expired) {
      mark(f.obj, f.prim);
      (condemned ? st.faces_condemned : st.faces_expired) += 1;
      st.faces_confirmed += confirmed_now;
    }
  }
}

// 3. The faces no pixel ray met (small ones, or those the rays pass at their corners, as the grid's
//    are), by their centroid's pixel, when they are the front-most surface there. In parallel over
//    the objects (each writes only its own faces' evidence and marks).
void unmetFaces(MeshMap& map, const Frame& frame, const RayHits& E, const PixelMask& confirmed, const DepthUnits& u,
                double explained, double free_space, const EvidenceParams& p, std::uint16_t now,
                std::vector<std::vector<std::uint8_t>>& gone, EvidenceStats& st) {
  const std::size_t n_obj = map.numEvidenceObjects();
  const Projector look{frame, E, u, explained, free_space, confirmed, frame.T_W_C.inverse().matrix().cast<float>()};
  std::vector<std::size_t> expired_of(n_obj, 0), condemned_of(n_obj, 0), trusted_now_of(n_obj, 0), prov_of(n_obj, 0),
      trusted_of(n_obj, 0), supported_of(n_obj, 0), conflicted_of(n_obj, 0), confirmed_of(n_obj, 0);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n_obj, 4), [&](const tbb::blocked_range<std::size_t>& rg) {
    for (std::size_t obj = rg.begin(); obj < rg.end(); ++obj) {
      auto& evs = map.evidence(static_cast<std::uint32_t>(obj));
      if (evs.empty()) continue;
      const RayScene::MeshView mv = map.rays().meshView(static_cast<std::uint32_t>(obj));
      for (std::size_t prim = 0; prim < evs.size() && prim < mv.num_triangles; ++prim) {
        if (!map.isLiveFace(static_cast<std::uint32_t>(obj), static_cast<std::uint32_t>(prim))) continue;
        FaceEvidence& ev = evs[prim];
        if (ev.stamp != now) {  // settled above otherwise
          const std::uint32_t* t = mv.triangles + 3 * prim;
          Vec3f c = Vec3f::Zero();
          for (int k = 0; k < 3; ++k) c += Eigen::Map<const Vec3f>(mv.vertices_xyz + 3 * static_cast<std::size_t>(t[k])) / 3.0f;
          const Look l = look(c);
          if (l != Look::kNone) {
            ev.now_support = l == Look::kSupport;
            ev.now_conflict = l == Look::kConflict || l == Look::kConfirmedConflict;
            supported_of[obj] += ev.now_support;
            conflicted_of[obj] += ev.now_conflict;
            const bool condemned = detail::settleFace(ev, p, &trusted_now_of[obj]) || l == Look::kConfirmedConflict;
            const bool expired = l != Look::kSupport && detail::idleFace(ev, p);
            if (condemned || expired) {
              auto& g = gone[obj];
              if (g.empty()) g.assign(evs.size(), 0);
              g[prim] = 1;
              (condemned ? condemned_of[obj] : expired_of[obj]) += 1;
              confirmed_of[obj] += l == Look::kConfirmedConflict;
            }
          }
        }
        (ev.trusted() ? trusted_of[obj] : prov_of[obj]) += 1;
      }
    }
  });
  for (std::size_t obj = 0; obj < n_obj; ++obj) {
    st.faces_expired += expired_of[obj];
    st.faces_condemned += condemned_of[obj];
    st.faces_supported += supported_of[obj];
    st.faces_conflicted += conflicted_of[obj];
    st.faces_confirmed += confirmed_of[obj];
    st.faces_trusted_now += trusted_now_of[obj];
    st.faces_provisional += prov_of[obj];
    st.faces_trusted += trusted_of[obj];
  }
}

}  // namespace

EvidenceStats updateEvidence(MeshMap& map, const Frame& frame, const RayHits& E, const std::vector<PixelSet>& set,
                             const PixelMask& confirmed, const DepthUnits& u, double explained, double free_space,
                             const EvidenceParams& p, int stamp, std::vector<std::vector<std::uint8_t>>& gone) {
  EvidenceStats st;
  const std::uint16_t now = static_cast<std::uint16_t>(stamp & 0xFFFF);
  gone.assign(map.numEvidenceObjects(), {});
  const std::vector<FaceRef> touched = pixelsSpeak(map, frame, E, set, confirmed, p, now, st);
  settleTouched(map, touched, p, gone, st);
  unmetFaces(map, frame, E, confirmed, u, explained, free_space, p, now, gone, st);
  return st;
}

}  // namespace mabdi
