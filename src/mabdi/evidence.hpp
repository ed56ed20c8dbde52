#pragma once
// A stage of a MABDI frame on a real sensor: the evidence of every map face, accumulated over frames
// before a face is trusted or removed (SurfelMeshing's confidence, ElasticFusion's unstable
// surfels, BAD SLAM's free-space violations; ../shared/MABDI.md).
//
// Per frame, every stride-th measured pixel whose ray hits the map speaks for the face its ray meets
// first (the front-most face on that ray, never one behind it):
//   * support: the measurement lies within the supporting band of the face (|D - E| <= explained);
//   * conflict: it lies beyond the face by more than the free-space threshold (the face is in
//     free space: the sensor sees through it).
// A face no pixel ray met (smaller than a pixel, or met only at its corners, as the grid's faces
// are) speaks through the pixel its centroid projects to, when it is the front-most surface there.
// Per face and frame the majority decides: a frame in which more of its pixels conflict than
// support is a conflict frame, otherwise a frame with support is a support frame, which clears the
// face's conflicts. Then:
//   * a face seen through in conflict_frames frames with no support in between is removed, so a
//     face seen through once stays and removal never follows one frame's evidence alone;
//   * only trusted geometry removes other geometry at once: a conflict frame whose measurements
//     land on a trusted face behind (a surface that frames before established) removes the face;
//   * new faces are provisional (their making measurement is their first support); support in
//     trust_frames frames makes a face trusted;
//   * a provisional face that is in view (its centroid projects onto a measurement not in front of
//     it) without support in expire_frames frames is removed; trusted faces never expire.
// Free functions over the map's evidence arrays (MeshMap::evidence); the caller removes the marked
// faces (MeshMap::removeMarked).
#include <cstddef>
#include <cstdint>
#include <vector>

#include "core/types.hpp"
#include "mabdi/classify.hpp"
#include "mabdi/depth_units.hpp"
#include "mabdi/map_update.hpp"
#include "sensor/ray_scene.hpp"

namespace mabdi {

struct EvidenceParams {
  int trust_frames = 10;   // ElasticFusion: unstable until confidence 10
  int expire_frames = 20;  // ElasticFusion: deleted if still unstable after 20 frames; 0: never
  int conflict_frames = 2;
  /// 0: a support frame clears a face's conflicts, and conflict_frames of them in a row remove it.
  /// > 0: conflicts are kept, and remove the face once there are conflict_frames of them and more
  /// than its support frames, counted up to this cap (BAD SLAM: violations outnumber observations;
  /// SurfelMeshing caps a surfel's confidence at 5).
  int support_cap = 5;
  int stride_px = 2;       // every stride-th pixel of every stride-th row speaks
};

struct EvidenceStats {
  std::size_t support_px = 0, conflict_px = 0;  // pixels that spoke
  std::size_t faces_supported = 0, faces_conflicted = 0;
  std::size_t faces_trusted_now = 0;            // became trusted this frame
  std::size_t faces_condemned = 0;              // marked: seen through in conflict_frames frames
  std::size_t faces_expired = 0;                // marked: provisional, idle for expire_frames frames
  std::size_t faces_confirmed = 0;              // of the condemned: seen through onto trusted geometry
  std::size_t faces_provisional = 0, faces_trusted = 0;  // after the frame, before the removal
};

namespace detail {
/// One face's frame, from its pixel counts: a conflict frame (more conflicting pixels than
/// supporting), a support frame, or neither (no pixel). Updates the counts and flags; returns true
/// when the face is to be removed.
bool settleFace(FaceEvidence& ev, const EvidenceParams& p, std::size_t* trusted_now = nullptr);
/// A provisional face in view without support this frame: one idle frame more; true when it expires.
inline bool idleFace(FaceEvidence& ev, const EvidenceParams& p) {
  if (ev.trusted() || p.expire_frames <= 0) return false;
  if (ev.idle < 255) ++ev.idle;
  return ev.idle >= p.expire_frames;
}
}  // namespace detail

/// The evidence of one frame: the pixels of `set` (kSupporting: support; kRemoved: conflict) speak
/// for the faces their rays hit (E with ids); faces settle; provisional faces in view idle.
/// `confirmed`, if not empty, marks the conflict pixels whose measurement lands on a trusted face
/// behind the one they see through (MeshMap-side recast by the caller). `gone`
/// receives, per map object, the faces to remove (1), empty for objects with none. `stamp` tells
/// this frame from the last (the mapper's frame counter).
EvidenceStats updateEvidence(MeshMap& map, const Frame& frame, const RayHits& E, const std::vector<PixelSet>& set,
                             const PixelMask& confirmed, const DepthUnits& u, double explained, double free_space,
                             const EvidenceParams& p, int stamp, std::vector<std::vector<std::uint8_t>>& gone);
/// The pixels whose measurement lies behind the face their ray meets by more than the band (the
/// conflicts of `set`, and the kInvalid pixels short of the free-space threshold) and whose ray,
/// past that face, meets a trusted face of the map within the band of the measurement
/// (|D - E| <= explained): the free space in front of a surface that frames before established,
/// which the caller counts as a conflict whatever its depth. One more cast for those pixels only.
/// `confirmed` is left empty when no pixel is confirmed (its buffer is kept).
void confirmedConflicts(const MeshMap& map, const Frame& frame, const RayHits& E, const std::vector<PixelSet>& set,
                        const DepthUnits& u, double explained, PixelMask& confirmed);

}  // namespace mabdi
