// Vertex adaptation (the proposal's D_s update with probabilistic quadrics) on analytic scenes.
#include <gtest/gtest.h>

#include <cmath>

#include "mabdi/mabdi_mapper.hpp"
#include "mabdi/steps.hpp"
#include "scene/primitives.hpp"
#include "sensor/depth_sensor.hpp"
#include "sensor/noise.hpp"
#include "test_util.hpp"

using namespace mabdi;

namespace {

Frame renderFrame(const RayScene& scene, const Intrinsics& K, const Isometry3d& T, int index, NoiseModel noise,
                  std::uint64_t seed = 5) {
  NoiseParams np;
  np.model = noise;
  DepthSensor sensor(scene, K, np, seed);
  return sensor.capture(index, {index / 30.0, T});
}

double counter(const FrameResult& r, const std::string& name) {
  for (const auto& c : r.counters)
    if (c.first == name) return c.second;
  return -1;
}

MabdiParams qemParams(const char* triangulation = "grid") {
  MabdiParams p;
  p.adapt.method = "qem";
  p.triangulate.method = triangulation;
  p.adapt.stride_px = 1;
  return p;
}

// A wall at z = -2 facing the camera at the origin.
struct Wall {
  RayScene world;
  Wall() {
    world.addMesh(makePlane(Vec3d(0, 0, -2.0), Vec3d::UnitZ(), 20, 20));
    world.commit();
  }
};

// The standard deviation of the map's vertices about the plane z = -2, over the vertices that
// project at least `margin` pixels inside the image (the normal of D needs a few pixels around).
double spreadAboutTheWall(const TriangleMesh& mesh, const Intrinsics& K, int margin) {
  double s2 = 0;
  std::size_t n = 0;
  for (const auto& v : mesh.vertices_W) {
    const double z = -v.z();
    const double u = K.fx * v.x() / z + K.cx, w = K.fy * -v.y() / z + K.cy;
    if (u < margin || w < margin || u > K.width_px - 1 - margin || w > K.height_px - 1 - margin) continue;
    s2 += (z - 2.0) * (z - 2.0);
    ++n;
  }
  return n ? std::sqrt(s2 / static_cast<double>(n)) : 0.0;
}

}  // namespace

TEST(Quadric, AProbabilisticPlaneQuadricHasTheClosedFormAndItsMinimiser) {
  VertexState s;
  s.x0[0] = 1, s.x0[1] = 2, s.x0[2] = 3;
  // Three orthogonal planes through (1.1, 2, 3.2) pin the point there, whatever sigma_n.
  const Vec3d q(1.1, 2.0, 3.2);
  for (int k = 0; k < 3; ++k) detail::addPlane(s, Vec3d::Unit(k), q, 0.05, 2.0);
  EXPECT_LT((detail::minimiser(s) - q).norm(), 1e-5);
  // A = sum w (n n^T + sigma_n^2 I) = 2 (I + 3 * 0.05 I).
  EXPECT_NEAR(s.A[0], 2.0 * (1 + 3 * 0.05), 1e-5);
  EXPECT_NEAR(s.A[1], 0.0, 1e-6);
  // Parallel planes only: still invertible (sigma_n^2 I), the point moves along the normal only.
  VertexState p;
  p.x0[2] = 1.0;
  for (int k = 0; k < 10; ++k) detail::addPlane(p, Vec3d::UnitZ(), Vec3d(0, 0, 1.004), 0.02, 1.0);
  const Vec3d m = detail::minimiser(p);
  EXPECT_NEAR(m.z(), 1.004, 1e-6);
  EXPECT_NEAR(m.x(), 0.0, 1e-9);
  EXPECT_NEAR(m.y(), 0.0, 1e-9);
}

TEST(Quadric, TheFirstObservationHoldsAVertexUntilMoreArrive) {
  // A vertex seen once stays at x0; one more measurement of equal weight and normal at offset d
  // along the normal moves it to d / 2 (and to within sigma_n^2 of it along the normal only).
  VertexState s;
  s.x0[0] = 0.5, s.x0[1] = -0.2, s.x0[2] = 2.0;
  const Vec3d x0(0.5, -0.2, 2.0), n = Vec3d(0.2, 0.1, -1.0).normalized();
  const double w = 1.0 / (0.008 * 0.008), sn2 = 0.05;
  detail::addPlane(s, n, x0, sn2, w);  // the first observation: anchor x0
  EXPECT_LT((detail::minimiser(s) - x0).norm(), 1e-9);
  const double d = 0.006;
  detail::addPlane(s, n, x0 + d * n, sn2, w);
  const Vec3d m = detail::minimiser(s);
  EXPECT_NEAR(n.dot(m - x0), d / 2, 1e-6);
  EXPECT_LT((m - x0 - n * n.dot(m - x0)).norm(), 1e-8);
}

TEST(VertexUpdate, APlaneSeenNTimesUnderNoiseConvergesLikeSigmaOverRootN) {
  const Intrinsics K = test::smallCamera(64, 48);
  Wall wall;
  const Isometry3d T = test::lookingDownMinusZ(Vec3d::Zero());
  MabdiMapper m(qemParams());
  // z-buffer noise 0.002: sigma_z = 0.002 z^2 (f - n) / (f n) = 0.008 m at 2 m.
  const double sigma = 0.002 * 4.0 * (4.0 - 0.8) / (4.0 * 0.8);
  m.integrate(renderFrame(wall.world, K, T, 0, NoiseModel::kZBuffer));
  const std::size_t faces = *m.stats().faces;
  const double s1 = spreadAboutTheWall(m.extractMesh(), K, 5);
  EXPECT_NEAR(s1, sigma, 0.2 * sigma);  // one sighting: the sensor's noise
  const int N = 16;
  for (int k = 1; k < N; ++k) m.integrate(renderFrame(wall.world, K, T, k, NoiseModel::kZBuffer));
  EXPECT_EQ(*m.stats().faces, faces);  // nothing re-added
  // N sightings of every vertex (its own pixel's ray hits it): sigma / sqrt(N), within 20%.
  const double sN = spreadAboutTheWall(m.extractMesh(), K, 5);
  EXPECT_NEAR(sN, sigma / std::sqrt(static_cast<double>(N)), 0.2 * sigma / std::sqrt(static_cast<double>(N))) << s1;
}

TEST(VertexUpdate, NoNoiseMovesNoVertex) {
  const Intrinsics K = test::smallCamera(64, 48);
  RayScene world;
  world.addMesh(makePlane(Vec3d(0, 0, -2.2), Vec3d(0.25, 0.15, 1.0).normalized(), 20, 20));
  world.commit();
  for (const char* tri : {"grid", "sampled"}) {
    MabdiMapper m(qemParams(tri));
    m.integrate(renderFrame(world, K, test::lookingDownMinusZ(Vec3d::Zero()), 0, NoiseModel::kNone));
    const TriangleMesh before = m.extractMesh();
    const FrameResult r = m.integrate(renderFrame(world, K, test::lookingDownMinusZ(Vec3d(0.03, 0.02, 0)), 1, NoiseModel::kNone));
    EXPECT_GT(counter(r, "qem_measurements"), 500) << tri;
    EXPECT_EQ(counter(r, "vertices_updated"), 0) << tri;
    EXPECT_EQ(counter(r, "patches_recommitted"), 0) << tri;
    const TriangleMesh after = m.extractMesh();
    ASSERT_GE(after.numVertices(), before.numVertices());
    for (std::size_t v = 0; v < before.numVertices(); ++v) EXPECT_EQ(before.vertices_W[v], after.vertices_W[v]) << tri << v;
  }
}

TEST(VertexUpdate, ABoxCornerSeenFromThreeSidesKeepsItsCorner) {
  // A box corner seen without noise from three poses around its diagonal. Measurements on the
  // surface agree with the map wherever its faces lie on the box; only the grid's triangles that
  // span a crease (cutting the corner by up to half a pixel footprint) leave residuals, and each
  // vertex averages those of its faces, so the quadrics round the corner by less than a third of
  // a pixel footprint at its depth (measured: 0.22 here, pixels of 13 mm).
  const Intrinsics K = test::smallCamera(160, 120);
  const Vec3d lo(-0.4, -0.4, -2.8), hi(0.4, 0.4, -2.0), corner(0.4, 0.4, -2.0);
  RayScene world;
  world.addMesh(makeBox(hi - lo, 0.5 * (lo + hi)));
  world.commit();
  MabdiMapper m(qemParams());
  const Vec3d eyes[3] = {Vec3d(1.0, 0.9, -0.9), Vec3d(0.9, 1.05, -1.0), Vec3d(1.05, 1.0, -1.1)};
  double moved = 0;
  for (int k = 0; k < 3; ++k) {
    const FrameResult r = m.integrate(renderFrame(world, K, lookAt(eyes[k], corner, Vec3d::UnitY()), k, NoiseModel::kNone));
    if (k > 0) moved += counter(r, "vertices_updated");
  }
  EXPECT_GT(moved, 0);  // the crease residuals do move some vertices
  const double footprint_m = (eyes[0] - corner).norm() / K.fy;
  const TriangleMesh mesh = m.extractMesh();
  double worst = 0;
  std::size_t near = 0;
  for (const auto& v : mesh.vertices_W) {
    if ((v.cast<double>() - corner).norm() > 0.06) continue;
    ++near;
    worst = std::max(worst, test::distToBoxSurface(v.cast<double>(), lo, hi));
  }
  EXPECT_GT(near, 10u);
  EXPECT_LT(worst, footprint_m / 3) << worst / footprint_m << " footprints";
}

TEST(VertexUpdate, EmbreeAndOpenMeshStayEqual) {
  // After updates under noise, the rays over the map's own copy land where a cast of the OpenMesh
  // positions lands, pixel by pixel, for both triangulations and with merging.
  const Intrinsics K = test::smallCamera(96, 72);
  RayScene world;
  world.addMesh(makeBox(Vec3d(0.6, 0.6, 0.6), Vec3d(0.1, 0, -2.2)));
  world.addMesh(makePlane(Vec3d(0, 0, -3.0), Vec3d::UnitZ(), 20, 20));
  world.commit();
  for (const char* tri : {"grid", "sampled"}) {
    MabdiMapper m(qemParams(tri));
    double moved = 0;
    for (int k = 0; k < 5; ++k) {
      const Isometry3d T = lookAt(Vec3d(0.05 * k, 0.2, 0), Vec3d(0, 0, -2.5), Vec3d::UnitY());
      const FrameResult r = m.integrate(renderFrame(world, K, T, k, NoiseModel::kZBuffer));
      if (k > 0) moved += counter(r, "vertices_updated");
    }
    EXPECT_GT(moved, 100) << tri;
    RayScene truth(RayScene::Layout::kFlat);
    truth.addMesh(m.extractMesh());
    truth.commit();
    const Isometry3d T = lookAt(Vec3d(0.12, 0.25, 0.05), Vec3d(0, 0, -2.5), Vec3d::UnitY());
    RayHits a, b;
    m.mapRays().render(K, T, a, false, false);
    truth.render(K, T, b, false, false);
    std::size_t hits = 0;
    for (std::size_t i = 0; i < a.depth.size(); ++i) {
      EXPECT_NEAR(a.depth.depth_m[i], b.depth.depth_m[i], 1e-5) << tri << " pixel " << i;
      hits += isValidDepth(a.depth.depth_m[i]);
    }
    EXPECT_GT(hits, 5000u) << tri;
  }
}

TEST(VertexUpdate, RemovedFacesTakeTheirVerticesQuadricsAlong) {
  // Adaptive MABDI with qem: the box is mapped and refined, then vanishes. Its faces are removed and
  // their vertices deleted with their states; later frames keep refining the wall alone, and the two
  // copies stay equal.
  const Intrinsics K = test::smallCamera(64, 48);
  const Vec3d lo(-0.3, -0.3, -2.3), hi(0.3, 0.3, -1.7);
  RayScene world;
  const std::uint32_t box = world.addMesh(makeBox(hi - lo, 0.5 * (lo + hi)));
  world.addMesh(makePlane(Vec3d(0, 0, -3.0), Vec3d::UnitZ(), 20, 20));
  world.commit();
  MabdiParams p = qemParams();
  p.removal.method = "immediate";
  p.removal.min_blob_px = 10;
  MabdiMapper m(p);
  const Isometry3d T0 = lookAt(Vec3d(0.1, 0.1, 0), Vec3d(0, 0, -2.5), Vec3d::UnitY());
  const Isometry3d T1 = lookAt(Vec3d(-0.1, 0.05, 0), Vec3d(0, 0, -2.5), Vec3d::UnitY());
  auto onBox = [&](const TriangleMesh& mesh) {
    std::size_t n = 0;
    for (const auto& v : mesh.vertices_W) n += test::distToBoxSurface(v.cast<double>(), lo, hi) < 0.02;
    return n;
  };
  double moved = 0;
  for (int k = 0; k < 2; ++k) moved += counter(m.integrate(renderFrame(world, K, T0, k, NoiseModel::kZBuffer)), "vertices_updated");
  EXPECT_GT(moved, 100);
  ASSERT_GT(onBox(m.extractMesh()), 150u);
  world.setEnabled(box, false);
  world.commit();
  const FrameResult r = m.integrate(renderFrame(world, K, T1, 2, NoiseModel::kZBuffer));
  EXPECT_GT(counter(r, "faces_removed"), 200);
  for (int k = 3; k < 5; ++k) m.integrate(renderFrame(world, K, T1, k, NoiseModel::kZBuffer));
  const TriangleMesh mesh = m.extractMesh();
  EXPECT_EQ(onBox(mesh), 0u);  // deleted, with their quadrics: none came back
  EXPECT_EQ(*m.stats().vertices, mesh.numVertices());
  // From a third pose (rays through the map's own vertices may meet them or not at its border).
  RayScene truth(RayScene::Layout::kFlat);
  truth.addMesh(mesh);
  truth.commit();
  const Isometry3d T2 = lookAt(Vec3d(0.03, 0.12, 0.02), Vec3d(0, 0, -2.5), Vec3d::UnitY());
  RayHits a, b;
  m.mapRays().render(K, T2, a, false, false);
  truth.render(K, T2, b, false, false);
  for (std::size_t i = 0; i < a.depth.size(); ++i) EXPECT_NEAR(a.depth.depth_m[i], b.depth.depth_m[i], 1e-5) << i;
}

TEST(Quadric, FaceSumsEqualThePlanesOneByOne) {
  // updateVertices sums a face's planes before they reach a vertex; the result must be the paper's
  // quadric of each plane anchored at the vertex's foot point (offset - n r), added one by one.
  VertexState one, summed;
  for (VertexState* s : {&one, &summed}) {
    s->x0[0] = 0.3f, s->x0[1] = -0.1f, s->x0[2] = 2.0f;
    s->offset[0] = 0.002f, s->offset[1] = -0.001f, s->offset[2] = 0.003f;
  }
  float A[6] = {0, 0, 0, 0, 0, 0}, rn[3] = {0, 0, 0};
  const Vec3d offset(0.002f, -0.001f, 0.003f);
  for (int i = 0; i < 7; ++i) {
    const Vec3d n = Vec3d(0.1 * i - 0.3, 0.05 * i, -1.0).normalized();
    const double r = 0.004 * (i - 3), w = 100.0 + 30 * i, s2 = 0.2 + 0.1 * i;
    detail::addPlaneAt(one, n, offset - n * r, s2, w);
    addPlaneMatrix(A, n, s2, w);
    for (int m = 0; m < 3; ++m) rn[m] += static_cast<float>(w * (1.0 + s2) * r * n[m]);
  }
  detail::addFootPointSums(summed, A, rn);
  for (int k = 0; k < 6; ++k) EXPECT_NEAR(summed.A[k], one.A[k], 1e-3 * std::abs(one.A[k]) + 1e-4) << k;
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(summed.g[k], one.g[k], 1e-3 * std::abs(one.g[k]) + 1e-4) << k;
  EXPECT_LT((detail::minimiser(summed) - detail::minimiser(one)).norm(), 1e-6);
}
