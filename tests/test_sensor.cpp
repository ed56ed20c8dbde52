#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <cmath>

#include "core/errors.hpp"
#include "scene/primitives.hpp"
#include "sensor/depth_sensor.hpp"
#include "sensor/noise.hpp"
#include "sensor/ray_scene.hpp"
#include "sensor/trajectory.hpp"
#include "test_util.hpp"

using namespace mabdi;

namespace {

// Closed-form depth of pixel (col,row) against the plane n.p = c, or 0 on a miss.
double planeDepth(const Intrinsics& K, const Isometry3d& T_W_C, int col, int row, const Vec3d& n, double c) {
  const Vec3d d = T_W_C.linear() * K.ray_C(col, row);
  const Vec3d o = T_W_C.translation();
  const double den = n.dot(d);
  if (std::abs(den) < 1e-12) return 0;
  const double t = (c - n.dot(o)) / den;
  return t > 0 ? t : 0;  // the ray parameter is the depth along the optical axis
}

// Closed-form slab intersection with an axis-aligned box: the entry ray parameter, or 0.
double boxDepth(const Intrinsics& K, const Isometry3d& T_W_C, int col, int row, const Vec3d& lo, const Vec3d& hi) {
  const Vec3d d = T_W_C.linear() * K.ray_C(col, row);
  const Vec3d o = T_W_C.translation();
  double t0 = 0, t1 = 1e30;
  for (int a = 0; a < 3; ++a) {
    if (std::abs(d[a]) < 1e-15) {
      if (o[a] < lo[a] || o[a] > hi[a]) return 0;
      continue;
    }
    double ta = (lo[a] - o[a]) / d[a], tb = (hi[a] - o[a]) / d[a];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
  }
  return t0 <= t1 ? t0 : 0;
}

}  // namespace

TEST(RayScene, TiltedPlaneMatchesClosedFormAtEveryPixel) {
  const Intrinsics K = test::smallCamera(64, 48);
  RayScene scene;
  const Vec3d n = Vec3d(0.2, 0.1, 1.0).normalized();
  const Vec3d c0(0, 0, -2.0);
  scene.addMesh(makePlane(c0, n, 20, 20));
  scene.commit();
  const Isometry3d T = test::lookingDownMinusZ(Vec3d(0, 0, 0));
  RayHits hits;
  scene.render(K, T, hits, true, true);
  int checked = 0;
  for (int r = 0; r < K.height_px; ++r)
    for (int c = 0; c < K.width_px; ++c) {
      const double z = planeDepth(K, T, c, r, n, n.dot(c0));
      ASSERT_GT(z, 0.8);
      EXPECT_NEAR(hits.depth.at(c, r), z, 1e-4) << c << "," << r;
      EXPECT_EQ(hits.object_id[r * K.width_px + c], 0u);
      ++checked;
    }
  EXPECT_EQ(checked, 64 * 48);
}

TEST(RayScene, BoxMatchesClosedFormAndMissesAreInvalid) {
  const Intrinsics K = test::smallCamera(64, 48);
  RayScene scene;
  const Vec3d lo(-0.3, -0.2, -2.5), hi(0.4, 0.3, -2.0);
  scene.addMesh(makeBox(hi - lo, 0.5 * (lo + hi)));
  scene.commit();
  const Isometry3d T = lookAt(Vec3d(0.5, 0.6, 0.0), Vec3d(0, 0, -2.2), Vec3d::UnitY());
  RayHits hits;
  scene.render(K, T, hits, false, true);
  int hit = 0, miss = 0;
  for (int r = 0; r < K.height_px; ++r)
    for (int c = 0; c < K.width_px; ++c) {
      const double z = boxDepth(K, T, c, r, lo, hi);
      if (z > 0) {
        EXPECT_NEAR(hits.depth.at(c, r), z, 1e-4);
        ++hit;
      } else {
        EXPECT_EQ(hits.depth.at(c, r), kInvalidDepth);
        ++miss;
      }
    }
  EXPECT_GT(hit, 100);
  EXPECT_GT(miss, 100);
}

TEST(RayScene, OutOfRangeIsInvalidAndDisabledObjectsVanish) {
  const Intrinsics K = test::smallCamera();
  RayScene scene;
  const auto far_plane = scene.addMesh(makePlane(Vec3d(0, 0, -5.0), Vec3d::UnitZ(), 50, 50));
  const auto near_plane = scene.addMesh(makePlane(Vec3d(0, 0, -0.5), Vec3d::UnitZ(), 50, 50));
  scene.commit();
  RayHits hits;
  const Isometry3d T = test::lookingDownMinusZ(Vec3d::Zero());
  scene.render(K, T, hits, false, true);
  EXPECT_EQ(hits.depth.countValid(), 0u);  // 0.5 m is closer than the 0.8 m minimum
  scene.setEnabled(near_plane, false);
  scene.commit();
  scene.render(K, T, hits, false, true);
  EXPECT_EQ(hits.depth.countValid(), 0u);  // 5 m is beyond the 4 m maximum
  scene.render(K, T, hits, false, false);
  EXPECT_EQ(hits.depth.countValid(), K.numPixels());
  EXPECT_NEAR(hits.depth.at(10, 10), 5.0, 1e-4);
  (void)far_plane;
}

TEST(RayScene, InstancedLayoutReportsObjectAndPrimitive) {
  const Intrinsics K = test::smallCamera();
  RayScene scene(RayScene::Layout::kInstanced);
  scene.addMesh(makePlane(Vec3d(-1, 0, -2.0), Vec3d::UnitZ(), 2, 4));
  scene.addMesh(makePlane(Vec3d(1, 0, -3.0), Vec3d::UnitZ(), 2, 4));
  scene.commit();
  RayHits hits;
  scene.render(K, test::lookingDownMinusZ(Vec3d::Zero()), hits, true, true);
  EXPECT_EQ(hits.object_id[24 * 64 + 5], 0u);
  EXPECT_NEAR(hits.depth.at(5, 24), 2.0, 1e-4);
  EXPECT_EQ(hits.object_id[24 * 64 + 50], 1u);
  EXPECT_NEAR(hits.depth.at(50, 24), 3.0, 1e-4);
  EXPECT_LT(hits.prim_id[24 * 64 + 50], 2u);
  const ClosestPoint cp = scene.closestPoint(Vec3f(1.2f, 0.1f, -2.5f), 2.0f);
  ASSERT_TRUE(cp.found);
  EXPECT_NEAR(cp.distance_m, 0.5, 1e-5);
  EXPECT_EQ(cp.object_id, 1u);
}

TEST(RayScene, ASharedMeshAndTheFastBuildAnswerAsTheCopyDoes) {
  // A 1 m box at the origin: closest points are known in closed form, and a ray down the axis hits
  // its top at z = 0.5. The shared mesh (no copy) and the low-quality flat scene (Embree's Morton
  // builder) give the same answers as the copied mesh in a medium-quality scene.
  TriangleMesh box = makeBox(Vec3d(1, 1, 1), Vec3d::Zero());
  box.vertices_W.reserve(box.vertices_W.size() + 2);
  RayScene copied(RayScene::Layout::kFlat, RayScene::BuildQuality::kMedium);
  copied.addMesh(box);
  copied.commit();
  RayScene shared(RayScene::Layout::kFlat, RayScene::BuildQuality::kLow);
  const std::uint32_t id = shared.addMeshShared(box);
  shared.commit();
  const Vec3f probes[3] = {Vec3f(0.f, 0.f, 0.9f), Vec3f(0.7f, 0.1f, -0.2f), Vec3f(0.8f, 0.8f, 0.8f)};
  const double expected[3] = {0.4, 0.2, std::sqrt(3.0) * 0.3};
  for (int i = 0; i < 3; ++i) {
    const ClosestPoint a = copied.closestPoint(probes[i], 5.f), b = shared.closestPoint(probes[i], 5.f);
    ASSERT_TRUE(a.found && b.found);
    EXPECT_NEAR(a.distance_m, expected[i], 1e-6);
    EXPECT_EQ(a.distance_m, b.distance_m);
  }
  const Intrinsics K = test::smallCamera();
  RayHits ha, hb;
  copied.render(K, test::lookingDownMinusZ(Vec3d(0, 0, 2)), ha, false, false);
  shared.render(K, test::lookingDownMinusZ(Vec3d(0, 0, 2)), hb, false, false);
  EXPECT_NEAR(hb.depth.at(K.width_px / 2, K.height_px / 2), 1.5, 1e-5);
  EXPECT_EQ(ha.depth.depth_m, hb.depth.depth_m);
  // Embree reads the caller's array: moving its vertices through the scene is refused.
  EXPECT_THROW(shared.updateVertices(id, {0}, {Vec3f::Zero()}), Error);
}

TEST(RayScene, HiddenTrianglesAreSeenThroughWithoutARebuild) {
  const Intrinsics K = test::smallCamera();
  RayScene scene(RayScene::Layout::kInstanced, RayScene::BuildQuality::kMedium, /*hideable=*/true);
  const TriangleMesh front = makePlane(Vec3d(0, 0, -2.0), Vec3d::UnitZ(), 8, 8);  // two triangles
  ASSERT_EQ(front.numFaces(), 2u);
  scene.addMesh(front);
  scene.addMesh(makePlane(Vec3d(0, 0, -3.0), Vec3d::UnitZ(), 20, 20));
  scene.commit();
  const Isometry3d T = test::lookingDownMinusZ(Vec3d::Zero());
  RayHits before;
  scene.render(K, T, before, true, true);
  std::size_t on_front = 0, on_prim0 = 0;
  for (std::size_t i = 0; i < before.object_id.size(); ++i) {
    on_front += before.object_id[i] == 0;
    on_prim0 += before.object_id[i] == 0 && before.prim_id[i] == 0;
  }
  ASSERT_EQ(on_front, K.numPixels());  // the front plane covers the image
  ASSERT_GT(on_prim0, 0u);
  scene.hideTriangles(0, {0});
  EXPECT_EQ(scene.numHidden(0), 1u);
  RayHits after;
  EXPECT_THROW(scene.render(K, T, after, true, true), Error);  // the first hiding sets the filter
  scene.commit();
  scene.render(K, T, after, true, true);
  for (std::size_t i = 0; i < after.object_id.size(); ++i) {
    if (before.prim_id[i] == 0) {
      EXPECT_EQ(after.object_id[i], 1u) << "pixel " << i << " should see the back plane";
      EXPECT_NEAR(after.depth.depth_m[i], 3.0, 1e-4);
    } else {
      EXPECT_EQ(after.object_id[i], 0u);
      EXPECT_NEAR(after.depth.depth_m[i], 2.0, 1e-4);
    }
  }
  // Later hidings take effect at once.
  scene.hideTriangles(0, {1});
  RayHits both;
  scene.render(K, T, both, true, true);
  for (std::size_t i = 0; i < both.object_id.size(); ++i) EXPECT_EQ(both.object_id[i], 1u);
  // Hiding needs a hideable scene and a valid primitive; a rebuild (replaceMesh) shows everything again.
  EXPECT_THROW(RayScene().hideTriangles(0, {0}), Error);
  EXPECT_THROW(scene.hideTriangles(0, {7}), Error);
  scene.replaceMesh(0, front);
  scene.commit();
  EXPECT_EQ(scene.numHidden(0), 0u);
  RayHits rebuilt;
  scene.render(K, T, rebuilt, true, true);
  EXPECT_EQ(rebuilt.object_id, before.object_id);
}

TEST(RayScene, SparseCastMatchesTheImageCastAndHonoursTheRayInterval) {
  const Intrinsics K = test::smallCamera();
  RayScene scene(RayScene::Layout::kInstanced);
  scene.addMesh(makePlane(Vec3d(-1, 0, -2.0), Vec3d::UnitZ(), 2, 4));  // left half at 2 m
  scene.addMesh(makePlane(Vec3d(0, 0, -3.0), Vec3d::UnitZ(), 20, 20));  // the back at 3 m
  scene.commit();
  const Isometry3d T = test::lookingDownMinusZ(Vec3d::Zero());
  RayHits img;
  scene.render(K, T, img, true, false);
  // 37 scattered pixels (not a multiple of 16: the last packet is partly empty).
  std::vector<std::uint32_t> px;
  for (std::uint32_t k = 0; k < 37; ++k) px.push_back((k * 83u) % static_cast<std::uint32_t>(K.numPixels()));
  const std::vector<float> inf(px.size(), std::numeric_limits<float>::infinity());
  RayScene::PixelHits h;
  scene.castPixels(K, T, px, {}, inf, h);
  ASSERT_EQ(h.depth_m.size(), px.size());
  for (std::size_t j = 0; j < px.size(); ++j) {
    EXPECT_FLOAT_EQ(h.depth_m[j], img.depth.depth_m[px[j]]) << "pixel " << px[j];
    EXPECT_EQ(h.object_id[j], img.object_id[px[j]]);
    EXPECT_EQ(h.prim_id[j], img.prim_id[px[j]]);
  }
  // Starting at 2.5 m, every ray sees the back; ending at 2.5 m, only the front half hits.
  const std::vector<float> mid(px.size(), 2.5f);
  RayScene::PixelHits behind, before;
  scene.castPixels(K, T, px, mid, inf, behind);
  scene.castPixels(K, T, px, {}, mid, before);
  for (std::size_t j = 0; j < px.size(); ++j) {
    EXPECT_EQ(behind.object_id[j], 1u);
    EXPECT_NEAR(behind.depth_m[j], 3.0, 1e-4);
    const bool front = img.object_id[px[j]] == 0;
    EXPECT_EQ(before.object_id[j], front ? 0u : RayHits::kNoHit);
    EXPECT_EQ(isValidDepth(before.depth_m[j]), front);
  }
  EXPECT_THROW(scene.castPixels(K, T, px, {}, std::vector<float>(3, 1.0f), h), Error);
  EXPECT_THROW(scene.castPixels(K, T, {static_cast<std::uint32_t>(K.numPixels())}, {}, {1.0f}, h), Error);
}

TEST(RayScene, EmbreeErrorsBecomeExceptions) {
  RayScene scene;
  TriangleMesh bad;
  bad.vertices_W = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  bad.triangles = {{0, 1, 7}};
  EXPECT_THROW(scene.addMesh(bad), EmbreeError);
  EXPECT_THROW(scene.setEnabled(42, false), Error);
  RayScene other;
  other.addMesh(makePlane(Vec3d(0, 0, -2), Vec3d::UnitZ(), 1, 1));
  try {
    detail::provokeEmbreeError(other);
    FAIL() << "no exception";
  } catch (const EmbreeError& e) {
    EXPECT_NE(std::string(e.what()).find("RTC_ERROR_"), std::string::npos) << e.what();
  }
}

namespace {
double planeNoiseStd(NoiseModel m, double z_m, std::uint64_t seed) {
  const Intrinsics K = Intrinsics::fromVerticalFov(640, 480, 60.0, 0.8, 4.0);
  DepthImage img(K.width_px, K.height_px, static_cast<float>(z_m));
  NoiseParams p;
  p.model = m;
  applyNoise(img, K, p, seed, 3);
  double s = 0, s2 = 0;
  std::size_t n = 0;
  for (float z : img.depth_m) {
    if (!isValidDepth(z)) continue;
    s += z;
    s2 += double(z) * z;
    ++n;
  }
  const double mean = s / n;
  return std::sqrt(s2 / n - mean * mean);
}
}  // namespace

TEST(Noise, ZBufferSigmaMatchesModelWithin5Percent) {
  NoiseParams p;
  p.model = NoiseModel::kZBuffer;
  const Intrinsics K;
  for (double z : {1.0, 2.0, 3.0}) {
    const double expected = noiseSigmaAt(p, K, z);
    EXPECT_NEAR(expected, 0.002 * z * z, 1e-12);  // n = 0.8, f = 4: dd/dz = 1/z^2
    EXPECT_NEAR(planeNoiseStd(NoiseModel::kZBuffer, z, 7), expected, 0.05 * expected) << z;
  }
}

TEST(Noise, KinectSigmaMatchesModelWithin5Percent) {
  for (double z : {1.0, 2.5}) {
    const double expected = 1.425e-3 * z * z;
    EXPECT_NEAR(planeNoiseStd(NoiseModel::kKinect, z, 11), expected, 0.05 * expected) << z;
  }
}

TEST(Noise, SameSeedSameImageWithOneAndTwoThreads) {
  const Intrinsics K = Intrinsics::fromVerticalFov(320, 240, 60.0, 0.8, 4.0);
  NoiseParams p;
  p.model = NoiseModel::kZBuffer;
  DepthImage a(K.width_px, K.height_px, 2.0f), b = a, c = a;
  {
    tbb::global_control one(tbb::global_control::max_allowed_parallelism, 1);
    applyNoise(a, K, p, 5, 9);
  }
  {
    tbb::global_control two(tbb::global_control::max_allowed_parallelism, 2);
    applyNoise(b, K, p, 5, 9);
  }
  applyNoise(c, K, p, 6, 9);
  EXPECT_EQ(a.depth_m, b.depth_m);
  EXPECT_NE(a.depth_m, c.depth_m);
}

TEST(Noise, UnknownModelIsAConfigError) {
  try {
    parseNoiseModel("gauss", "suite.json");
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("none, zbuffer, kinect"), std::string::npos);
  }
}

TEST(Trajectory, LookAtFollowsTheCameraConvention) {
  const Isometry3d T = lookAt(Vec3d(0, 1, 3), Vec3d(0, 1, 0), Vec3d::UnitY());
  EXPECT_TRUE((T.linear().col(2) - Vec3d(0, 0, -1)).norm() < 1e-12);  // z forward
  EXPECT_TRUE((T.linear().col(0) - Vec3d(1, 0, 0)).norm() < 1e-12);   // x right
  EXPECT_TRUE((T.linear().col(1) - Vec3d(0, -1, 0)).norm() < 1e-12);  // y down
  EXPECT_THROW(lookAt(Vec3d(0, 2, 0), Vec3d(0, 0, 0), Vec3d::UnitY()), ConfigError);
}

TEST(Trajectory, HelixPosesEqualTheFormula) {
  Aabb b;
  b.extend(Vec3d(-2.0, 0.1, -0.5));
  b.extend(Vec3d(2.0, 1.7, 0.7));
  HelixParams p;  // bunnies defaults
  const int n = 50;
  const auto poses = helixTrajectory(p, b, n);
  ASSERT_EQ(poses.size(), 50u);
  const double rx = ((4.0 + 3.0) + 1.0) / 2, rz = ((1.2 + 3.0) + 1.0) / 2;
  for (int i : {0, 7, 25, 49}) {
    const double t = i / 49.0;
    const Vec3d eye(rx * std::sin(4 * M_PI * t), 0.75 + 0.25 * t, rz * std::cos(4 * M_PI * t));
    const Vec3d target(0, 0.4 + 0.2 * t, 0);
    EXPECT_LT((poses[i].T_W_C.translation() - eye).norm(), 1e-12) << i;
    EXPECT_LT((poses[i].T_W_C.linear().col(2) - (target - eye).normalized()).norm(), 1e-12);
    EXPECT_NEAR(poses[i].timestamp_s, i / 30.0, 1e-12);
  }
}

TEST(Sensor, CaptureReturnsNoiseFreeHitPoints) {
  const Intrinsics K = test::smallCamera();
  RayScene scene;
  scene.addMesh(makePlane(Vec3d(0, 0, -2.0), Vec3d::UnitZ(), 50, 50));
  scene.commit();
  NoiseParams np;
  np.model = NoiseModel::kKinect;
  DepthSensor sensor(scene, K, np, 3);
  std::vector<Vec3f> pts;
  const Frame f = sensor.capture(4, {0.1, test::lookingDownMinusZ(Vec3d::Zero())}, &pts);
  EXPECT_EQ(pts.size(), K.numPixels());
  for (const auto& p : pts) EXPECT_NEAR(p.z(), -2.0f, 1e-4);
  EXPECT_EQ(f.index, 4);
  EXPECT_NE(f.depth.at(3, 3), 2.0f);  // noisy
}

TEST(RayScene, EmbreeBytesFollowTheObjectsAddedAndCleared) {
  RayScene scene(RayScene::Layout::kInstanced);
  scene.commit();
  const std::size_t empty = scene.embreeBytes();
  TriangleMesh plane;  // a 101 x 101 vertex grid at z = -2: 20,000 triangles
  const std::uint32_t n = 101;
  for (std::uint32_t r = 0; r < n; ++r)
    for (std::uint32_t c = 0; c < n; ++c) plane.vertices_W.emplace_back(0.01f * c, 0.01f * r, -2.0f);
  for (std::uint32_t r = 0; r + 1 < n; ++r)
    for (std::uint32_t c = 0; c + 1 < n; ++c) {
      const std::uint32_t i = r * n + c;
      plane.triangles.push_back({i, i + 1, i + n});
      plane.triangles.push_back({i + 1, i + n + 1, i + n});
    }
  const std::uint32_t id = scene.addMesh(plane);
  scene.commit();
  const std::size_t full = scene.embreeBytes();
  // At least the object's vertex and index buffers, both Embree's own (addMesh copies into them).
  EXPECT_GE(full - empty, plane.numVertices() * 12 + plane.numFaces() * 12);
  scene.clearObject(id);
  scene.commit();
  EXPECT_LT(scene.embreeBytes(), empty + (full - empty) / 10);  // the object's buffers and BVH are released
}
