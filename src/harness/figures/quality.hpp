#pragma once
// Reconstruction quality.
//   Simulated runs: the reference surface is what the sensor observed (the noise-free hit points of
//   all frames, voxel down-sampled at tau_min/2, kept only where the scene's surface is at the end);
//   reconstructions are sampled uniformly by area at the same density. Accuracy: distances from
//   reconstruction samples to the true surface. Completeness: distances from reference points to
//   the reconstruction. Precision, recall and F-score at each tau (Tanks and Temples), Chamfer-L1.
//   Nearest distances are Embree point queries against the triangles (RayScene::closestPoint).
//   Real runs: depth consistency (the final mesh rendered at every input pose against the measured
//   depth).
#include <array>
#include <cstdint>
#include <vector>

#include "core/json_util.hpp"
#include "core/key_counts.hpp"
#include "core/mesh.hpp"
#include "core/types.hpp"

namespace mabdi {

class RayScene;

struct QualityParams {
  std::vector<double> taus_m = {0.01, 0.05};
  /// Recorded runs: depth consistency also within k sigma(z) of the frames' sensor model, per pixel
  /// (core/sigma_model.hpp), for each k here; empty: none.
  std::vector<double> sigmas;
  /// Simulated runs: depth consistency too (the final mesh against the simulated measurements, as
  /// for a recording), in the quality block's "depth_consistency".
  bool depth_consistency = false;
  int every = 0;                   // also sample quality every K frames (0: final mesh only)
  std::size_t max_samples = 1000000;  // cap on reconstruction samples (uniformly thinned beyond)
  /// Completeness is measured from at most this many reference points: a uniform subset, drawn
  /// with `seed` (results/README.md gives the bound on the figures).
  std::size_t max_reference = 100000;
  std::uint64_t seed = 1;
  bool enabled = true;
  double spacing_m() const;        // tau_min / 2
};

/// Noise-free observed points, voxel down-sampled as they arrive.
class ReferenceCloud {
 public:
  explicit ReferenceCloud(double spacing_m) : spacing_m_(spacing_m) {}
  void add(const std::vector<Vec3f>& points_W);
  /// The points (first arrival per voxel).
  const std::vector<Vec3f>& points() const { return points_; }
  /// Only the points within `tol_m` of `surface` (the scene as it is at the end).
  std::vector<Vec3f> onSurface(const TriangleMesh& surface, float tol_m = 1e-3f) const;
  /// The same against a BVH of that surface already built (a kFlat RayScene).
  std::vector<Vec3f> onSurface(const RayScene& surface, float tol_m = 1e-3f) const;

 private:
  double spacing_m_;
  // The occupied cells: blocks of 8 x 8 x 8 cells, each a 512-bit mask. A table of the cells
  // themselves outgrew the cache (2.4 M cells on bunnies, 134 MB) and every lookup waited for
  // memory (bunnies_noise: 0.7-0.9 s of add() a run; 0.25-0.29 s of the frame loop's rest with
  // the blocks).
  PointCounts blocks_;                              // block -> 1 + its index in masks_
  std::vector<std::array<std::uint64_t, 8>> masks_;  // bit (x + 8 y + 64 z) of a block's cells
  std::vector<Vec3f> points_;
};

/// Uniform area samples, about one per spacing^2 (at most max_samples, thinned uniformly);
/// deterministic for a seed.
std::vector<Vec3f> sampleSurface(const TriangleMesh& mesh, double spacing_m, std::size_t max_samples,
                                 std::uint64_t seed);

/// At most `max` of `points`: a uniform random subset for the seed, in the points' own order.
std::vector<Vec3f> uniformSubset(const std::vector<Vec3f>& points, std::size_t max, std::uint64_t seed);

namespace detail {
/// The points' indices in Morton (Z-order) order of their coordinates, quantized to 21 bits per
/// axis over their bounding box: neighbours in the order are neighbours in space.
std::vector<std::uint32_t> mortonOrder(const std::vector<Vec3f>& points);
}  // namespace detail

/// Distance from each point to the nearest triangle of `mesh` (capped at cap_m), in parallel. The
/// queries run in Morton order (the results stay in the points' order): consecutive queries then
/// walk the same BVH nodes and triangles, which halves the time of append's reference queries.
std::vector<double> distancesToMesh(const std::vector<Vec3f>& points, const TriangleMesh& mesh, float cap_m = 10.0f);
/// The same against a BVH already built (`rays`: a kFlat RayScene of the mesh; empty: all cap_m).
std::vector<double> distancesToMesh(const std::vector<Vec3f>& points, const RayScene& rays, float cap_m = 10.0f);

/// {"reference_points", "reference_tested", "samples", "accuracy": {"mean_m","median_m","p90_m","rms_m"},
///  "completeness": {"mean_m","median_m","p90_m"}, "chamfer_l1_m",
///  "per_tau": [{"tau_m","precision","recall","fscore","completion_ratio"}]}
json meshQuality(const TriangleMesh& recon, const TriangleMesh& truth, const std::vector<Vec3f>& reference,
                 const QualityParams& p);
/// The same with the BVHs of the reconstruction and of the truth already built (kFlat scenes of
/// those meshes; the figures are the same): a harness shares them with the pictures.
json meshQuality(const TriangleMesh& recon, const RayScene& recon_rays, const RayScene& truth_rays,
                 const std::vector<Vec3f>& reference, const QualityParams& p);

/// Depth consistency of a mesh over recorded frames: {"frames", "depth_l1_m" (mean |D - R| over
/// pixels valid in both), "valid_in_both", "missing_ratio" (measured pixels with no rendered
/// surface), "per_tau": [{"tau_m", "explained_ratio", "in_front_ratio", "behind_ratio"}]} where
/// the explained ratio is the fraction of measured pixels whose rendered depth is within tau, and
/// the others those whose rendered surface lies more than tau in front of the measurement (the
/// mesh occludes it) or behind it.
struct DepthConsistencyAccumulator {
  std::vector<double> taus_m;
  /// Thresholds of k sigma(D) per pixel (`sigma` of the frame), in "per_sigma": [{"sigmas": k,
  /// "explained_ratio", "in_front_ratio", "behind_ratio"}]; frames whose sensor model is kNone are
  /// left out of it.
  std::vector<double> sigmas;
  std::vector<std::size_t> explained_s, in_front_s;
  std::size_t measured_s = 0, both_s = 0;
  void add(const DepthImage& measured_depth, const DepthImage& rendered, const SigmaModel& sigma);
  double l1_sum = 0;
  std::size_t both = 0, measured = 0, frames = 0;
  std::vector<std::size_t> explained, in_front;
  void add(const DepthImage& measured_depth, const DepthImage& rendered);
  json result() const;
};

}  // namespace mabdi
