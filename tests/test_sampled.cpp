// The sampled triangulation (the 2013 proposal), the crack measure and merged borders, on small
// analytic scenes where the right answer is known.
#include <gtest/gtest.h>

#include <cmath>
#include <set>

#include "core/errors.hpp"
#include "mabdi/mabdi_mapper.hpp"
#include "mabdi/steps.hpp"
#include "scene/primitives.hpp"
#include "sensor/depth_sensor.hpp"
#include "sensor/noise.hpp"
#include "test_util.hpp"

using namespace mabdi;

namespace {

Frame renderFrame(const RayScene& scene, const Intrinsics& K, const Isometry3d& T, int index = 0,
                  const NoiseParams& noise = {}) {
  DepthSensor sensor(scene, K, noise, 7);
  return sensor.capture(index, {index / 30.0, T});
}

PixelMask validMask(const DepthImage& D) {
  PixelMask m(D.size(), 0);
  for (std::size_t i = 0; i < D.size(); ++i) m[i] = isValidDepth(D.depth_m[i]);
  return m;
}

// The mesh rendered with the frame's camera.
DepthImage renderMesh(const TriangleMesh& S, const Frame& f) {
  RayScene rs(RayScene::Layout::kFlat);
  rs.addMesh(S);
  rs.commit();
  RayHits h;
  rs.render(f.K, f.T_W_C, h, false, false);
  return h.depth;
}

double zbuf(double z, const Intrinsics& K) { return zbufferFromMetric(z, K.min_depth_m, K.max_depth_m); }

// A slanted wall, the camera at the origin looking down -z.
struct SlantedWall {
  RayScene world;
  SlantedWall() {
    world.addMesh(makePlane(Vec3d(0, 0, -2.2), Vec3d(0.25, 0.15, 1.0).normalized(), 20, 20));
    world.commit();
  }
};

}  // namespace

TEST(Feature, NearZeroInsideAPlaneAndHighOnABoxEdge) {
  const Intrinsics K = test::smallCamera(96, 72);
  // A box seen from above a corner: three faces meet in creases; a plane fills the rest.
  RayScene world;
  world.addMesh(makeBox(Vec3d(0.8, 0.8, 0.8), Vec3d(0, 0, -2.4)));
  world.commit();
  const Isometry3d T = lookAt(Vec3d(0.9, 0.9, -1.0), Vec3d(0, 0, -2.4), Vec3d::UnitY());
  const Frame f = renderFrame(world, K, T);
  SampledParams p;
  const std::vector<float> F = detail::featureImage(f.depth, K, validMask(f.depth), p);
  const double floor1 = detail::featureNoiseFloor(p, p.sensor_sigma);
  // The box's creases: pixels whose 3x3 neighbourhood spans two faces (by their normals).
  RayScene plane_only;
  plane_only.addMesh(makePlane(Vec3d(0, 0, -2.2), Vec3d(0.25, 0.15, 1.0).normalized(), 20, 20));
  plane_only.commit();
  const Frame fp = renderFrame(plane_only, K, test::lookingDownMinusZ(Vec3d::Zero()));
  const std::vector<float> Fp = detail::featureImage(fp.depth, K, validMask(fp.depth), p);
  float plane_max = 0;
  for (int r = 6; r < K.height_px - 6; ++r)
    for (int c = 6; c < K.width_px - 6; ++c) plane_max = std::max(plane_max, Fp[static_cast<std::size_t>(r) * K.width_px + c]);
  // Exact on a plane in z-buffer units (up to float rounding): far below the noise floor.
  EXPECT_LT(plane_max, 0.01 * floor1);
  // On the box, the largest F lies on a crease, thousands of times the plane's largest value.
  std::size_t best = 0;
  for (std::size_t i = 0; i < F.size(); ++i)
    if (F[i] > F[best]) best = i;
  EXPECT_GT(F[best], 1000 * plane_max);
  const Vec3d hit = backProject_W(K, T, static_cast<int>(best % K.width_px), static_cast<int>(best / K.width_px), f.depth.depth_m[best]);
  // Within a few pixels (about 2 cm here) of two faces at once: an edge.
  const Vec3d q = (hit - Vec3d(0, 0, -2.4)).cwiseAbs();
  int on_faces = 0;
  for (int k = 0; k < 3; ++k) on_faces += std::abs(q[k] - 0.4) < 0.04;
  EXPECT_GE(on_faces, 2) << hit.transpose();
}

TEST(Sampled, APlaneNeedsFewTrianglesWithinTheTolerance) {
  const Intrinsics K = test::smallCamera(160, 120);
  SlantedWall wall;
  const Frame f = renderFrame(wall.world, K, test::lookingDownMinusZ(Vec3d::Zero()));
  SampledParams p;
  SampledStats st;
  const TriangleMesh S = triangulateSampled(f.depth, DepthImage(), validMask(f.depth), K, f.T_W_C, p, 0, nullptr, &st);
  const std::size_t grid = 2u * (160 - 1) * (120 - 1);
  // The outline (the image border) and a floor density of inner vertices; nothing to refine.
  EXPECT_LT(S.numFaces(), grid / 20) << S.numFaces();
  EXPECT_EQ(st.uncovered_px, 0u);
  // Every pixel of the rendered triangles lies within the tolerance of the measured depth.
  const DepthImage R = renderMesh(S, f);
  const double tol = p.max_error_sigmas * p.sensor_sigma;
  std::size_t hits = 0;
  for (std::size_t i = 0; i < R.size(); ++i) {
    if (!isValidDepth(R.depth_m[i])) continue;
    ++hits;
    EXPECT_LE(std::abs(zbuf(R.depth_m[i], K) - zbuf(f.depth.depth_m[i], K)), tol) << i;
  }
  EXPECT_GE(hits, static_cast<std::size_t>(158 * 118));
}

TEST(Sampled, RefinementBoundsTheErrorOnACurvedSurface) {
  // A cylinder seen side-on: sampling at the floor density alone leaves errors above the
  // tolerance; greedy insertion brings every covered pixel under it.
  const Intrinsics K = test::smallCamera(128, 96);
  RayScene world;
  world.addMesh(makeCylinder(0.5, 3.0, 256, Vec3d(0, 0, -2.2)));
  world.addMesh(makePlane(Vec3d(0, 0, -3.2), Vec3d::UnitZ(), 20, 20));
  world.commit();
  const Frame f = renderFrame(world, K, test::lookingDownMinusZ(Vec3d::Zero()));
  SampledParams p;
  p.sample_gain = 0;         // the floor density only
  p.smooth_vertices = false;  // the bound is on D itself (with smoothing: on the smoothed depths)
  auto worst = [&](const TriangleMesh& S) {
    const DepthImage R = renderMesh(S, f);
    double w = 0;
    for (std::size_t i = 0; i < R.size(); ++i)
      if (isValidDepth(R.depth_m[i])) w = std::max(w, std::abs(zbuf(R.depth_m[i], K) - zbuf(f.depth.depth_m[i], K)));
    return w;
  };
  const double tol = p.max_error_sigmas * p.sensor_sigma;
  SampledParams none = p;
  none.max_error_sigmas = 0;
  EXPECT_GT(worst(triangulateSampled(f.depth, DepthImage(), validMask(f.depth), K, f.T_W_C, none, 0)), tol);
  SampledStats st;
  const TriangleMesh S = triangulateSampled(f.depth, DepthImage(), validMask(f.depth), K, f.T_W_C, p, 0, nullptr, &st);
  EXPECT_GT(st.inserted_vertices, 0u);
  // The rendered triangles' rays meet pixel centres exactly where the scan measured them; allow
  // float rounding.
  EXPECT_LE(worst(S), tol * 1.01);
}

TEST(Sampled, NoTriangleSpansADepthStep) {
  const Intrinsics K = test::smallCamera(96, 72);
  // A box standing 0.6 m in front of a wall: its silhouette is a depth step.
  RayScene world;
  world.addMesh(makeBox(Vec3d(0.8, 0.8, 0.4), Vec3d(0.1, 0, -2.0)));
  world.addMesh(makePlane(Vec3d(0, 0, -2.8), Vec3d::UnitZ(), 20, 20));
  world.commit();
  const Frame f = renderFrame(world, K, test::lookingDownMinusZ(Vec3d::Zero()));
  SampledStats st;
  const TriangleMesh S = triangulateSampled(f.depth, DepthImage(), validMask(f.depth), K, f.T_W_C, SampledParams{}, 0, nullptr, &st);
  ASSERT_GT(S.numFaces(), 0u);
  std::size_t on_box = 0, on_wall = 0;
  for (const auto& t : S.triangles) {
    int box = 0;
    for (auto v : t) box += S.vertices_W[v].z() > -2.4f;  // box front at z = -1.8, the wall at -2.8
    EXPECT_TRUE(box == 0 || box == 3);
    (box ? on_box : on_wall) += 1;
  }
  EXPECT_GT(on_box, 0u);
  EXPECT_GT(on_wall, 0u);
  EXPECT_EQ(st.uncovered_px, 0u);
}

TEST(Sampled, TheSameSeedGivesTheSameTriangles) {
  const Intrinsics K = test::smallCamera(96, 72);
  NoiseParams noise;
  noise.model = NoiseModel::kZBuffer;
  SlantedWall wall;
  const Frame f = renderFrame(wall.world, K, test::lookingDownMinusZ(Vec3d::Zero()), 3, noise);
  SampledParams p;
  p.sample_floor = 0.05;
  auto run = [&](std::uint64_t seed) {
    SampledParams q = p;
    q.seed = seed;
    return triangulateSampled(f.depth, DepthImage(), validMask(f.depth), K, f.T_W_C, q, 3);
  };
  const TriangleMesh a = run(11), b = run(11), c = run(12);
  ASSERT_EQ(a.numFaces(), b.numFaces());
  ASSERT_EQ(a.numVertices(), b.numVertices());
  for (std::size_t i = 0; i < a.numFaces(); ++i) EXPECT_EQ(a.triangles[i], b.triangles[i]);
  for (std::size_t i = 0; i < a.numVertices(); ++i) EXPECT_EQ(a.vertices_W[i], b.vertices_W[i]);
  // Another seed draws other inner vertices.
  std::set<std::tuple<float, float, float>> va, vc;
  for (const auto& v : a.vertices_W) va.insert({v.x(), v.y(), v.z()});
  for (const auto& v : c.vertices_W) vc.insert({v.x(), v.y(), v.z()});
  EXPECT_NE(va, vc);
}

namespace {

// Two frames of one wall: the first sees only the left 60% of the image (the rest has no
// measurement), the second, from a pose 5 cm to the right, sees all of it. Returns the crack pixels
// of the map seen from a third pose, for a triangulation.
std::size_t cracksAfterTwoRegions(const std::string& triangulation, std::size_t* faces = nullptr) {
  const Intrinsics K = test::smallCamera(160, 120);
  SlantedWall wall;
  MabdiParams mp;
  mp.triangulate.method = triangulation;
  MabdiMapper mapper(mp);
  Frame f0 = renderFrame(wall.world, K, test::lookingDownMinusZ(Vec3d(0, 0, 0)), 0);
  for (int r = 0; r < K.height_px; ++r)
    for (int c = 96; c < K.width_px; ++c) f0.depth.at(c, r) = kInvalidDepth;
  mapper.integrate(f0);
  mapper.integrate(renderFrame(wall.world, K, test::lookingDownMinusZ(Vec3d(0.05, 0.01, 0)), 1));
  if (faces) *faces = mapper.stats().faces.value_or(0);
  const Frame f2 = renderFrame(wall.world, K, test::lookingDownMinusZ(Vec3d(0.02, -0.03, 0.05)), 2);
  RayHits E;
  const ClassifyParams cp = mp.classifyParams();
  expectedDepth(mapper.mapRays(), f2, E, false, &cp);
  return countCrackPixels(f2.depth, E.depth, K, mp.crackParams());
}

}  // namespace

TEST(Sampled, TwoRegionsAddedInSuccessiveFramesLeaveNoCrack) {
  std::size_t grid_faces = 0, sampled_faces = 0;
  // The grid leaves the reference's one-pixel gap between the two frames' surfaces: the measure
  // sees it (so this test can fail).
  EXPECT_GT(cracksAfterTwoRegions("grid", &grid_faces), 50u);
  EXPECT_EQ(cracksAfterTwoRegions("sampled", &sampled_faces), 0u);
  EXPECT_LT(sampled_faces * 10, grid_faces);
}

TEST(Cracks, AGapBetweenTwoExplainedPixelsOnOneSurfaceIsACrackAStepIsNot) {
  const Intrinsics K = test::smallCamera(20, 10);
  DepthImage D(20, 10, 2.0f), E(20, 10, 2.0f);
  // A 2-pixel vertical gap in the map (columns 8, 9): rays pass through to nothing.
  for (int r = 0; r < 10; ++r) E.at(8, r) = E.at(9, r) = kInvalidDepth;
  EXPECT_EQ(countCrackPixels(D, E, K, CrackParams{}), 20u);
  // A gap of 4 pixels is wider than a crack (reach 2 sees at most 3).
  for (int r = 0; r < 10; ++r) E.at(7, r) = E.at(10, r) = kInvalidDepth;
  EXPECT_EQ(countCrackPixels(D, E, K, CrackParams{}), 0u);
  // A depth step in D next to the map's border is an edge, not a crack.
  DepthImage D2(20, 10, 2.0f), E2(20, 10, 2.0f);
  for (int r = 0; r < 10; ++r) {
    for (int c = 10; c < 20; ++c) D2.at(c, r) = 3.0f, E2.at(c, r) = 3.0f;
    E2.at(9, r) = kInvalidDepth;  // the near surface's last column is missing from the map
  }
  EXPECT_EQ(countCrackPixels(D2, E2, K, CrackParams{}), 0u);
  // An expectation in front of D (an occluder) is no crack either.
  DepthImage E3 = E;
  for (int r = 0; r < 10; ++r) E3.at(7, r) = E3.at(8, r) = E3.at(9, r) = E3.at(10, r) = 2.0f;
  for (int r = 0; r < 10; ++r) E3.at(8, r) = 1.5f;
  EXPECT_EQ(countCrackPixels(D, E3, K, CrackParams{}), 0u);
}

TEST(Sampled, ASecondIdenticalFrameAddsNothingInEveryMode) {
  const Intrinsics K = test::smallCamera(96, 72);
  RayScene world;
  world.addMesh(makeBox(Vec3d(0.6, 0.6, 0.6), Vec3d(0.1, 0, -2.0)));
  world.addMesh(makePlane(Vec3d(0, 0, -3.0), Vec3d::UnitZ(), 20, 20));
  world.commit();
  const Frame f = renderFrame(world, K, lookAt(Vec3d(0.3, 0.4, 0), Vec3d(0, 0, -2.5), Vec3d::UnitY()));
  for (const char* mode : {"zbuffer", "metric", "immediate removal"}) {
    MabdiParams p;
    if (std::string(mode) == "immediate removal") p.removal.method = "immediate";
    else p.units = mode;
    p.triangulate.method = "sampled";
    MabdiMapper m(p);
    m.integrate(f);
    const std::size_t faces1 = *m.stats().faces;
    EXPECT_GT(faces1, 20u) << mode;
    EXPECT_LT(faces1, 2u * 95 * 71 / 10) << mode;  // a tenth of the grid's
    m.integrate(f);
    // The same rays meet the map's own vertices: inside, the watertight test hits them; on its
    // outline the edge rule may let a ray pass, but such pixels lie on a depth edge next to the
    // map (the silhouette rule) or form regions below min_region_px. Nothing is meshed again.
    EXPECT_EQ(*m.stats().faces, faces1) << mode;
  }
}

TEST(Sampled, UnknownTriangulationAndImpossibleParametersAreErrors) {
  auto message = [](const MabdiParams& p) {
    try {
      MabdiMapper m(p);
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  MabdiParams p;
  p.triangulate.method = "delaunay";
  EXPECT_NE(message(p).find("one of: grid, sampled"), std::string::npos) << message(p);
  p = MabdiParams{};
  p.triangulate.sample_floor = 1.5;
  EXPECT_NE(message(p).find("sample_floor"), std::string::npos);
  p = MabdiParams{};
  p.triangulate.feature_large_px = 0;
  EXPECT_NE(message(p).find("feature_large_px"), std::string::npos);
  p = MabdiParams{};
  p.map.merge_ratio = -2;
  EXPECT_NE(message(p).find("merge_ratio"), std::string::npos);
  p = MabdiParams{};
  p.triangulate.method = "sampled";
  p.triangulate.sample_floor = p.triangulate.sample_gain = p.triangulate.max_error_sigmas = 0;
  EXPECT_NE(message(p).find("outlines only"), std::string::npos) << message(p);
}

TEST(MeshMap, MorePatchesThanMaxPatchesAreMergedWhateverTheRatio) {
  const Intrinsics K = test::smallCamera(96, 72);
  SlantedWall wall;
  MeshMapParams mp;
  mp.patch_px = 16;  // 6 x 5 image patches per frame
  mp.max_patches = 40;
  MeshMap capped(mp);
  mp.max_patches = 0;
  MeshMap free(mp);
  std::size_t most = 0;
  for (int k = 0; k < 4; ++k) {
    const Frame f = renderFrame(wall.world, K, test::lookingDownMinusZ(Vec3d(0.04 * k, 0, 0)), k);
    const PixelMask all(f.depth.size(), 1);
    std::vector<std::uint32_t> tri_pixel;
    const TriangleMesh S = triangulateGrid(f.depth, all, K, f.T_W_C, &tri_pixel);
    for (MeshMap* m : {&capped, &free}) {
      m->add(S, tri_pixel, K.width_px);
      m->mergeIfDue(true);
    }
    most = std::max(most, capped.rays().numLiveObjects());
  }
  EXPECT_GT(free.rays().numLiveObjects(), 40u);  // without the bound: every patch of every frame
  EXPECT_LE(most, 40u);
  EXPECT_GE(capped.numMerges(), 1u);
  EXPECT_EQ(free.numMerges(), 0u);
  EXPECT_EQ(capped.rays().numTriangles(), free.rays().numTriangles());
  EXPECT_EQ(capped.numFaces(), free.numFaces());
}

TEST(MeshMap, MergingKeepsEveryHitAndRemovalsStillWork) {
  const Intrinsics K = test::smallCamera(96, 72);
  SlantedWall wall;
  std::vector<Frame> frames;
  for (int k = 0; k < 3; ++k) frames.push_back(renderFrame(wall.world, K, test::lookingDownMinusZ(Vec3d(0.04 * k, 0, 0)), k));
  MeshMapParams mp;
  mp.removable = true;
  MeshMap patches(mp);
  mp.merge_ratio = 0.25;
  MeshMap merged(mp);
  for (const Frame& f : frames) {
    const PixelMask all(f.depth.size(), 1);
    std::vector<std::uint32_t> tri_pixel;
    const TriangleMesh S = triangulateGrid(f.depth, all, K, f.T_W_C, &tri_pixel);
    patches.add(S, tri_pixel, K.width_px);
    merged.add(S, tri_pixel, K.width_px);
    merged.mergeIfDue(true);
  }
  EXPECT_EQ(merged.numMerges(), 3u);  // each surface grew the map by more than a quarter
  EXPECT_EQ(merged.rays().numLiveObjects(), 1u);
  EXPECT_GT(patches.rays().numLiveObjects(), 3u);
  EXPECT_EQ(merged.rays().numTriangles(), patches.rays().numTriangles());
  RayHits a, b;
  const Frame probe = renderFrame(wall.world, K, test::lookingDownMinusZ(Vec3d(0.02, 0.01, 0)), 9);
  patches.rays().render(K, probe.T_W_C, a, false, false);
  merged.rays().render(K, probe.T_W_C, b, false, false);
  for (std::size_t i = 0; i < a.depth.size(); ++i) EXPECT_NEAR(a.depth.depth_m[i], b.depth.depth_m[i], 1e-5) << i;
  // A removal over the merged object deletes the faces its rays hit, and hides them.
  AdaptiveClassification ac;
  ac.set.assign(probe.depth.size(), PixelSet::kSupporting);
  ac.novel_zbuf.assign(probe.depth.size(), 1.0f);
  for (int r = 30; r < 40; ++r)
    for (int c = 40; c < 50; ++c) ac.set[static_cast<std::size_t>(r) * K.width_px + c] = PixelSet::kRemoved;
  ac.removed = 100;
  Frame far = probe;  // the wall measured 0.5 m farther there: the map's wall is in front (D_r)
  for (auto& z : far.depth.depth_m) z += 0.5f;
  RayHits E = b;
  const std::size_t before = merged.numFaces();
  const std::size_t removed = merged.removeHitFaces(far, ac, E, PixelMask(), false, RemovalParams{}, 0);
  EXPECT_GT(removed, 0u);
  EXPECT_EQ(merged.numFaces(), before - removed);
}

TEST(BandEnd, ClosedFormEqualsTheZBufferFormula) {
  const double n = 0.8, f = 4.0, t = 0.01;
  const detail::BandEnd band(n, f, t);
  for (double z = 0.8; z < 4.0; z += 0.013) {
    const double d = zbufferFromMetric(z, n, f) + t;
    const float got = band(static_cast<float>(z));
    if (d >= 1.0) {
      EXPECT_TRUE(std::isinf(got)) << z;
      continue;
    }
    const double exact = metricFromZbuffer(d, n, f);
    // Never short of the band's edge, and past it by the slack only.
    EXPECT_GE(got, exact) << z;
    EXPECT_LE(got, exact * 1.0002 + 2e-4) << z;
  }
}

TEST(Blobs, EightConnectedComponentsJoinDiagonalNeighbours) {
  const int W = 6, H = 4;
  PixelMask m(W * H, 0);
  m[0] = m[W + 1] = m[2 * W + 2] = 1;  // a diagonal line
  m[5] = 1;                           // apart
  EXPECT_EQ(detail::runComponents(m, W, H).size_px.size(), 4u);
  const detail::RunComponents rc = detail::runComponents(m, W, H, true);
  ASSERT_EQ(rc.size_px.size(), 2u);
  EXPECT_EQ(rc.size_px[0] + rc.size_px[1], 4u);
}

// A noise-free source under a sensor model ("auto" on a noise-free simulation: no axial noise, the
// floor only): neighbouring pixels on a slanted surface differ by far more than k sigmas of float
// rounding, so the discontinuity bound is the step of a surface seen at 85 degrees.
TEST(DepthUnits, ANoiseFreeSourceBoundsJumpsByTheGrazingSlopeNotByItsFloor) {
  const Intrinsics K = test::smallCamera(160, 120, 30.0);
  ModeThresholds t;
  t.zbuffer_units = false, t.scale_by_z2 = false;
  t.sigma.kind = SigmaModel::Kind::kCoefficients;
  t.sigma.c0_m = t.sigma.c2_per_m = 0;
  const DepthUnits u(t, K);
  EXPECT_NEAR(u.thrJump(5, 2.0f), 2.0 * std::tan(85.0 * SigmaModel::kPi / 180.0) / K.fx, 1e-6);
  EXPECT_NEAR(u.thrAxial(5, 2.0f), 5 * 0.0005, 1e-7);  // the tolerance stays at the floor
  ModeThresholds n = t;
  n.sigma.kind = SigmaModel::Kind::kNguyen;
  n.sigma.c0_m = 0.0012, n.sigma.c2_per_m = 0.0019;
  const DepthUnits un(n, K);
  EXPECT_EQ(un.thrJump(5, 2.0f), un.thrAxial(5, 2.0f));  // with noise: its k sigmas, as before
}

TEST(Sampled, ANoiseFreeSlantedWallUnderAFloorOnlyModelIsCoveredAndAStepStillSplits) {
  const Intrinsics K = test::smallCamera(160, 120, 30.0);
  RayScene world;  // a wall turned 55 degrees from the view, a box 0.7 m in front of it
  world.addMesh(makePlane(Vec3d(0, 0, -2.6), Vec3d(std::sin(0.96), 0, std::cos(0.96)), 20, 20));
  world.addMesh(makeBox(Vec3d(0.2, 0.2, 0.2), Vec3d(0.05, 0, -1.9)));
  world.commit();
  const Frame f = renderFrame(world, K, test::lookingDownMinusZ(Vec3d::Zero()));
  SampledParams p;
  p.zbuffer_units = false, p.scale_by_z2 = false;
  p.explained = p.discontinuity = 5, p.sensor_sigma = 1;
  p.sigma.kind = SigmaModel::Kind::kCoefficients;
  p.sigma.c0_m = p.sigma.c2_per_m = 0;
  SampledStats st;
  const TriangleMesh S = triangulateSampled(f.depth, DepthImage(), validMask(f.depth), K, f.T_W_C, p, 0, nullptr, &st);
  EXPECT_EQ(st.uncovered_px, 0u);
  std::size_t on_box = 0;
  for (const auto& tri : S.triangles) {
    int box = 0;
    for (auto v : tri) box += S.vertices_W[v].z() > -2.05f && std::abs(S.vertices_W[v].x() - 0.05f) < 0.11f;
    EXPECT_TRUE(box == 0 || box == 3);
    on_box += box == 3;
  }
  EXPECT_GT(on_box, 0u);
}
