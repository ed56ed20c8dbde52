#pragma once
// Pre-rendered frame sequences for the microbenchmarks: every benchmark walks a sequence, never
// one frame repeated (a second MABDI pass over the same frame is a no-op).
#include <vector>

#include "scene/scene.hpp"
#include "sensor/depth_sensor.hpp"

namespace mabdi::bench {

struct Sequence {
  SceneSpec spec;
  std::vector<Frame> frames;
};

/// The thesis' bunnies run: 640x480, the reference helix, z-buffer noise, seed 1.
inline const Sequence& bunniesSequence(int n = 50) {
  static Sequence seq = [n] {
    Sequence s;
    s.spec = loadScene("bunnies");
    SimScene scene(s.spec, n);
    const auto poses = s.spec.poses(n);
    NoiseParams np;
    np.model = NoiseModel::kZBuffer;
    DepthSensor sensor(scene.rays(), s.spec.K, np, 1);
    for (int k = 0; k < n; ++k) {
      scene.setFrame(k);
      s.frames.push_back(sensor.capture(k, poses[k]));
    }
    return s;
  }();
  return seq;
}

}  // namespace mabdi::bench
