#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <set>

#include "harness/figures/quality.hpp"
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
  const std::size_t capped = sampleSurface(m, 0.001, 5000, 1).size();  // capped and thinned
  EXPECT_LE(capped, 5200u);
  EXPECT_GE(capped, 4800u);
  EXPECT_EQ(sampleSurface(m, 0.005, 10000000, 1), s);  // deterministic
  // Another seed: other points, the same density, and uniform over the square (a quarter of the
  // samples in each quadrant, within 3 standard deviations of a binomial count).
  const auto s2 = sampleSurface(m, 0.005, 10000000, 2);
  EXPECT_NE(s2, s);
  EXPECT_NEAR(static_cast<double>(s2.size()), static_cast<double>(s.size()), 0.02 * 10000);
  for (const auto* set : {&s, &s2}) {
    std::size_t quadrant[4] = {0, 0, 0, 0};
    for (const auto& p : *set) {
      ASSERT_LE(std::abs(p.x()), 0.25f + 1e-6f);
      ASSERT_LE(std::abs(p.y()), 0.25f + 1e-6f);
      ASSERT_NEAR(p.z(), 0.0f, 1e-6f);
      ++quadrant[(p.x() > 0) + 2 * (p.y() > 0)];
    }
    const double n = static_cast<double>(set->size()), sd = std::sqrt(n * 0.25 * 0.75);
    for (std::size_t q : quadrant) EXPECT_NEAR(static_cast<double>(q), n / 4, 3 * sd);
  }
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

TEST(Quality, ReferenceCloudKeepsTheFirstPointOfEachVoxelAcrossBlocksAndSigns) {
  // A cube of 24 x 24 x 24 voxels of 1 cm around the origin (blocks of 8 on both sides of zero),
  // each voxel visited by three points in scrambled order: one point per voxel, the first to come.
  ReferenceCloud c(0.01);
  std::vector<Vec3f> pts;
  std::vector<std::array<int, 3>> first_of;  // the voxel of each kept point, in arrival order
  std::set<std::array<int, 3>> seen;
  std::uint32_t x = 7;
  for (int n = 0; n < 3 * 24 * 24 * 24; ++n) {
    x = x * 1664525u + 1013904223u;
    const int v = static_cast<int>((x >> 8) % (24 * 24 * 24));
    const std::array<int, 3> vox{v % 24 - 12, (v / 24) % 24 - 12, v / 576 - 12};
    const float f = static_cast<float>((x >> 4) % 8 + 1) / 10.0f;  // somewhere inside the voxel
    pts.emplace_back(0.01f * (vox[0] + f), 0.01f * (vox[1] + f), 0.01f * (vox[2] + f));
    if (seen.insert(vox).second) first_of.push_back(vox);
  }
  c.add(pts);
  c.add(pts);
  ASSERT_EQ(c.points().size(), first_of.size());
  for (std::size_t i = 0; i < first_of.size(); ++i)
    for (int a = 0; a < 3; ++a) ASSERT_EQ(static_cast<int>(std::floor(c.points()[i][a] / 0.01)), first_of[i][a]) << i;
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

TEST(Quality, FScoreIsTheHarmonicMeanAndChamferTheMeanOfBothDirections) {
  // Half the square, against the whole: precision 1, recall 1/2, so F = 2 P R / (P + R) = 2/3
  // (an arithmetic mean would give 3/4). Accuracy 0; completeness: the missing half's points lie
  // uniformly 0 to 0.25 m from the kept half's edge, 0.125 m on average, so 0.0625 m over all;
  // Chamfer-L1 is the mean of the two directions, 0.03125 m (their sum or maximum: 0.0625 m).
  const QualityParams p = params();
  const TriangleMesh truth = square(-0.25, 0.25);
  const json q = meshQuality(square(-0.25, 0.0), truth, referenceOf(truth, p), p);
  for (const auto& t : q["per_tau"]) {
    const double P = t["precision"].get<double>(), R = t["recall"].get<double>();
    EXPECT_DOUBLE_EQ(P, 1.0);
    EXPECT_NEAR(R, 0.5 + t["tau_m"].get<double>() / 0.5, 0.02);  // the band within tau of the edge counts too
    EXPECT_NEAR(t["fscore"].get<double>(), 2 * P * R / (P + R), 1e-12);
  }
  EXPECT_NEAR(q["per_tau"][0]["fscore"].get<double>(), 2.0 / 3.0, 0.02);
  EXPECT_NEAR(q["completeness"]["mean_m"].get<double>(), 0.0625, 0.002);
  EXPECT_NEAR(q["chamfer_l1_m"].get<double>(), 0.03125, 0.001);
}

TEST(Quality, DepthConsistencyCountsOnlyMeasuredPixelsAndComparesOnlyWhereBothAreValid) {
  // Measured D (4 x 2): six valid pixels. Rendered R misses two of them, covers a pixel that D
  // does not measure, and is off by 3 cm at one: L1 over the 4 pixels valid in both is
  // (0 + 0.03 + 0 + 0) / 4; explained at 1 cm: 3 of the 6 measured pixels; at 5 cm: 4 of 6.
  const float x = kInvalidDepth;
  DepthImage D(4, 2), R(4, 2);
  D.depth_m = {2.0f, 2.0f, 2.0f, x, 2.0f, 2.0f, 2.0f, x};
  R.depth_m = {2.0f, 2.03f, x, 2.0f, 2.0f, x, 2.0f, 2.0f};
  DepthConsistencyAccumulator acc;
  acc.taus_m = {0.01, 0.05};
  acc.add(D, R);
  const json r = acc.result();
  EXPECT_EQ(r["measured_pixels"], 6);
  EXPECT_EQ(r["valid_in_both"], 4);
  EXPECT_NEAR(r["depth_l1_m"].get<double>(), 0.03 / 4, 1e-6);
  EXPECT_DOUBLE_EQ(r["per_tau"][0]["explained_ratio"].get<double>(), 3.0 / 6.0);
  EXPECT_DOUBLE_EQ(r["per_tau"][1]["explained_ratio"].get<double>(), 4.0 / 6.0);
  // An empty rendering explains nothing, and a second frame adds to the counts.
  acc.add(D, DepthImage(4, 2));
  const json r2 = acc.result();
  EXPECT_EQ(r2["frames"], 2);
  EXPECT_EQ(r2["measured_pixels"], 12);
  EXPECT_EQ(r2["valid_in_both"], 4);
  EXPECT_DOUBLE_EQ(r2["per_tau"][1]["explained_ratio"].get<double>(), 4.0 / 12.0);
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

TEST(Quality, UniformSubsetIsExactInSizeSeededAndUnbiased) {
  std::vector<Vec3f> pts;
  for (int i = 0; i < 20000; ++i) pts.emplace_back(static_cast<float>(i), 0.f, 0.f);
  EXPECT_EQ(uniformSubset(pts, 30000, 1).size(), pts.size());  // under the cap: all, as they are
  const auto a = uniformSubset(pts, 2000, 1), b = uniformSubset(pts, 2000, 1), c = uniformSubset(pts, 2000, 2);
  ASSERT_EQ(a.size(), 2000u);
  double mean = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i], b[i]);
    if (i) {
      EXPECT_LT(a[i - 1].x(), a[i].x());  // distinct, in the points' order
    }
    mean += a[i].x() / a.size();
  }
  EXPECT_NEAR(mean, 9999.5, 3 * 5773.5 / std::sqrt(2000.0));  // uniform: the mean index within 3 sigma
  EXPECT_NE(a, c);
}

TEST(Quality, MortonOrderWalksTheCubeInZOrderAndDistancesKeepThePointsOrder) {
  // The corners of a unit cube, listed backwards: Z-order has x as its lowest bit, then y, then z.
  std::vector<Vec3f> corners;
  for (int n = 7; n >= 0; --n) corners.emplace_back(static_cast<float>(n & 1), static_cast<float>((n >> 1) & 1), static_cast<float>(n >> 2));
  const std::vector<std::uint32_t> order = detail::mortonOrder(corners);
  ASSERT_EQ(order.size(), 8u);
  for (std::uint32_t k = 0; k < 8; ++k) EXPECT_EQ(order[k], 7 - k);
  // The queries run in that order, the distances come back in the points' own.
  const TriangleMesh plane = square(-0.25, 0.25);
  std::vector<Vec3f> pts;
  for (int i = 0; i < 50; ++i) pts.emplace_back(0.01f * static_cast<float>(i % 7), 0.f, 0.001f * static_cast<float>(i));
  const std::vector<double> d = distancesToMesh(pts, plane);
  for (int i = 0; i < 50; ++i) EXPECT_NEAR(d[i], 0.001 * i, 1e-6);
}

TEST(Quality, CompletenessFromASubsetOfTheReferenceStaysWithinItsBound) {
  QualityParams p = params();
  const TriangleMesh truth = square(-0.25, 0.25);
  const std::vector<Vec3f> ref = referenceOf(truth, p);
  const TriangleMesh half = square(-0.25, 0.0);
  const json all = meshQuality(half, truth, ref, p);
  p.max_reference = 1000;
  ASSERT_GT(ref.size(), 4000u);
  const json some = meshQuality(half, truth, ref, p);
  EXPECT_EQ(some["reference_tested"], 1000);
  EXPECT_EQ(all["reference_tested"], ref.size());
  // Recall near 1/2 from 1,000 points: binomial sigma 0.016; four sigmas.
  EXPECT_NEAR(some["per_tau"][0]["recall"].get<double>(), all["per_tau"][0]["recall"].get<double>(), 0.064);
  EXPECT_NE(some["per_tau"][0]["recall"].get<double>(), all["per_tau"][0]["recall"].get<double>());
}

TEST(Quality, DepthConsistencySplitsTheUnexplainedIntoMissingInFrontAndBehind) {
  // Ten measured pixels at 2 m: rendered at 2.001 (explained), 1.95 (in front by 5 cm), 2.03
  // (behind) and unrendered (missing), in 4, 3, 2 and 1 pixels.
  DepthImage D(10, 1, 2.0f), R(10, 1, 2.001f);
  for (int i = 4; i < 7; ++i) R.depth_m[i] = 1.95f;
  for (int i = 7; i < 9; ++i) R.depth_m[i] = 2.03f;
  R.depth_m[9] = kInvalidDepth;
  DepthConsistencyAccumulator acc;
  acc.taus_m = {0.01, 0.1};
  acc.sigmas = {3.0};
  SigmaModel s;
  s.kind = SigmaModel::Kind::kCoefficients;
  s.c0_m = 0.004;  // 3 sigma = 1.2 cm
  s.c2_per_m = 0;
  acc.add(D, R, s);
  const json j = acc.result();
  EXPECT_DOUBLE_EQ(j["missing_ratio"].get<double>(), 0.1);
  EXPECT_DOUBLE_EQ(j["per_tau"][0]["explained_ratio"].get<double>(), 0.4);
  EXPECT_DOUBLE_EQ(j["per_tau"][0]["in_front_ratio"].get<double>(), 0.3);
  EXPECT_DOUBLE_EQ(j["per_tau"][0]["behind_ratio"].get<double>(), 0.2);
  EXPECT_DOUBLE_EQ(j["per_tau"][1]["explained_ratio"].get<double>(), 0.9);
  ASSERT_EQ(j["per_sigma"].size(), 1u);
  EXPECT_DOUBLE_EQ(j["per_sigma"][0]["explained_ratio"].get<double>(), 0.4);
  // Without a sensor model, no per-sigma figure is made from the frame.
  DepthConsistencyAccumulator none;
  none.sigmas = {3.0};
  none.taus_m = {0.01};
  none.add(D, R, SigmaModel{});
  EXPECT_TRUE(none.result()["per_sigma"].empty());
}

TEST(Quality, LayersCountTheSurfacesWithinTheWindowBehindTheFirstHit) {
  const Intrinsics K = test::smallCamera(32, 24);
  const Isometry3d T = test::lookingDownMinusZ(Vec3d::Zero());
  for (double gap : {0.02, 0.1}) {
    RayScene two(RayScene::Layout::kFlat);
    two.addMesh(makePlane(Vec3d(0, 0, -2.0), Vec3d::UnitZ(), 20, 20));
    two.addMesh(makePlane(Vec3d(0, 0, -2.0 - gap), Vec3d::UnitZ(), 20, 20));
    two.commit();
    std::size_t rays = 0;
    // Within 5 cm: both planes when they are 2 cm apart, the first only when 10 cm apart.
    EXPECT_DOUBLE_EQ(two.layers(K, T, 1, 0.05f, 0.001f, &rays), gap < 0.05 ? 2.0 : 1.0) << gap;
    EXPECT_EQ(rays, 32u * 24u);
  }
  RayScene empty(RayScene::Layout::kFlat);
  empty.commit();
  EXPECT_EQ(empty.layers(K, T, 1, 0.05f), 0.0);
}
