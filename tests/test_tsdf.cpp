#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cmath>

#include "baselines/leaf_mesh_store.hpp"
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

// A 10 m x 10 m wall facing +z at depth z (committed).
void wallAt(RayScene& world, double z) {
  world.addMesh(makePlane(Vec3d(0, 0, z), Vec3d::UnitZ(), 10, 10));
  world.commit();
}

// A 0.4 m box centred at (box_x, 0, -1.8) before a wall at z = -2.8; returns the box's object id.
std::uint32_t boxBeforeWall(RayScene& world, double box_x) {
  const std::uint32_t box = world.addMesh(makeBox(Vec3d(0.4, 0.4, 0.4), Vec3d(box_x, 0, -1.8)));
  wallAt(world, -2.8);
  return box;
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
  const auto box = boxBeforeWall(world, 0.0);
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
    p.truncation_vox = 4.5;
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
  wallAt(world, -2.0);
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
  p = TsdfParams();
  p.mesh_update = "sometimes";
  expectError(p, "mesh_update");
}

TEST(Tsdf, StatsReportVoxelsMemoryAndLastMesh) {
  const Intrinsics K = test::smallCamera(64, 48);
  RayScene world;
  wallAt(world, -2.0);
  TsdfParams p = params(0.02);
  p.extract_every = 2;
  TsdfMapper m(p);
  m.integrate(render(world, K, test::lookingDownMinusZ(Vec3d::Zero()), 0));
  EXPECT_FALSE(m.stats().faces.has_value());  // no mesh extracted yet
  // A snapshot (the pictures') meshes the grid without becoming the reported last mesh.
  const TriangleMesh snap = m.snapshotMesh();
  EXPECT_GT(snap.numFaces(), 100u);
  EXPECT_FALSE(m.stats().faces.has_value());
  EXPECT_GT(*m.stats().voxels, 0u);
  EXPECT_GT(m.stats().map_bytes, *m.stats().voxels * 8);
  const FrameResult r = m.integrate(render(world, K, test::lookingDownMinusZ(Vec3d::Zero()), 1));
  EXPECT_TRUE(m.stats().faces.has_value());
  EXPECT_EQ(m.snapshotMesh().triangles, m.extractMesh().triangles);  // the last mesh, when current
  EXPECT_TRUE(std::any_of(r.stages_ms.begin(), r.stages_ms.end(), [](const auto& s) { return s.first == "extract"; }));
}

// ---- Fusion by hand: fronto-parallel frames of constant depth, voxels on the optical axis -------
namespace {
// 64 x 48 pixels, fx = fy = 500, principal point on a pixel corner: the axis voxels project into
// pixel (32, 24), whose ray has length exactly 1, so a voxel's signed distance is d - z.
Intrinsics axisCamera() {
  Intrinsics K;
  K.width_px = 64;
  K.height_px = 48;
  K.fx = K.fy = 500.0;
  K.cx = 32.0;
  K.cy = 24.0;
  return K;
}
Frame constantDepth(float d_m, int k) {
  Frame f;
  f.index = k;
  f.K = axisCamera();
  f.T_W_C = test::lookingDownMinusZ(Vec3d::Zero());
  f.depth = DepthImage(f.K.width_px, f.K.height_px, d_m);
  return f;
}
struct Voxel {
  bool on = false;
  float tsdf = 0, w = 0;
};
Voxel at(const TsdfMapper& m, int k) {  // voxel (0, 0, k) sits at depth -0.02 k on the axis
  Voxel v;
  v.on = m.voxel(0, 0, k, &v.tsdf, &v.w);
  return v;
}
}  // namespace

TEST(TsdfFusion, TwoFramesGiveTheWeightedMeanForEachWeighting) {
  // Frame 0 at 2.00 m, frame 1 at 2.02 m. Voxel -100 (z = 2.00) sees 0 then 0.02; voxel -99
  // (z = 1.98) sees 0.02 then 0.04. Weights per frame: constant 1; depth (1 m / d)^4 (d the
  // measured depth); per_ray fx fy vs^2 / z^2 (z the voxel's depth) = 25 and 25.5076.
  struct Case {
    const char* weighting;
    double w0_100, w1_100, w0_99, w1_99;
  };
  const double q0 = std::pow(1.0 / 2.00, 4), q1 = std::pow(1.0 / 2.02, 4);
  const double r100 = 500.0 * 500.0 * 0.0004 / (2.00 * 2.00), r99 = 500.0 * 500.0 * 0.0004 / (1.98 * 1.98);
  for (const Case& c : {Case{"constant", 1, 1, 1, 1}, Case{"depth", q0, q1, q0, q1}, Case{"per_ray", r100, r100, r99, r99}}) {
    TsdfParams p = params(0.02);
    p.weighting = c.weighting;
    TsdfMapper m(p);
    m.integrate(constantDepth(2.00f, 0));
    Voxel a = at(m, -100), b = at(m, -99);
    ASSERT_TRUE(a.on && b.on) << c.weighting;
    EXPECT_NEAR(a.tsdf, 0.0, 1e-6) << c.weighting;
    EXPECT_NEAR(a.w, c.w0_100, 1e-4 * c.w0_100) << c.weighting;
    EXPECT_NEAR(b.tsdf, 0.02, 1e-6) << c.weighting;
    m.integrate(constantDepth(2.02f, 1));
    a = at(m, -100);
    b = at(m, -99);
    EXPECT_NEAR(a.tsdf, (0.00 * c.w0_100 + 0.02 * c.w1_100) / (c.w0_100 + c.w1_100), 2e-6) << c.weighting;
    EXPECT_NEAR(a.w, c.w0_100 + c.w1_100, 1e-4 * (c.w0_100 + c.w1_100)) << c.weighting;
    EXPECT_NEAR(b.tsdf, (0.02 * c.w0_99 + 0.04 * c.w1_99) / (c.w0_99 + c.w1_99), 2e-6) << c.weighting;
    EXPECT_NEAR(b.w, c.w0_99 + c.w1_99, 1e-4 * (c.w0_99 + c.w1_99)) << c.weighting;
  }
}

TEST(TsdfFusion, MaxWeightClampsTheRunningWeightAndSoTheNextUpdate) {
  TsdfParams p = params(0.02);
  p.max_weight = 1.5;
  TsdfMapper m(p);
  m.integrate(constantDepth(2.00f, 0));
  m.integrate(constantDepth(2.02f, 1));
  Voxel a = at(m, -100);
  EXPECT_NEAR(a.tsdf, 0.01, 1e-6);  // the mean of 0 and 0.02 over the unclamped sum 2
  EXPECT_FLOAT_EQ(a.w, 1.5f);
  m.integrate(constantDepth(2.04f, 2));  // 0.04 against a weight of 1.5, not 2
  a = at(m, -100);
  EXPECT_NEAR(a.tsdf, (0.01 * 1.5 + 0.04) / 2.5, 1e-6);
  EXPECT_FLOAT_EQ(a.w, 1.5f);
}

TEST(TsdfFusion, MinWeightMasksTheMeshUntilEnoughFramesAgree) {
  TsdfParams p = params(0.02);
  p.min_weight = 1.5;
  TsdfMapper m(p);
  m.integrate(constantDepth(2.00f, 0));
  EXPECT_EQ(m.extractMesh().numFaces(), 0u);  // every voxel has weight 1 < 1.5
  m.integrate(constantDepth(2.00f, 1));
  const TriangleMesh mesh = m.extractMesh();
  ASSERT_GT(mesh.numFaces(), 100u);
  std::size_t on_plane = 0;  // all but the rim of the observed patch, where the band is cut
  for (const auto& v : mesh.vertices_W) on_plane += std::abs(v.z() + 2.0f) < 1e-4f;
  EXPECT_GT(4 * on_plane, 3 * mesh.numVertices());
}

TEST(TsdfFusion, CarvingUpdatesObservedVoxelsOnlyAndMissesOnlyWithCarveMisses) {
  // Truncation 0.09 m. Frame 0 at 2.00 m allocates the leaf of voxels -96..-89 (its voxel -96, at
  // 1.92 m, lies in the band), but voxel -90, 0.20 m in front of the surface, is beyond the
  // truncation: never observed.
  for (int variant = 0; variant < 4; ++variant) {
    const bool carve = variant >= 1, carve_misses = variant == 3;
    const bool miss_frame = variant >= 2;  // frame 1 has no measurement at all
    TsdfParams p = params(0.02);
    p.truncation_vox = 4.5;
    p.space_carving = carve;
    p.carve_misses = carve_misses;
    TsdfMapper m(p);
    m.integrate(constantDepth(2.00f, 0));
    EXPECT_TRUE(at(m, -96).on);
    EXPECT_FALSE(at(m, -90).on);
    // Frame 1: the surface is gone to 2.5 m (or not measured): the voxel at 2.00 m is free space.
    m.integrate(constantDepth(miss_frame ? kInvalidDepth : 2.5f, 1));
    EXPECT_FALSE(at(m, -90).on) << variant;  // carving clears observed voxels, it creates none
    const Voxel a = at(m, -100);
    ASSERT_TRUE(a.on);
    const bool carved = carve && (!miss_frame || carve_misses);
    if (carved) {
      EXPECT_NEAR(a.tsdf, (0.0 + 0.09) / 2.0, 1e-6) << variant;  // the truncation, as free space
      EXPECT_FLOAT_EQ(a.w, 2.0f) << variant;
    } else {
      EXPECT_NEAR(a.tsdf, 0.0, 1e-6) << variant;
      EXPECT_FLOAT_EQ(a.w, 1.0f) << variant;
    }
  }
}

// ---- Incremental meshing -----------------------------------------------------------------------
namespace {
// Each triangle as its three corners in lexicographic order, the list sorted: two meshes with the
// same triangles give the same list whatever their vertex and face order.
std::vector<std::array<float, 9>> canonicalTriangles(const TriangleMesh& m) {
  std::vector<std::array<float, 9>> out;
  for (const auto& t : m.triangles) {
    std::array<Vec3f, 3> c = {m.vertices_W[t[0]], m.vertices_W[t[1]], m.vertices_W[t[2]]};
    std::sort(c.begin(), c.end(), [](const Vec3f& a, const Vec3f& b) {
      return std::lexicographical_compare(a.data(), a.data() + 3, b.data(), b.data() + 3);
    });
    out.push_back({c[0].x(), c[0].y(), c[0].z(), c[1].x(), c[1].y(), c[1].z(), c[2].x(), c[2].y(), c[2].z()});
  }
  std::sort(out.begin(), out.end());
  return out;
}
void expectSameMesh(const TriangleMesh& a, const TriangleMesh& b, const std::string& where) {
  ASSERT_EQ(a.numFaces(), b.numFaces()) << where;
  ASSERT_EQ(a.numVertices(), b.numVertices()) << where;
  const auto ca = canonicalTriangles(a), cb = canonicalTriangles(b);
  for (std::size_t i = 0; i < ca.size(); ++i)
    for (int j = 0; j < 9; ++j) ASSERT_NEAR(ca[i][j], cb[i][j], 1e-6) << where << ", triangle " << i;
}
double counter(const FrameResult& r, const std::string& name) {
  for (const auto& c : r.counters)
    if (c.first == name) return c.second;
  return -1;
}
}  // namespace

TEST(TsdfIncremental, ARaggedSurfaceMeshesAsVolumeToMeshDoes) {
  // Depths jittered by up to +-2.5 cm at 2 cm voxels: cells with several edge groups and ambiguous
  // faces abound, and the per-leaf mesher must still make volumeToMesh's points and quads.
  const Intrinsics K = test::smallCamera(64, 48);
  RayScene world;
  boxBeforeWall(world, 0.1);
  const auto T = poses(Vec3d(0, 0, -2.3), 1.6, 5);
  TsdfParams p = params(0.02);
  p.extract_every = 1;
  p.mesh_update = "incremental";
  TsdfMapper m(p);
  std::uint64_t state = 12345;
  for (int k = 0; k < 5; ++k) {
    Frame f = render(world, K, T[k], k);
    for (float& d : f.depth.depth_m) {
      state = state * 6364136223846793005ull + 1442695040888963407ull;
      if (d > 0.f) d += 0.05f * (static_cast<float>(state >> 40) / 16777216.0f - 0.5f);
    }
    m.integrate(f);
    const TriangleMesh full = m.meshFromScratch();
    ASSERT_GT(full.numFaces(), 1000u);
    ASSERT_EQ(*m.stats().faces, full.numFaces()) << "frame " << k;
    ASSERT_EQ(*m.stats().vertices, full.numVertices()) << "frame " << k;
  }
  expectSameMesh(m.extractMesh(), m.meshFromScratch(), "ragged");
}

TEST(TsdfIncremental, ExtractingEveryFrameGivesTheFullExtractionsMesh) {
  const Intrinsics K = test::smallCamera(64, 48);
  RayScene world;
  const auto box = boxBeforeWall(world, 0.1);
  const auto T = poses(Vec3d(0, 0, -2.3), 1.6, 6);
  for (const bool carve : {false, true}) {
    world.setEnabled(box, true);
    world.commit();
    TsdfParams p = params(0.04);
    p.extract_every = 1;
    p.mesh_update = "incremental";
    p.space_carving = carve;
    TsdfMapper m(p);
    std::size_t remeshed_last = 0;
    for (int k = 0; k < 10; ++k) {
      if (k == 6) {  // the box vanishes: carving clears it, leaves far from the band change
        world.setEnabled(box, false);
        world.commit();
      }
      const FrameResult r = m.integrate(render(world, K, T[k % 6], k));
      EXPECT_GT(counter(r, "leaves_remeshed"), 0) << k;
      EXPECT_GE(counter(r, "faces_remeshed"), 0) << k;
      remeshed_last = static_cast<std::size_t>(counter(r, "leaves_remeshed"));
      // The counts after each frame are the full extraction's, and so are the triangles.
      const TriangleMesh full = m.meshFromScratch();
      ASSERT_EQ(*m.stats().faces, full.numFaces()) << "carve " << carve << ", frame " << k;
      ASSERT_EQ(*m.stats().vertices, full.numVertices()) << "carve " << carve << ", frame " << k;
      if (k % 3 == 2) expectSameMesh(m.extractMesh(), full, "carve " + std::to_string(carve) + ", frame " + std::to_string(k));
    }
    EXPECT_GT(remeshed_last, 0u);
  }
}

TEST(TsdfIncremental, AFrameThatSeesOnePartReMeshesOnlyThatPart) {
  const Intrinsics K = test::smallCamera(64, 48);
  RayScene world;
  wallAt(world, -2.0);
  TsdfParams p = params(0.02);
  p.extract_every = 1;
  p.mesh_update = "incremental";
  TsdfMapper m(p);
  m.integrate(render(world, K, test::lookingDownMinusZ(Vec3d(-2.5, 0, 0)), 0));
  const std::size_t faces_left = *m.stats().faces;
  const FrameResult r = m.integrate(render(world, K, test::lookingDownMinusZ(Vec3d(2.5, 0, 0)), 1));
  // The second view does not overlap the first: none of the first view's faces is replaced.
  EXPECT_EQ(counter(r, "faces_replaced"), 0);
  EXPECT_GT(counter(r, "faces_remeshed"), 100);
  EXPECT_EQ(*m.stats().faces, faces_left + static_cast<std::size_t>(counter(r, "faces_remeshed")));
  expectSameMesh(m.extractMesh(), m.meshFromScratch(), "two views");
  TsdfParams full = p;
  full.mesh_update = "full";
  TsdfMapper f(full);
  f.integrate(render(world, K, test::lookingDownMinusZ(Vec3d(-2.5, 0, 0)), 0));
  f.integrate(render(world, K, test::lookingDownMinusZ(Vec3d(2.5, 0, 0)), 1));
  EXPECT_EQ(*f.stats().faces, *m.stats().faces);
}

