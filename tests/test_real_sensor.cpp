// MABDI on real sensors (the sensor's sigma(z), input cleaning, evidence per face, the Kalman vertex
// filter, layers) on small analytic scenes whose right answer is known.
#include <gtest/gtest.h>

#include <cmath>

#include "core/sigma_model.hpp"
#include "mabdi/mabdi_mapper.hpp"
#include "mabdi/steps.hpp"
#include "scene/primitives.hpp"
#include "sensor/depth_sensor.hpp"
#include "sensor/noise.hpp"
#include "test_util.hpp"

using namespace mabdi;

namespace {

Frame renderFrame(const RayScene& scene, const Intrinsics& K, const Isometry3d& T, int index) {
  DepthSensor sensor(scene, K, NoiseParams{}, 1);
  return sensor.capture(index, {index / 30.0, T});
}

double counter(const FrameResult& r, const std::string& name) {
  for (const auto& c : r.counters)
    if (c.first == name) return c.second;
  return -1;
}

// A wall facing the camera at the origin, `z_m` away.
struct Wall {
  RayScene world;
  explicit Wall(double z_m) {
    world.addMesh(makePlane(Vec3d(0, 0, -z_m), Vec3d::UnitZ(), 20, 20));
    world.commit();
  }
};

// The mean of |depth - z| of the map's vertices about the plane at depth z.
double meanOffset(const TriangleMesh& mesh, double z) {
  double s = 0;
  for (const auto& v : mesh.vertices_W) s += std::abs(-v.z() - z);
  return mesh.vertices_W.empty() ? 1e9 : s / static_cast<double>(mesh.vertices_W.size());
}

// A sensor of constant sigma (coefficients), in the metric mode.
MabdiParams sigmaParams(double sigma_m) {
  MabdiParams p;
  p.units = "metric";
  p.sensor.model = "coefficients";
  p.sensor.c0_m = sigma_m;
  p.sensor.c2_per_m = 0;
  p.sensor.pose_sigma_mm = 0;
  p.sensor.pose_sigma_deg = 0;
  return p;
}

}  // namespace

TEST(SigmaModel, KinectNguyenMatchesTheFormulaAt1And2And3Metres) {
  SigmaModel m;
  applySensorNames(m, "kinect_nguyen", "exact", "test");
  for (double z : {1.0, 2.0, 3.0}) EXPECT_NEAR(m.axial(z), 0.0012 + 0.0019 * (z - 0.4) * (z - 0.4), 1e-12) << z;
  EXPECT_NEAR(m.axial(1.0), 0.001884, 1e-6);  // about 1.9 mm at 1 m, 6 mm at 2 m, 14 mm at 3 m
  EXPECT_NEAR(m.axial(2.0), 0.006064, 1e-6);
  EXPECT_NEAR(m.axial(3.0), 0.014044, 1e-6);
  EXPECT_DOUBLE_EQ(m.at(2.0), m.axial(2.0));  // no pose error
  // The angle term from 60 degrees on: 0.0001 / sqrt(z) theta^2 / (pi/2 - theta)^2.
  const double t = 70.0 * SigmaModel::kPi / 180.0;
  EXPECT_DOUBLE_EQ(m.axialAt(2.0, 50.0 * SigmaModel::kPi / 180.0), m.axial(2.0));
  EXPECT_NEAR(m.axialAt(2.0, t), m.axial(2.0) + 0.0001 / std::sqrt(2.0) * t * t / ((SigmaModel::kPi / 2 - t) * (SigmaModel::kPi / 2 - t)), 1e-12);
  // The pose term adds in quadrature: 3 mm and 3 mm at 1 m.
  applySensorNames(m, "", "mocap", "test");
  EXPECT_NEAR(m.pose(1.0), std::sqrt(2.0) * 0.003, 1e-9);
  EXPECT_NEAR(m.at(1.0), std::sqrt(m.axial(1.0) * m.axial(1.0) + 2 * 0.003 * 0.003), 1e-9);
  // Motion adds its time uncertainty: 1 m/s over 11.5 ms is 11.5 mm.
  const SigmaModel moving = withMotion(m, 1.0, 0.0);
  EXPECT_NEAR(moving.pose_t_m, std::sqrt(0.003 * 0.003 + std::pow(0.020 / std::sqrt(3.0), 2)), 1e-9);
  EXPECT_THROW(applySensorNames(m, "kinect2", "", "test"), ConfigError);
  EXPECT_THROW(applySensorNames(m, "", "3,x", "test"), ConfigError);
}

TEST(VertexFilter, AWallMadeOneCentimetreOffMovesToTheMeasurementsAverage) {
  // Frame 0 sees a wall at 2.01 m, the next nine at 2.00 m: all within the supporting band
  // (3 sigma of 5 mm), so the vertices average them: 2.01 / 10 + 2.00 * 9 / 10 = 2.001.
  const Intrinsics K = test::smallCamera(64, 48);
  const Wall off(2.01), wall(2.0);
  MabdiParams p = sigmaParams(0.005);
  p.adapt.method = "kalman";
  p.adapt.stride_px = 1;
  p.adapt.min_move_sigmas = 0;
  MabdiMapper m(p);
  m.integrate(renderFrame(off.world, K, test::lookingDownMinusZ(Vec3d::Zero()), 0));
  EXPECT_NEAR(meanOffset(m.extractMesh(), 2.0), 0.01, 1e-4);
  for (int k = 1; k < 10; ++k) m.integrate(renderFrame(wall.world, K, test::lookingDownMinusZ(Vec3d::Zero()), k));
  const TriangleMesh mesh = m.extractMesh();
  EXPECT_NEAR(meanOffset(mesh, 2.0), 0.001, 3e-4);
  // Nothing over the wall but the odd border pixel whose ray grazes the map's edge: one layer.
  EXPECT_LE(mesh.numFaces(), 2u * 63 * 47 + 20);
  EXPECT_DOUBLE_EQ(m.layersAt(K, test::lookingDownMinusZ(Vec3d::Zero()), 1, 0.05).value(), 1.0);
}

namespace {

// A real-sensor configuration on a sensor of constant sigma: evidence, no cleaning, the grid.
MabdiParams evidenceParams(double sigma_m) {
  MabdiParams p = sigmaParams(sigma_m);
  p.removal.method = "evidence";
  p.evidence.stride_px = 1;
  return p;
}

// Structured-light-like depth: disparity quantised in eighths of a pixel with N(0, 1/6) noise on
// it (the simkinect recipe), z = 35130 / round(35130 / z + N(0, 1/6)) with z in cm.
void quantise(DepthImage& D, std::uint64_t seed, int frame) {
  for (std::size_t i = 0; i < D.size(); ++i) {
    float& z = D.depth_m[i];
    if (!(z > 0)) continue;
    const double g = detail::gaussian(seed, static_cast<std::uint64_t>(frame), i);
    z = static_cast<float>(351.30 / std::round(35130.0 / (100.0 * z) + g / 6.0));
  }
}

}  // namespace

TEST(Evidence, APlaneSeenTenTimesWithQuantisedNoiseAddsNoSecondLayer) {
  // A wall at 1.5 m, the camera shifted by a millimetre or two from frame to frame (a pose it is
  // handed exactly): the quantisation steps (6 mm at 1.5 m) and their noise stay within the band.
  const Intrinsics K = test::smallCamera(96, 72);
  const Wall wall(1.5);
  MabdiParams p;
  p.units = "metric";
  p.sensor.model = "kinect_nguyen";
  p.sensor.pose_sigma_mm = 2;
  p.sensor.pose_sigma_deg = 0.1;
  p.clean.enabled = true;
  p.removal.method = "evidence";
  p.triangulate.method = "sampled";
  p.adapt.method = "kalman";
  p.classify.free_space_sigmas = 10;
  MabdiMapper m(p);
  std::size_t faces0 = 0;
  for (int k = 0; k < 10; ++k) {
    const Isometry3d T = test::lookingDownMinusZ(Vec3d(0.002 * (k % 3), 0.0015 * (k % 2), 0));
    Frame f = renderFrame(wall.world, K, T, k);
    quantise(f.depth, 7, k);
    m.integrate(f);
    if (k == 0) faces0 = m.stats().faces.value();
    EXPECT_NEAR(m.layersAt(K, T, 1, 0.05).value(), 1.0, 1e-9) << "frame " << k;
  }
  // The later frames add at most the border the shifts reveal, never a copy of the wall.
  EXPECT_LE(m.stats().faces.value(), faces0 + faces0 / 4);
  EXPECT_NEAR(meanOffset(m.extractMesh(), 1.5), 0.0, 0.004);
}

TEST(Evidence, AFaceSeenThroughOnceStaysAndSeenThroughInKFramesGoes) {
  const Intrinsics K = test::smallCamera(64, 48);
  const Wall near(1.5), far(2.0);
  const Isometry3d T = test::lookingDownMinusZ(Vec3d::Zero());
  MabdiParams p = evidenceParams(0.002);
  p.evidence.conflict_frames = 3;
  p.evidence.support_cap = 0;  // a support frame clears the conflicts
  MabdiMapper m(p);
  m.integrate(renderFrame(near.world, K, T, 0));
  const std::size_t grid = 2u * 63 * 47;
  ASSERT_EQ(m.stats().faces.value(), grid);
  // Seen through once (the wall behind it, 50 cm farther), then seen again: it stays, and the
  // conflict is forgotten.
  FrameResult r = m.integrate(renderFrame(far.world, K, T, 1));
  EXPECT_EQ(counter(r, "faces_removed"), 0);
  EXPECT_EQ(counter(r, "faces_added"), 0);  // the pixels behind it wait for the evidence
  m.integrate(renderFrame(near.world, K, T, 2));
  for (int k = 3; k < 5; ++k) {
    r = m.integrate(renderFrame(far.world, K, T, k));
    EXPECT_EQ(counter(r, "faces_removed"), 0) << k;
  }
  // The third conflict frame in a row removes it; its pixels see the far wall and mesh it.
  r = m.integrate(renderFrame(far.world, K, T, 5));
  EXPECT_EQ(counter(r, "faces_removed"), static_cast<double>(grid));
  const TriangleMesh mesh = m.extractMesh();
  EXPECT_EQ(mesh.numFaces(), grid);
  EXPECT_NEAR(meanOffset(mesh, 2.0), 0.0, 1e-3);
}

TEST(Evidence, WithASupportCapConflictsMustOutnumberSupports) {
  // A wall seen in 4 frames (4 supports), then seen through: with a cap of 3 it goes at the 4th
  // conflict (4 > min(4, 3) and >= conflict_frames 2); with a cap of 5, at the 5th.
  const Intrinsics K = test::smallCamera(64, 48);
  const Wall near(1.5), far(2.0);
  const Isometry3d T = test::lookingDownMinusZ(Vec3d::Zero());
  for (int cap : {3, 5}) {
    MabdiParams p = evidenceParams(0.002);
    p.evidence.support_cap = cap;
    MabdiMapper m(p);
    for (int k = 0; k < 4; ++k) m.integrate(renderFrame(near.world, K, T, k));
    int removed_at = -1;
    for (int k = 4; k < 12 && removed_at < 0; ++k)
      if (counter(m.integrate(renderFrame(far.world, K, T, k)), "faces_removed") > 0) removed_at = k - 3;  // the conflict count
    EXPECT_EQ(removed_at, cap == 3 ? 4 : 5) << cap;
  }
}

TEST(Evidence, OnlyTheFrontMostFaceOnARayIsCharged) {
  // Two walls in the map, at 1.7 m (seen first) and at 1.5 m (a new object in front of it); then
  // the sensor sees 2.0 m: the 1.5 m wall is charged and goes after two frames, the 1.7 m wall
  // behind it is charged only once it is the front-most, and goes two frames after that. The later
  // frames look through a narrower field of view, so that no ray grazes the maps' edges.
  const Intrinsics K = test::smallCamera(64, 48), K_narrow = test::smallCamera(64, 48, 50.0);
  const Wall a(1.7), b(1.5), c(2.0);
  const Isometry3d T = test::lookingDownMinusZ(Vec3d::Zero());
  MabdiParams p = evidenceParams(0.002);
  p.removal.min_blob_px = 10;
  MabdiMapper m(p);
  m.integrate(renderFrame(a.world, K, T, 0));
  const std::size_t grid = 2u * 63 * 47;
  FrameResult r = m.integrate(renderFrame(b.world, K, T, 1));
  ASSERT_EQ(counter(r, "faces_added"), static_cast<double>(grid));
  ASSERT_EQ(m.stats().faces.value(), 2 * grid);
  // The faces in the narrower view: the same share of each wall.
  r = m.integrate(renderFrame(c.world, K_narrow, T, 2));
  const double in_view = counter(r, "faces_conflicted");
  EXPECT_GT(in_view, 0.5 * grid);
  EXPECT_LT(in_view, static_cast<double>(grid));  // the front wall's faces in view, none of the other
  EXPECT_EQ(counter(r, "faces_removed"), 0);
  r = m.integrate(renderFrame(c.world, K_narrow, T, 3));
  EXPECT_EQ(counter(r, "faces_removed"), in_view);  // the 1.5 m wall's
  EXPECT_EQ(counter(r, "faces_added"), 0);  // its pixels see the 1.7 m wall: not yet charged
  r = m.integrate(renderFrame(c.world, K_narrow, T, 4));
  EXPECT_EQ(counter(r, "faces_conflicted"), in_view);  // the 1.7 m wall, the first time
  EXPECT_EQ(counter(r, "faces_removed"), 0);
  r = m.integrate(renderFrame(c.world, K_narrow, T, 5));
  EXPECT_EQ(counter(r, "faces_removed"), in_view);  // the 1.7 m wall's
  EXPECT_EQ(m.stats().faces.value(), 2 * (grid - static_cast<std::size_t>(in_view)) + counter(r, "faces_added"));
}

TEST(Evidence, ProvisionalFacesWithoutSupportExpireTrustedOnesDoNot) {
  // The measurements 3 cm behind the map (between the supporting band, 3 sigma of 5 mm, and the
  // free-space threshold, 10 sigma) neither support nor conflict: the faces stay in view unsupported.
  const Intrinsics K = test::smallCamera(64, 48);
  const Wall wall(1.5), behind(1.53);
  const Isometry3d T = test::lookingDownMinusZ(Vec3d::Zero());
  MabdiParams p = evidenceParams(0.005);
  p.classify.free_space_sigmas = 10;
  p.evidence.trust_frames = 3;
  p.evidence.expire_frames = 4;
  const std::size_t grid = 2u * 63 * 47;
  {
    MabdiMapper m(p);  // provisional: made at frame 0, then idle
    m.integrate(renderFrame(wall.world, K, T, 0));
    for (int k = 1; k <= 4; ++k) {
      const FrameResult r = m.integrate(renderFrame(behind.world, K, T, k));
      EXPECT_EQ(counter(r, "faces_removed"), k < 4 ? 0.0 : static_cast<double>(grid)) << k;
    }
  }
  {
    MabdiMapper m(p);  // trusted after three supporting frames: it never expires
    for (int k = 0; k < 3; ++k) m.integrate(renderFrame(wall.world, K, T, k));
    for (int k = 3; k < 12; ++k) {
      const FrameResult r = m.integrate(renderFrame(behind.world, K, T, k));
      EXPECT_EQ(counter(r, "faces_removed"), 0) << k;
      EXPECT_EQ(counter(r, "faces_trusted"), static_cast<double>(grid));
    }
  }
}

TEST(CleanInput, ADepthEdgeWithFlyingPixelsLeavesNoFaceInTheFreeSpaceBetween) {
  // A box 50 cm in front of a wall, seen by a Kinect-sized camera; the pixels along its left and
  // right silhouettes are mixed (flying) pixels, halfway between the two surfaces.
  const Intrinsics K = Intrinsics::fromVerticalFov(320, 240, 45.0, 0.5, 4.0);
  RayScene world;
  world.addMesh(makePlane(Vec3d(0, 0, -2.0), Vec3d::UnitZ(), 20, 20));
  world.addMesh(makeBox(Vec3d(0.5, 0.5, 0.2), Vec3d(0, 0, -1.4)));
  world.commit();
  const Isometry3d T = test::lookingDownMinusZ(Vec3d::Zero());
  Frame f = renderFrame(world, K, T, 0);
  const DepthImage clean = f.depth;
  std::size_t flying = 0;
  for (int row = 1; row + 1 < K.height_px; ++row)
    for (int col = 1; col + 1 < K.width_px; ++col) {
      const float z = clean.at(col, row), zr = clean.at(col + 1, row);
      if (z > 0 && zr > 0 && std::abs(z - zr) > 0.2f) {
        f.depth.at(z > zr ? col : col + 1, row) = 0.5f * (z + zr);  // the background pixel next to the edge
        ++flying;
      }
    }
  ASSERT_GT(flying, 100u);
  for (const char* triangulation : {"grid", "sampled"}) {
    MabdiParams p;
    p.units = "metric";
    p.sensor.model = "kinect_nguyen";
    p.clean.enabled = true;
    p.triangulate.method = triangulation;
    MabdiMapper m(p);
    const FrameResult r = m.integrate(f);
    std::size_t between = 0;
    for (const auto& v : m.extractMesh().vertices_W) between += -v.z() > 1.35 && -v.z() < 1.95;
    EXPECT_EQ(between, 0u) << triangulation;
    EXPECT_GE(counter(r, "clean_edge_px"), static_cast<double>(flying)) << triangulation;
    EXPECT_GT(m.stats().faces.value(), 1000u) << triangulation;  // the box and the wall are meshed
  }
}

TEST(Evidence, OnlyTrustedGeometryRemovesAtOnce) {
  // A wall at 2.0 m seen three times is trusted (trust_frames 3); then a panel appears at 1.5 m in
  // front of it, and vanishes: the first frame that sees through the panel onto the trusted wall
  // removes it. A panel over unmapped space (the second mapper) waits for conflict_frames frames.
  const Intrinsics K = test::smallCamera(64, 48);
  const Isometry3d T = test::lookingDownMinusZ(Vec3d::Zero());
  const Wall wall(2.0), panel(1.5), far_wall(2.5);
  MabdiParams p = evidenceParams(0.002);
  p.evidence.trust_frames = 3;
  p.removal.min_blob_px = 10;
  const std::size_t grid = 2u * 63 * 47;
  {
    MabdiMapper m(p);
    for (int k = 0; k < 3; ++k) m.integrate(renderFrame(wall.world, K, T, k));
    m.integrate(renderFrame(panel.world, K, T, 3));
    ASSERT_EQ(m.stats().faces.value(), 2 * grid);
    const FrameResult r = m.integrate(renderFrame(wall.world, K, T, 4));
    // (Some of the image's border rays graze the wall's edge and miss it: a few per cent of slack.)
    EXPECT_GE(counter(r, "faces_removed"), 0.97 * grid);
    EXPECT_EQ(counter(r, "faces_confirmed"), counter(r, "faces_removed"));
    EXPECT_LE(m.stats().faces.value(), grid + 0.03 * grid);
  }
  {
    MabdiMapper m(p);
    m.integrate(renderFrame(panel.world, K, T, 0));
    FrameResult r = m.integrate(renderFrame(far_wall.world, K, T, 1));
    EXPECT_EQ(counter(r, "faces_removed"), 0);  // nothing trusted behind: one frame is not enough
    r = m.integrate(renderFrame(far_wall.world, K, T, 2));
    EXPECT_EQ(counter(r, "faces_removed"), static_cast<double>(grid));
  }
}

TEST(VertexFilter, AVertexKeepsLessThanHalfOfWhatTheQuadricsKeep) {
  // The Kalman filter's state with the vertex's link against the quadrics' (issue: qem's 80 bytes).
  EXPECT_LE(sizeof(VertexLink) + sizeof(VertexFilter), 40u);
  EXPECT_GE(sizeof(VertexLink) + sizeof(VertexState), 80u);
  const Intrinsics K = test::smallCamera(64, 48);
  const Wall wall(2.0);
  MabdiParams kalman = sigmaParams(0.005), qem = sigmaParams(0.005);
  kalman.adapt.method = "kalman";
  qem.adapt.method = "qem";
  MabdiMapper a(kalman), b(qem);
  a.integrate(renderFrame(wall.world, K, test::lookingDownMinusZ(Vec3d::Zero()), 0));
  b.integrate(renderFrame(wall.world, K, test::lookingDownMinusZ(Vec3d::Zero()), 0));
  ASSERT_EQ(a.stats().vertices, b.stats().vertices);
  EXPECT_LT(a.stats().map_bytes, b.stats().map_bytes);
  EXPECT_EQ(b.stats().map_bytes - a.stats().map_bytes,
            a.stats().vertices.value() * (sizeof(VertexState) - sizeof(VertexFilter)));
}
