#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cmath>

#include "baselines/tsdf_mapper.hpp"
#include "core/errors.hpp"
#include "scene/primitives.hpp"
#include "sensor/depth_sensor.hpp"
#include "test_util.hpp"

using namespace mabdi;

namespace {

Frame render(const RayScene& scene, const Intrinsics& K, const Isometry3d& T, int k) {
  DepthSensor sensor(scene, K, NoiseParams{}, 1);
  return sensor.capture(k, {k / 30.0, T});
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 1e9 : v[v.size() / 2];
}

// Geometry tests use one unit of weight per observing frame: the tiny test cameras give voxels a
// footprint under one pixel, which per-ray weighting (the default) would count as a fraction.
TsdfParams params(double vs) {
  TsdfParams p;
  p.voxel_size_m = vs;
  p.extract_every = 0;
  p.weighting = "constant";
  return p;
}

// A few poses around a view of the point `target` from about `dist` metres along +z.
std::vector<Isometry3d> poses(const Vec3d& target, double dist, int n) {
  std::vector<Isometry3d> out;
  for (int k = 0; k < n; ++k) {
    const double a = 0.15 * (k - n / 2.0);
    out.push_back(lookAt(target + Vec3d(dist * std::sin(a), 0.2, dist * std::cos(a)), target, Vec3d::UnitY()));
  }
  return out;
}

}  // namespace

TEST(Tsdf, PlaneVerticesWithinHalfAVoxelAndOnlyWhereRaysWent) {
  const Intrinsics K = test::smallCamera(80, 60);
  RayScene world;
  world.addMesh(makePlane(Vec3d(0, 0, -2.0), Vec3d::UnitZ(), 30, 30));  // z = -2 plane, far larger than the view
  world.commit();
  const double vs = 0.02;
  TsdfMapper m(params(vs));
  const auto T = poses(Vec3d(0, 0, -2.0), 2.0, 3);
  for (int k = 0; k < 3; ++k) m.integrate(render(world, K, T[k], k));
  const TriangleMesh mesh = m.extractMesh();
  ASSERT_GT(mesh.numFaces(), 1000u);
  std::vector<double> d;
  for (const auto& v : mesh.vertices_W) d.push_back(std::abs(v.z() + 2.0));
  EXPECT_LT(median(d), 0.5 * vs);
  // Nothing is meshed where no ray went: every vertex projects into some view (1-voxel margin).
  for (const auto& v : mesh.vertices_W) {
    bool seen = false;
    for (const auto& Tk : T) {
      const Vec3d p = Tk.inverse() * v.cast<double>();
      const double u = K.fx * p.x() / p.z() + K.cx, w = K.fy * p.y() / p.z() + K.cy;
      const double margin = K.fx * 1.5 * vs / p.z();
      seen = seen || (p.z() > 0 && u > -margin && w > -margin && u < K.width_px - 1 + margin && w < K.height_px - 1 + margin);
    }
    ASSERT_TRUE(seen) << v.transpose();
  }
  // The mesh covers the observed surface: observed points have mesh within a voxel.
  RayScene meshed;
  meshed.addMesh(mesh);
  meshed.commit();
  std::vector<Vec3f> truth;
  DepthSensor(world, K, NoiseParams{}, 1).capture(1, {0, T[1]}, &truth);
  int covered = 0, tested = 0;
  for (std::size_t i = 0; i < truth.size(); i += 7, ++tested)
    covered += meshed.closestPoint(truth[i], static_cast<float>(vs)).found ? 1 : 0;
  EXPECT_GT(covered, 0.97 * tested);
}

TEST(Tsdf, BoxVerticesWithinHalfAVoxel) {
  const Intrinsics K = test::smallCamera(80, 60);
  RayScene world;
  const Vec3d lo(-0.4, -0.4, -2.6), hi(0.4, 0.4, -1.8);
  world.addMesh(makeBox(hi - lo, 0.5 * (lo + hi)));
  world.commit();
  const double vs = 0.02;
  TsdfMapper m(params(vs));
  const auto T = poses(Vec3d(0, 0, -2.2), 2.0, 4);
  for (int k = 0; k < 4; ++k) m.integrate(render(world, K, T[k], k));
  const TriangleMesh mesh = m.extractMesh();
  ASSERT_GT(mesh.numFaces(), 300u);
  std::vector<double> d;
  for (const auto& v : mesh.vertices_W) d.push_back(test::distToBoxSurface(v.cast<double>(), lo, hi));
  EXPECT_LT(median(d), 0.5 * vs);
}

TEST(Tsdf, OneAndTwoThreadsGiveTheSameGrid) {
  const Intrinsics K = test::smallCamera(80, 60);
  RayScene world;
  world.addMesh(makeBox(Vec3d(0.5, 0.5, 0.5), Vec3d(0, 0, -2.0)));
  world.addMesh(makePlane(Vec3d(0, 0, -2.8), Vec3d::UnitZ(), 10, 10));
  world.commit();
  const auto T = poses(Vec3d(0, 0, -2.0), 1.8, 2);
  std::uint64_t digest[2];
  for (int threads = 1; threads <= 2; ++threads) {
    tbb::global_control limit(tbb::global_control::max_allowed_parallelism, threads);
    TsdfMapper m(params(0.02));
    for (int k = 0; k < 2; ++k) m.integrate(render(world, K, T[k], k));
    digest[threads - 1] = m.gridDigest();
    EXPECT_GT(*m.stats().voxels, 1000u);
  }
  EXPECT_EQ(digest[0], digest[1]);
}

TEST(Tsdf, SpaceCarvingRemovesAVanishedObjectWithoutItItStays) {
  const Intrinsics K = test::smallCamera(64, 48);
  RayScene world;
  const auto box = world.addMesh(makeBox(Vec3d(0.4, 0.4, 0.4), Vec3d(0, 0, -1.8)));
  world.addMesh(makePlane(Vec3d(0, 0, -2.8), Vec3d::UnitZ(), 10, 10));
  world.commit();
  const auto T = poses(Vec3d(0, 0, -2.3), 1.6, 3);
  // Mesh vertices on the box's front face (z = -1.6), away from the wall at z = -2.8.
  auto boxVertices = [](const TriangleMesh& mesh) {
    int n = 0;
    for (const auto& v : mesh.vertices_W) n += (v.z() > -2.05f) ? 1 : 0;
    return n;
  };
  for (int variant = 0; variant < 4; ++variant) {
    const bool carve = variant % 2 == 1;
    world.setEnabled(box, true);
    world.commit();
    TsdfParams p = params(0.02);
    p.space_carving = carve;
    if (variant >= 2) p.weighting = "per_ray";
    TsdfMapper m(p);
    for (int k = 0; k < 3; ++k) m.integrate(render(world, K, T[k], k));
    const int before = boxVertices(m.extractMesh());
    EXPECT_GT(before, 50) << carve;
    world.setEnabled(box, false);
    world.commit();
    for (int k = 0; k < 12; ++k) m.integrate(render(world, K, T[k % 3], 3 + k));
    const int after = boxVertices(m.extractMesh());
    if (carve) {
      EXPECT_EQ(after, 0);
    } else {
      EXPECT_GE(after, before * 9 / 10);
    }
  }
}

TEST(Tsdf, PerRayWeightIsTheVoxelFootprintInPixels) {
  const Intrinsics K = test::smallCamera(640, 480);  // 17 rays per 2 cm voxel at 2 m
  RayScene world;
  world.addMesh(makePlane(Vec3d(0, 0, -2.0), Vec3d::UnitZ(), 10, 10));
  world.commit();
  TsdfParams p = params(0.02);
  p.weighting = "per_ray";
  TsdfMapper m(p);
  m.integrate(render(world, K, test::lookingDownMinusZ(Vec3d::Zero()), 0));
  // Voxel (0, 0, -100) sits on the optical axis on the plane, 2 m away: fx fy vs^2 / z^2.
  float tsdf = 0, w = 0;
  ASSERT_TRUE(m.voxel(0, 0, -100, &tsdf, &w));
  EXPECT_NEAR(w, K.fx * K.fy * 0.02 * 0.02 / 4.0, 1e-4);
  EXPECT_NEAR(tsdf, 0.0, 1e-5);
  ASSERT_TRUE(m.voxel(0, 0, -99, &tsdf, &w));  // 2 cm in front of the plane, at 1.98 m
  EXPECT_NEAR(w, K.fx * K.fy * 0.02 * 0.02 / (1.98 * 1.98), 1e-4);
  EXPECT_NEAR(tsdf, 0.02, 1e-5);
  // Where a voxel is smaller than a pixel, one observing frame still weighs 1.
  TsdfMapper coarse(p);
  coarse.integrate(render(world, test::smallCamera(64, 48), test::lookingDownMinusZ(Vec3d::Zero()), 0));
  ASSERT_TRUE(coarse.voxel(0, 0, -100, &tsdf, &w));
  EXPECT_FLOAT_EQ(w, 1.0f);
}

TEST(Tsdf, BadParametersAreClearErrors) {
  auto expectError = [](TsdfParams p, const char* field) {
    try {
      TsdfMapper m(p);
      FAIL() << field;
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  };
  TsdfParams p;
  p.voxel_size_m = 0;
  expectError(p, "voxel_size_m");
  p = TsdfParams();
  p.truncation_vox = 0.5;
  expectError(p, "truncation_vox");
  p = TsdfParams();
  p.min_weight = -1;
  expectError(p, "min_weight");
  p = TsdfParams();
  p.weighting = "fancy";
  expectError(p, "weighting");
}

TEST(Tsdf, StatsReportVoxelsMemoryAndLastMesh) {
  const Intrinsics K = test::smallCamera(64, 48);
  RayScene world;
  world.addMesh(makePlane(Vec3d(0, 0, -2.0), Vec3d::UnitZ(), 10, 10));
  world.commit();
  TsdfParams p = params(0.02);
  p.extract_every = 2;
  TsdfMapper m(p);
  m.integrate(render(world, K, test::lookingDownMinusZ(Vec3d::Zero()), 0));
  EXPECT_FALSE(m.stats().faces.has_value());  // no mesh extracted yet
  EXPECT_GT(*m.stats().voxels, 0u);
  EXPECT_GT(m.stats().map_bytes, *m.stats().voxels * 8);
  const FrameResult r = m.integrate(render(world, K, test::lookingDownMinusZ(Vec3d::Zero()), 1));
  EXPECT_TRUE(m.stats().faces.has_value());
  EXPECT_TRUE(std::any_of(r.stages_ms.begin(), r.stages_ms.end(), [](const auto& s) { return s.first == "extract"; }));
}
