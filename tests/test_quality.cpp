#include <gtest/gtest.h>

#include "harness/quality.hpp"
#include "scene/primitives.hpp"
#include "sensor/ray_scene.hpp"
#include "test_util.hpp"

using namespace mabdi;

namespace {
// A 0.5 m x 0.5 m square in the z = 0 plane, tessellated into a grid of triangles.
TriangleMesh square(double x0, double x1, double z = 0.0, int n = 20) {
  TriangleMesh m;
  const double y0 = -0.25, y1 = 0.25;
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i)
      m.vertices_W.emplace_back(static_cast<float>(x0 + (x1 - x0) * i / n), static_cast<float>(y0 + (y1 - y0) * j / n),
                                static_cast<float>(z));
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const auto p = static_cast<std::uint32_t>(j * (n + 1) + i), w = static_cast<std::uint32_t>(n + 1);
      m.triangles.push_back({p, p + 1, p + w});
      m.triangles.push_back({p + 1, p + w + 1, p + w});
    }
  return m;
}

QualityParams params() {
  QualityParams p;
  p.taus_m = {0.005, 0.05};
  return p;
}

std::vector<Vec3f> referenceOf(const TriangleMesh& truth, const QualityParams& p) {
  ReferenceCloud cloud(p.spacing_m());
  cloud.add(sampleSurface(truth, p.spacing_m() / 3, 10000000, 7));  // dense, then down-sampled
  return cloud.points();
}
}  // namespace

TEST(Quality, SampleSurfaceHasTheRequestedDensity) {
  const TriangleMesh m = square(-0.25, 0.25);
  const auto s = sampleSurface(m, 0.005, 10000000, 1);
  EXPECT_NEAR(static_cast<double>(s.size()), 0.25 / (0.005 * 0.005), 0.02 * 10000);
  EXPECT_LE(sampleSurface(m, 0.001, 5000, 1).size(), 5200u);  // capped and thinned
  EXPECT_EQ(sampleSurface(m, 0.005, 10000000, 1), s);          // deterministic
}

TEST(Quality, ReferenceCloudKeepsOnePointPerVoxel) {
  ReferenceCloud c(0.01);
  std::vector<Vec3f> pts;
  for (int i = 0; i < 100; ++i)
    for (int j = 0; j < 100; ++j) pts.emplace_back(0.001f * i + 0.0005f, 0.001f * j + 0.0005f, 0.0005f);
  c.add(pts);
  c.add(pts);
  EXPECT_EQ(c.points().size(), 100u);  // a 10 cm square at 1 cm cells
}

TEST(Quality, TheTrueSurfaceItselfScoresPerfectly) {
  const QualityParams p = params();
  const TriangleMesh truth = square(-0.25, 0.25);
  const json q = meshQuality(truth, truth, referenceOf(truth, p), p);
  EXPECT_LT(q["accuracy"]["mean_m"].get<double>(), 1e-6);
  EXPECT_LT(q["completeness"]["mean_m"].get<double>(), 1e-6);
  for (const auto& t : q["per_tau"]) EXPECT_DOUBLE_EQ(t["fscore"].get<double>(), 1.0);
}

TEST(Quality, ShiftedByOneCentimetre) {
  const QualityParams p = params();
  const TriangleMesh truth = square(-0.25, 0.25);
  const json q = meshQuality(square(-0.25, 0.25, 0.01), truth, referenceOf(truth, p), p);
  EXPECT_NEAR(q["accuracy"]["mean_m"].get<double>(), 0.01, 2e-4);
  EXPECT_NEAR(q["accuracy"]["median_m"].get<double>(), 0.01, 2e-4);
  EXPECT_NEAR(q["chamfer_l1_m"].get<double>(), 0.01, 3e-4);
  EXPECT_DOUBLE_EQ(q["per_tau"][0]["fscore"].get<double>(), 0.0);  // tau = 5 mm
  EXPECT_DOUBLE_EQ(q["per_tau"][1]["fscore"].get<double>(), 1.0);  // tau = 5 cm
}

TEST(Quality, HalfTheSurfaceGivesHalfCompletion) {
  const QualityParams p = params();
  const TriangleMesh truth = square(-0.25, 0.25);
  const json q = meshQuality(square(-0.25, 0.0), truth, referenceOf(truth, p), p);
  EXPECT_NEAR(q["per_tau"][0]["completion_ratio"].get<double>(), 0.5, 0.02);
  EXPECT_DOUBLE_EQ(q["per_tau"][0]["precision"].get<double>(), 1.0);
  EXPECT_LT(q["accuracy"]["mean_m"].get<double>(), 1e-6);
}

TEST(Quality, DepthConsistencyOfAPerfectAndAShiftedMap) {
  const Intrinsics K = test::smallCamera(64, 48);
  const Isometry3d T = test::lookingDownMinusZ(Vec3d::Zero());
  RayScene world;
  world.addMesh(makePlane(Vec3d(0, 0, -2.0), Vec3d::UnitZ(), 20, 20));
  world.commit();
  RayHits measured;
  world.render(K, T, measured, false, true);
  RayScene shifted;
  shifted.addMesh(makePlane(Vec3d(0, 0, -2.03), Vec3d::UnitZ(), 20, 20));
  shifted.commit();
  RayHits r;
  DepthConsistencyAccumulator same, off;
  same.taus_m = off.taus_m = {0.01, 0.05};
  world.render(K, T, r, false, true);
  same.add(measured.depth, r.depth);
  shifted.render(K, T, r, false, true);
  off.add(measured.depth, r.depth);
  EXPECT_LT(same.result()["depth_l1_m"].get<double>(), 1e-6);
  EXPECT_DOUBLE_EQ(same.result()["per_tau"][0]["explained_ratio"].get<double>(), 1.0);
  EXPECT_NEAR(off.result()["depth_l1_m"].get<double>(), 0.03, 1e-4);
  EXPECT_DOUBLE_EQ(off.result()["per_tau"][0]["explained_ratio"].get<double>(), 0.0);
  EXPECT_DOUBLE_EQ(off.result()["per_tau"][1]["explained_ratio"].get<double>(), 1.0);
}
