#pragma once
// The small analytic scenes of the MABDI tests (test_mabdi.cpp, test_adaptive.cpp): a frame
// rendered noise-free, a plane frame, a box in front of a wall, and frames with pushed pixels.
#include "scene/primitives.hpp"
#include "sensor/depth_sensor.hpp"
#include "test_util.hpp"

namespace mabdi::test_scenes {

inline Frame renderFrame(const RayScene& scene, const Intrinsics& K, const Isometry3d& T, int index = 0) {
  DepthSensor sensor(scene, K, NoiseParams{}, 1);
  return sensor.capture(index, {index / 30.0, T});
}

inline Frame planeFrame(const Intrinsics& K, double z_m) {
  Frame f;
  f.K = K;
  f.depth = DepthImage(K.width_px, K.height_px, static_cast<float>(z_m));
  return f;
}

using test::distToBoxSurface;

// A wall at z = -3 with a box [lo, hi] in front of it.
struct BoxWall {
  RayScene world;
  std::uint32_t box;
  Vec3d lo, hi;
  explicit BoxWall(const Vec3d& box_lo = Vec3d(-0.3, -0.3, -2.3), const Vec3d& box_hi = Vec3d(0.3, 0.3, -1.7))
      : lo(box_lo), hi(box_hi) {
    box = world.addMesh(makeBox(hi - lo, 0.5 * (lo + hi)));
    world.addMesh(makePlane(Vec3d(0, 0, -3.0), Vec3d::UnitZ(), 20, 20));
    world.commit();
  }
};

// The wall of BoxWall seen once, and that frame with 40 scattered pixels, or a 3x3 cluster at
// rows 20-22, columns 30-32, pushed 0.5 m behind.
struct PushedPixels {
  Frame f, scattered, cluster;
  explicit PushedPixels(const RayScene& world) {
    const Isometry3d T = lookAt(Vec3d(0.1, 0.1, 0), Vec3d(0, 0, -2.5), Vec3d::UnitY());
    f = renderFrame(world, test::smallCamera(64, 48), T, 0);
    scattered = cluster = f;
    for (int k = 0; k < 40; ++k) scattered.depth.depth_m[(k * 97) % f.depth.size()] += 0.5f;
    for (int r = 20; r < 23; ++r)
      for (int c = 30; c < 33; ++c) cluster.depth.at(c, r) += 0.5f;
  }
};


}  // namespace mabdi::test_scenes
