#pragma once
// Where a run's frames come from: the Embree simulator or a recorded sequence. Each frame is
// produced once and handed to every method.
#include <memory>
#include <string>
#include <vector>

#include "core/json_util.hpp"
#include "core/mesh.hpp"
#include "core/types.hpp"

namespace mabdi {

struct RunSpec;
struct SceneSpec;

class FrameSource {
 public:
  virtual ~FrameSource() = default;
  virtual int numFrames() const = 0;
  /// Frame k (k = 0, 1, ... in order). `true_points_W`, when given and known, receives the
  /// noise-free observed surface points.
  virtual Frame frame(int k, std::vector<Vec3f>* true_points_W) = 0;
  virtual const Intrinsics& intrinsics() const = 0;
  /// "run" block fields describing the source (scene or dataset, noise, ...).
  virtual json describe() const = 0;
  virtual std::vector<int> eventFrames() const { return {}; }
  virtual bool simulated() const { return false; }
  /// The true surface present at frame k (simulated sources; empty otherwise).
  virtual TriangleMesh surfaceAt(int k) const { return {}; }
  /// The camera-to-world pose of every frame as the mappers get it, known before the frames are read.
  virtual std::vector<Isometry3d> poses() const = 0;
  /// The poses the frames were taken from: a simulation with pose error renders from these and
  /// hands over poses(); otherwise the same.
  virtual std::vector<Isometry3d> truePoses() const = 0;
  /// The scene of a simulated source (its objects, events and motions); null otherwise.
  virtual const SceneSpec* scene() const { return nullptr; }
  /// The sensor model and pose error its frames carry (Frame::sensor; the first frame's motion).
  virtual SigmaModel sensor() const = 0;
};

/// Builds the source of a run: throws (IoError / ConfigError) on a bad scene or dataset.
std::unique_ptr<FrameSource> makeFrameSource(const RunSpec& run);

}  // namespace mabdi
