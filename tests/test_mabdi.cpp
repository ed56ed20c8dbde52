#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <utility>
#include <vector>

#include "baselines/append_mapper.hpp"
#include "core/errors.hpp"
#include "harness/config/registry.hpp"
#include "mabdi/mabdi_mapper.hpp"
#include "mabdi/steps.hpp"
#include "scene/primitives.hpp"
#include "sensor/depth_sensor.hpp"
#include "mabdi_scenes.hpp"
#include "test_util.hpp"

using namespace mabdi;

using namespace mabdi::test_scenes;


TEST(Triangulate, FullMaskGivesExactly2WminusOneHminusOne) {
  for (auto [w, h] : {std::pair{64, 48}, std::pair{7, 3}, std::pair{2, 2}}) {
    const Intrinsics K = test::smallCamera(w, h);
    const Frame f = planeFrame(K, 2.0);
    const PixelMask all(f.depth.size(), 1);
    const TriangleMesh S = triangulateGrid(f.depth, all, K, f.T_W_C);
    EXPECT_EQ(S.numFaces(), static_cast<std::size_t>(2 * (w - 1) * (h - 1)));
    EXPECT_EQ(S.numVertices(), static_cast<std::size_t>(w * h));
  }
}

TEST(Triangulate, ReferenceTriangleOrderAndBackProjection) {
  const Intrinsics K = test::smallCamera(4, 3);
  const Frame f = planeFrame(K, 2.0);
  const TriangleMesh S = triangulateGrid(f.depth, PixelMask(12, 1), K, f.T_W_C);
  const int W = 4;
  auto pixelPoint = [&](int p) -> Vec3f { return backProject_W(K, f.T_W_C, p % W, p / W, 2.0).cast<float>(); };
  // p = 0: (p, p+1, p+W) then (p+1, p+W+1, p+W).
  const std::array<int, 6> expect = {0, 1, W, 1, W + 1, W};
  for (int k = 0; k < 6; ++k)
    EXPECT_LT((S.vertices_W[S.triangles[k / 3][k % 3]] - pixelPoint(expect[k])).norm(), 1e-6f) << k;
}

TEST(Triangulate, UnreferencedVerticesAreDroppedAndCornersMustAllBeUsable) {
  const Intrinsics K = test::smallCamera(6, 5);
  const Frame f = planeFrame(K, 2.0);
  PixelMask m(f.depth.size(), 0);
  m[7] = 1;  // an isolated pixel: no triangle, no vertex
  TriangleMesh S = triangulateGrid(f.depth, m, K, f.T_W_C);
  EXPECT_EQ(S.numFaces(), 0u);
  EXPECT_EQ(S.numVertices(), 0u);
  m[8] = m[13] = 1;  // (7, 8, 13) is the upper triangle of block 7
  S = triangulateGrid(f.depth, m, K, f.T_W_C);
  EXPECT_EQ(S.numFaces(), 1u);
  EXPECT_EQ(S.numVertices(), 3u);
}

TEST(Triangulate, NoKeptTriangleSpansADepthJump) {
  const Intrinsics K = test::smallCamera(32, 24);
  Frame f = planeFrame(K, 2.0);
  for (int r = 0; r < K.height_px; ++r)
    for (int c = 16; c < K.width_px; ++c) f.depth.at(c, r) = 2.5f;  // jump of 0.5 m > 0.01 z^2
  std::size_t usable = 0;
  const PixelMask m = validNonDiscontinuous(f.depth, 0.01, true, &usable);
  const TriangleMesh S = triangulateGrid(f.depth, m, K, f.T_W_C);
  // Column 15 is flagged (its right neighbour jumps): blocks at columns 14 and 15 are lost.
  EXPECT_EQ(S.numFaces(), static_cast<std::size_t>(2 * (32 - 1 - 2) * (24 - 1)));
  for (const auto& t : S.triangles) {
    float zmin = 1e9f, zmax = -1e9f;
    for (auto v : t) {
      const float z = -S.vertices_W[v].z();  // camera at the origin looking along +z of C
      zmin = std::min(zmin, std::abs(z));
      zmax = std::max(zmax, std::abs(z));
    }
    EXPECT_LT(zmax - zmin, 0.01f * 2.5f * 2.5f);
  }
}

TEST(Classify, ReferenceThresholdConvertsToMetresAsDzPrescribes) {
  const Intrinsics K = test::smallCamera(8, 6);
  ClassifyParams p;  // reference
  const DepthImage E(8, 6, 2.0f);
  // |d(D) - d(E)| > 0.01 with d = f/(f-n)(1 - n/z): at z = 2 the metric threshold is
  // z(d(2) + 0.01) - 2 = 0.8 / (1 - 0.76 * 0.8) - 2 = 0.040816 m, about 0.01 z^2.
  const double thr = 0.8 / (1.0 - 0.76 * 0.8) - 2.0;
  EXPECT_NEAR(thr, 0.01 * 4, 0.001);
  DepthImage D(8, 6, static_cast<float>(2.0 + thr - 0.0005));
  EXPECT_EQ(classify(D, E, K, p).novel_pixels, 0u);
  D = DepthImage(8, 6, static_cast<float>(2.0 + thr + 0.0005));
  EXPECT_EQ(classify(D, E, K, p).novel_pixels, 48u);
  // Far plane: d >= 0.99 is invalid, i.e. z >= 0.8 / (1 - 0.99 * 0.8) = 3.846 m.
  D = DepthImage(8, 6, 3.85f);
  EXPECT_EQ(classify(D, DepthImage(), K, p).usable_pixels, 0u);
  D = DepthImage(8, 6, 3.84f);
  EXPECT_EQ(classify(D, DepthImage(), K, p).usable_pixels, 48u);
}

TEST(Classify, ReferenceErodesNovelRegionsMetricKeepsThem) {
  const Intrinsics K = test::smallCamera(20, 16);
  const DepthImage D(20, 16, 2.0f);  // one continuous surface
  DepthImage E = D;
  // The map has a 6 x 5 hole (cols 4..9, rows 3..7): those pixels are novel.
  for (int r = 3; r < 8; ++r)
    for (int c = 4; c < 10; ++c) E.at(c, r) = kInvalidDepth;
  ClassifyParams ref;
  ClassifyParams met;
  met.mode = "metric";
  const ClassifyResult cr = classify(D, E, K, ref), cm = classify(D, E, K, met);
  EXPECT_EQ(cr.novel_pixels, 30u);
  EXPECT_EQ(cm.novel_pixels, 30u);
  const Isometry3d T = Isometry3d::Identity();
  // Metric: the whole block, 2 (6-1)(5-1). Reference: the right column and bottom row are lost
  // (their right/lower neighbours were pushed to the far plane), 2 (6-2)(5-2).
  EXPECT_EQ(triangulateGrid(D, cm.usable, K, T).numFaces(), 2u * 5 * 4);
  EXPECT_EQ(triangulateGrid(D, cr.usable, K, T).numFaces(), 2u * 4 * 3);
}

TEST(ExpectedDepth, MatchesTheSensorOnTheSameSurface) {
  const Intrinsics K = test::smallCamera(64, 48);
  RayScene world;
  world.addMesh(makePlane(Vec3d(0, 0, -2.0), Vec3d(0.1, 0.2, 1.0), 20, 20));
  world.commit();
  const Frame f = renderFrame(world, K, test::lookingDownMinusZ(Vec3d::Zero()));
  RayScene map(RayScene::Layout::kInstanced);
  map.addMesh(triangulateGrid(f.depth, PixelMask(f.depth.size(), 1), K, f.T_W_C));
  map.commit();
  RayHits E;
  expectedDepth(map, f, E, true);
  int hits = 0;
  for (std::size_t i = 0; i < E.depth.size(); ++i)
    if (isValidDepth(E.depth.depth_m[i])) {
      EXPECT_NEAR(E.depth.depth_m[i], f.depth.depth_m[i], 1e-4);
      EXPECT_EQ(E.object_id[i], 0u);
      ++hits;
    }
  // Rays through the mesh's own vertices may slip through at its outer border only.
  EXPECT_GE(hits, (64 - 2) * (48 - 2));
}

TEST(ExpectedDepth, AdaptiveRaysFindTheFirstHitWithinTheSensorsRange) {
  // The map: a box, a 1.6 m wall at 3 m and a wide wall at 4.5 m (beyond the 4 m far limit); the
  // frame: the box 0.4 m nearer (its rays go past their band to the map's box: D_n), a wide wall at
  // 3 m (past the map's wall only the far wall, out of range: D_u) and a few pixels without a
  // measurement (cast only as free space, and only as far as a candidate could be: z-buffer
  // 1 - threshold). Checked pixel by pixel against one unbounded cast of the map.
  const Intrinsics K = test::smallCamera(64, 48);
  RayScene map(RayScene::Layout::kInstanced);
  map.addMesh(makeBox(Vec3d(0.6, 0.6, 0.6), Vec3d(0, 0, -2.0)));
  map.addMesh(makePlane(Vec3d(0, 0, -3.0), Vec3d::UnitZ(), 1.6, 1.6));
  map.addMesh(makePlane(Vec3d(0, 0, -4.5), Vec3d::UnitZ(), 20, 20));
  map.commit();
  RayScene world;
  world.addMesh(makeBox(Vec3d(0.6, 0.6, 0.6), Vec3d(0, 0, -1.6)));
  world.addMesh(makePlane(Vec3d(0, 0, -3.0), Vec3d::UnitZ(), 20, 20));
  world.commit();
  const double t = 0.01;
  Frame f = renderFrame(world, K, test::lookingDownMinusZ(Vec3d(0.05, 0.02, 0)));
  for (std::size_t i = 0; i < f.depth.size(); i += 37) f.depth.depth_m[i] = kInvalidDepth;
  RayHits full;
  map.render(K, f.T_W_C, full, true, /*clip_to_range=*/false);
  const float free_end = detail::freeSpaceEndMetric(K.min_depth_m, K.max_depth_m, t);
  for (bool free_space : {false, true}) {
    for (bool want_ids : {false, true}) {
      RayHits E;
      expectedDepthAdaptive(map, f, E, t, free_space, want_ids);
      EXPECT_EQ(E.object_id.empty(), !want_ids);
      std::size_t in_band = 0, past_band = 0, none = 0, unmeasured_hits = 0, wrong = 0;
      for (std::size_t i = 0; i < f.depth.size(); ++i) {
        const float z = f.depth.depth_m[i], e = E.depth.depth_m[i], h = full.depth.depth_m[i];
        const bool hit = isValidDepth(h);
        bool expect_hit = false;
        if (!isValidDepth(z)) {
          expect_hit = free_space && hit && h <= free_end;
          unmeasured_hits += isValidDepth(e);
        } else {
          const float band_end = detail::bandEndMetric(z, K.min_depth_m, K.max_depth_m, t);
          expect_hit = hit && h <= std::max(band_end, static_cast<float>(K.max_depth_m));
          in_band += hit && h <= band_end;
          past_band += expect_hit && h > band_end;
          none += !expect_hit;
        }
        if (!expect_hit) {
          wrong += isValidDepth(e);
          continue;
        }
        wrong += e != h;
        if (want_ids) wrong += E.object_id[i] != full.object_id[i] || E.prim_id[i] != full.prim_id[i];
      }
      EXPECT_EQ(wrong, 0u) << free_space << want_ids;
      EXPECT_GT(in_band, 100u);
      EXPECT_GT(past_band, 100u);  // the moved box: D_n
      EXPECT_GT(none, 100u);       // the wide wall: D_u, although the far wall lies behind it
      EXPECT_EQ(unmeasured_hits > 0, free_space);
      const AdaptiveClassification ac = classifyAdaptive(f.depth, E.depth, K, AdaptiveParams{});
      EXPECT_GT(ac.new_object, 100u);
      EXPECT_GT(ac.unseen, 100u);
    }
  }
}

TEST(RayScene, ContinuedRaysFindTheFirstHitOverTheWholeInterval) {
  // Rays cast to a first end and continued to a second report what one ray over the whole
  // interval does, hidden triangles included; rays without a continuation stop at their end.
  const Intrinsics K = test::smallCamera(64, 48);
  RayScene map(RayScene::Layout::kInstanced, RayScene::BuildQuality::kMedium, /*hideable=*/true);
  const std::uint32_t box = map.addMesh(makeBox(Vec3d(0.6, 0.6, 0.6), Vec3d(0.2, 0, -2.0)));
  map.addMesh(makePlane(Vec3d(0, 0, -3.0), Vec3d::UnitZ(), 1.6, 1.6));
  map.commit();
  map.hideTriangles(box, {0, 1, 2, 3, 4, 5});  // half the box: some rays pass through its front
  map.commit();
  const Isometry3d T_W_C = test::lookingDownMinusZ(Vec3d(0.05, 0.02, 0));
  const std::size_t n = K.numPixels();
  std::vector<float> end(n), cont(n), whole(n);
  for (std::size_t i = 0; i < n; ++i) {
    end[i] = i % 7 == 0 ? 0.0f : (i % 2 ? 1.5f : 2.2f);  // some rays are not cast at all
    cont[i] = i % 3 == 0 ? 0.0f : (i % 5 ? 4.0f : 2.5f);  // some go on to the wall, some not
    whole[i] = end[i] > 0.0f ? std::max(end[i], cont[i]) : 0.0f;
  }
  RayHits one, two;
  map.render(K, T_W_C, one, true, false, &whole);
  map.render(K, T_W_C, two, true, false, &end, &cont);
  std::size_t continued_hits = 0;
  for (std::size_t i = 0; i < n; ++i) {
    EXPECT_EQ(two.depth.depth_m[i], one.depth.depth_m[i]) << "pixel " << i;
    EXPECT_EQ(two.object_id[i], one.object_id[i]) << "pixel " << i;
    EXPECT_EQ(two.prim_id[i], one.prim_id[i]) << "pixel " << i;
    continued_hits += isValidDepth(two.depth.depth_m[i]) && two.depth.depth_m[i] > end[i];
  }
  EXPECT_GT(continued_hits, 100u);
}

TEST(Mabdi, SecondIdenticalFrameAddsOnlyTheTrianglesItsBoundaryRaysMiss) {
  for (const char* mode : {"zbuffer", "metric"}) {
    const Intrinsics K = test::smallCamera(64, 48);
    const BoxWall s(Vec3d(-0.2, -0.3, -2.3), Vec3d(0.4, 0.3, -1.7));
    const Frame f = renderFrame(s.world, K, lookAt(Vec3d(0.3, 0.4, 0), Vec3d(0, 0, -2.5), Vec3d::UnitY()));
    MabdiParams p;
    p.units = mode;
    MabdiMapper m(p);
    const FrameResult r1 = m.integrate(f);
    const std::size_t faces1 = *m.stats().faces;
    EXPECT_GT(faces1, 3000u) << mode;
    const FrameResult r2 = m.integrate(f);
    // The second frame's rays pass exactly through the first frame's vertices. Where those lie on
    // the map's boundary (the image border, and the box's silhouette, where triangles spanning
    // the depth jump were dropped) Embree's edge test lets them miss: 234 of the 3072 pixels come
    // out novel. The z-buffer units (the reference) erode every novel region by its right and lower border, so none
    // of them can be a triangle: 0 faces. Metric units keep borders: two L-shaped triples of
    // missed pixels, (p, p+1, p+W) at the image's top-left corner (0, 0) and at the box face's
    // top-left corner (25, 20), each make exactly one triangle: 2 faces, 6 vertices.
    const std::size_t added = *m.stats().faces - faces1;
    EXPECT_EQ(added, std::string(mode) == "zbuffer" ? 0u : 2u) << mode;
    for (const auto& c : r2.counters)
      if (c.first == "novel_pixels") {
        EXPECT_EQ(c.second, 234.0) << mode;
      }
    EXPECT_EQ(r2.stages_ms.size(), 4u);
  }
}

TEST(Mabdi, AnObjectThatAppearsAddsFacesOnlyWhereItIs) {
  const Intrinsics K = test::smallCamera(64, 48);
  BoxWall s;
  const Vec3d lo = s.lo, hi = s.hi;
  s.world.setEnabled(s.box, false);
  s.world.commit();
  const Isometry3d T0 = test::lookingDownMinusZ(Vec3d(0, 0, 0));
  const Isometry3d T1 = lookAt(Vec3d(0.05, 0.02, 0), Vec3d(0, 0, -3), Vec3d::UnitY());
  MabdiMapper m;
  m.integrate(renderFrame(s.world, K, T0, 0));
  const std::size_t before = *m.stats().faces;
  s.world.setEnabled(s.box, true);
  s.world.commit();
  const Frame f1 = renderFrame(s.world, K, T1, 1);
  m.integrate(f1);
  const TriangleMesh all = m.extractMesh();
  ASSERT_GT(all.numFaces(), before + 150);
  // At most two triangles per pixel of the box, and per pixel of the image border strip that the
  // small change of pose uncovers: re-adding the whole wall (2 (w-1)(h-1) = 5922) fails.
  std::size_t box_px = 0;
  for (float z : f1.depth.depth_m) box_px += isValidDepth(z) && z < 2.9f;
  EXPECT_GT(box_px, 150u);
  EXPECT_LE(all.numFaces() - before, 2 * box_px + 2 * (64 + 48));  // measured: 338 for 225 box pixels
  for (std::size_t f = before; f < all.numFaces(); ++f)
    for (auto v : all.triangles[f]) {
      const Vec3d p = all.vertices_W[v].cast<double>();
      const bool on_box = distToBoxSurface(p, lo, hi) < 2e-3;
      const bool on_plane_near_box = std::abs(p.z() + 3.0) < 2e-3;  // uncovered wall seen anew
      EXPECT_TRUE(on_box || on_plane_near_box) << p.transpose();
    }
}

TEST(Append, KIdenticalFramesGiveKTimesTheFaces) {
  const Intrinsics K = test::smallCamera(32, 24);
  RayScene world;
  world.addMesh(makeBox(Vec3d(0.5, 0.5, 0.5), Vec3d(0, 0, -2.0)));
  world.addMesh(makePlane(Vec3d(0, 0, -3.0), Vec3d::UnitZ(), 20, 20));
  world.commit();
  const Frame f = renderFrame(world, K, lookAt(Vec3d(0.4, 0.3, 0), Vec3d(0, 0, -2.5), Vec3d::UnitY()));
  AppendMapper a;
  a.integrate(f);
  const std::size_t one = *a.stats().faces;
  EXPECT_GT(one, 500u);
  EXPECT_LT(one, 2u * 31 * 23);  // the box silhouette cuts triangles
  for (int k = 2; k <= 5; ++k) {
    a.integrate(f);
    EXPECT_EQ(*a.stats().faces, k * one);
  }
  EXPECT_GT(a.stats().map_bytes, 5 * one * 12);
}

TEST(Mappers, ContractOverEveryRegisteredMapper) {
  const Intrinsics K = test::smallCamera(48, 36);
  RayScene world;
  world.addMesh(makeBox(Vec3d(0.5, 0.5, 0.5), Vec3d(0, 0, -2.0)));
  world.addMesh(makePlane(Vec3d(0, 0, -3.0), Vec3d::UnitZ(), 20, 20));
  world.commit();
  Frame empty = planeFrame(K, 0.0);  // all invalid
  const std::string dir = test::tempDir("contract");
  for (const auto& name : mapperNames()) {
    auto m = makeMapper(name, json::object());
    EXPECT_EQ(m->name(), name);
    EXPECT_TRUE(m->params().is_object());
    m->integrate(empty);
    m->finish();
    EXPECT_EQ(m->stats().faces.value_or(0), 0u) << name;
    std::size_t last = 0;
    TriangleMesh before;
    for (int k = 0; k < 3; ++k) {
      const Isometry3d T = lookAt(Vec3d(0.2 * k, 0.3, 0), Vec3d(0, 0, -2.5), Vec3d::UnitY());
      m->integrate(renderFrame(world, K, T, k));
      m->finish();
      const std::size_t faces = m->stats().faces.value_or(0);
      if (name != "tsdf") {
        EXPECT_GE(faces, last) << name;  // mesh methods never lose faces
      }
      last = faces;
      // A map that says it grows by appending keeps every earlier vertex and triangle as it was.
      const TriangleMesh now = m->extractMesh();
      if (m->meshGrowsByAppending()) {
        ASSERT_GE(now.numFaces(), before.numFaces()) << name;
        ASSERT_GE(now.numVertices(), before.numVertices()) << name;
        EXPECT_TRUE(std::equal(before.triangles.begin(), before.triangles.end(), now.triangles.begin())) << name;
        EXPECT_TRUE(std::equal(before.vertices_W.begin(), before.vertices_W.end(), now.vertices_W.begin())) << name;
      }
      EXPECT_EQ(m->snapshotMesh().numFaces(), now.numFaces()) << name;
      before = now;
    }
    EXPECT_EQ(m->meshGrowsByAppending(), name == "append" || name == "filtered") << name;  // filtered: over append by default
    EXPECT_GT(last, 0u) << name;
    const std::string ply = dir + "/" + name + ".ply";
    m->exportPly(ply);
    const TriangleMesh back = readMeshFile(ply);
    EXPECT_EQ(back.numFaces(), m->stats().faces.value_or(0)) << name;
    EXPECT_EQ(back.numVertices(), m->stats().vertices.value_or(0)) << name;
    m->reset();
    EXPECT_EQ(m->stats().faces.value_or(0), 0u) << name;
    EXPECT_EQ(m->extractMesh().numFaces(), 0u) << name;
  }
}

TEST(Registry, UnknownNamesAndParametersListTheValidOnes) {
  try {
    makeMapper("octomap", json::object());
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("mabdi, append, tsdf"), std::string::npos) << e.what();
  }
  try {
    makeMapper("mabdi", json{{"treshold", 1}}, "suite.json");
    FAIL();
  } catch (const ConfigError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("treshold"), std::string::npos) << m;
    EXPECT_NE(m.find("classify.threshold_zbuf"), std::string::npos) << m;
  }
  EXPECT_THROW(makeMapper("mabdi", json{{"units", "fast"}}), ConfigError);
  EXPECT_THROW(makeMapper("mabdi", json{{"removal.method", "sometimes"}}), ConfigError);
  EXPECT_THROW(makeMapper("mabdi", json{{"classify.threshold_zbuf", -0.1}}), ConfigError);
}

TEST(Blobs, KeepLargeBlobsCountsFourConnectedComponents) {
  const int W = 8, H = 6;
  PixelMask m(W * H, 0);
  for (int c = 1; c < 4; ++c) m[1 * W + c] = 1;  // a 3-pixel bar
  m[4 * W + 6] = 1;                              // an isolated pixel
  m[5 * W + 7] = 1;                              // diagonal to it: not 4-connected
  const PixelMask keep3 = detail::keepLargeBlobs(m, W, H, 3);
  EXPECT_EQ(std::count(keep3.begin(), keep3.end(), 1), 3);
  EXPECT_EQ(keep3[4 * W + 6], 0);
  const PixelMask keep1 = detail::keepLargeBlobs(m, W, H, 1);
  EXPECT_EQ(keep1, m);
  // Opening by one pixel removes a one-pixel-wide line but keeps a 3x3 block.
  PixelMask line(W * H, 0), block(W * H, 0);
  for (int c = 0; c < W; ++c) line[2 * W + c] = 1;
  for (int r = 1; r < 4; ++r)
    for (int c = 2; c < 5; ++c) block[r * W + c] = 1;
  const PixelMask ol = detail::openMask(line, W, H, 1), ob = detail::openMask(block, W, H, 1);
  EXPECT_EQ(std::count(ol.begin(), ol.end(), 1), 0);
  EXPECT_EQ(std::count(ob.begin(), ob.end(), 1), 5);  // 4-neighbourhood: the centre and its cross
}

TEST(Blobs, RunComponentsJoinAcrossRowsAndOpeningInABoxIsExact) {
  // A U: two bars that meet only in the bottom row are one component.
  const int W = 10, H = 6;
  PixelMask u(W * H, 0);
  for (int r = 0; r < 5; ++r) u[r * W + 1] = u[r * W + 6] = 1;
  for (int c = 1; c <= 6; ++c) u[4 * W + c] = 1;
  u[0 * W + 9] = 1;  // and an isolated pixel
  const detail::RunComponents rc = detail::runComponents(u, W, H);
  ASSERT_EQ(rc.size_px.size(), 2u);
  std::vector<std::uint32_t> sizes = rc.size_px;
  std::sort(sizes.begin(), sizes.end());
  EXPECT_EQ(sizes, (std::vector<std::uint32_t>{1, 14}));
  // The opening restricted to a box equals the whole-image opening inside it, and is 0 outside.
  const int W2 = 40, H2 = 30;
  PixelMask m(W2 * H2, 0);
  std::uint32_t x = 12345;
  for (auto& v : m) {
    x = x * 1103515245u + 12345u;
    v = (x >> 16) % 3 != 0;  // two thirds set: blocks and holes of every size
  }
  const detail::RunComponents rcm = detail::runComponents(m, W2, H2);
  for (int r : {1, 2, 3}) {
    const PixelMask full = detail::openMask(m, W2, H2, r);
    // Regions keeping a core of at least 3 pixels: the same from their own pixels as from the
    // whole-image opening.
    std::vector<std::size_t> core(rcm.size_px.size(), 0);
    for (std::size_t k = 0; k < rcm.runs.size(); ++k)
      for (int c = rcm.runs[k].c0; c < rcm.runs[k].c1; ++c) core[rcm.comp[k]] += full[static_cast<std::size_t>(rcm.runs[k].row) * W2 + c];
    const std::vector<std::uint8_t> keep = detail::regionsWithCore(m, W2, H2, rcm, r, 3);
    std::size_t kept = 0;
    for (auto v : keep) kept += v;
    EXPECT_GT(kept, 0u);
    for (std::size_t c = 0; c < core.size(); ++c) ASSERT_EQ(keep[c], core[c] >= 3 ? 1 : 0) << "r " << r << " region " << c;
    const PixelMask box = detail::openMaskIn(m, W2, H2, r, 5, 20, 7, 30);
    for (int row = 0; row < H2; ++row)
      for (int col = 0; col < W2; ++col) {
        const bool inside = row >= 5 && row <= 20 && col >= 7 && col <= 30;
        const std::size_t i = static_cast<std::size_t>(row) * W2 + col;
        ASSERT_EQ(box[i], inside ? full[i] : 0) << "r " << r << " at " << row << "," << col;
      }
  }
}

// ---- the parameters grouped by stage (issue 34) ---------------------------------------------

namespace {
std::string mabdiParamError(const json& params) {
  try {
    makeMapper("mabdi", params, "suite.json");
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}
}  // namespace

TEST(MabdiParamNames, EveryOldNameIsRefusedNamingItsReplacement) {
  // Written out here, apart from the table in mabdi_params.cpp that the error reads.
  const std::vector<std::pair<const char*, const char*>> renamed = {
      {"classify_zbuf", "classify.threshold_zbuf"}, {"discontinuity_zbuf", "classify.discontinuity_zbuf"},
      {"far_plane_zbuf", "classify.far_plane_zbuf"}, {"classify_m", "classify.threshold_m"},
      {"discontinuity_m", "classify.discontinuity_m"}, {"scale_by_z2", "classify.scale_by_z2"},
      {"classify_sigmas", "classify.threshold_sigmas"}, {"free_space_sigmas", "classify.free_space_sigmas"},
      {"discontinuity_sigmas", "classify.discontinuity_sigmas"}, {"miss_is_free_space", "classify.miss_is_free_space"},
      {"patch_px", "map.patch_px"}, {"bvh_quality", "map.bvh_quality"}, {"bvh_compact", "map.bvh_compact"},
      {"merge_ratio", "map.merge_ratio"}, {"max_patches", "map.max_patches"}, {"gc_fraction", "map.gc_fraction"},
      {"min_blob_px", "removal.min_blob_px"}, {"removal_erode_px", "removal.erode_px"},
      {"removal_edge_guard_px", "removal.edge_guard_px"}, {"removal_memory_frames", "removal.memory_frames"},
      {"removal_free_space_faces", "removal.free_space_faces"}, {"removal_free_space_zbuf", "removal.free_space_zbuf"},
      {"triangulation", "triangulate.method"}, {"max_error_sigmas", "triangulate.max_error_sigmas"},
      {"sample_floor", "triangulate.sample_floor"}, {"sample_gain", "triangulate.sample_gain"},
      {"feature_small_px", "triangulate.feature_small_px"}, {"feature_large_px", "triangulate.feature_large_px"},
      {"feature_sigma_px", "triangulate.feature_sigma_px"}, {"smooth_vertices", "triangulate.smooth_vertices"},
      {"min_region_px", "triangulate.min_region_px"}, {"join_borders", "triangulate.join_borders"},
      {"prune_contours", "triangulate.prune_contours"}, {"seed", "triangulate.seed"},
      {"temporal_agreement", "triangulate.temporal_agreement"}, {"vertex_update", "adapt.method"},
      {"qem_normal_px", "adapt.normal_px"}, {"qem_stride_px", "adapt.stride_px"},
      {"qem_max_move_sigmas", "adapt.max_move_sigmas"}, {"qem_min_move_sigmas", "adapt.min_move_sigmas"},
      {"qem_min_sigma_n", "adapt.min_sigma_n"}, {"sensor_model", "sensor.model"},
      {"sensor_sigma_zbuf", "sensor.sigma_zbuf"}, {"sensor_sigma_m", "sensor.sigma_m"}, {"sensor_c0_m", "sensor.c0_m"},
      {"sensor_c2_per_m", "sensor.c2_per_m"}, {"sensor_z0_m", "sensor.z0_m"}, {"pose_sigma_mm", "sensor.pose_sigma_mm"},
      {"pose_sigma_deg", "sensor.pose_sigma_deg"}, {"sigma_floor_mm", "sensor.sigma_floor_mm"},
      {"clean_input", "clean.enabled"}, {"clean_max_angle_deg", "clean.max_angle_deg"},
      {"clean_edge_sigmas", "clean.edge_sigmas"}, {"clean_edge_slope_deg", "clean.edge_slope_deg"},
      {"clean_erode_px", "clean.erode_px"}, {"clean_erode_both_sides", "clean.erode_both_sides"},
      {"clean_min_neighbours", "clean.min_neighbours"}, {"clean_bilateral_px", "clean.bilateral_px"},
      {"clean_periphery_px", "clean.periphery_px"}, {"trust_frames", "evidence.trust_frames"},
      {"expire_frames", "evidence.expire_frames"}, {"conflict_frames", "evidence.conflict_frames"},
      {"support_cap", "evidence.support_cap"}, {"evidence_stride_px", "evidence.stride_px"},
      // the two that were one choice each, and the one choice that was two
      {"mode", "removal.method"}, {"evidence", "removal.method \"evidence\""}, {"evidence_removal", "evidence.track"},
  };
  EXPECT_EQ(renamed.size(), 67u);  // every field of the flat MabdiParams before the grouping
  const json defaults = defaultParams("mabdi");
  for (const auto& [old_name, new_name] : renamed) {
    const std::string e = mabdiParamError(json{{old_name, 1}});
    EXPECT_NE(e.find(std::string("field '") + old_name + "'"), std::string::npos) << old_name << ": " << e;
    EXPECT_NE(e.find("old name"), std::string::npos) << old_name << ": " << e;
    EXPECT_NE(e.find(new_name), std::string::npos) << old_name << " should name " << new_name << ": " << e;
    EXPECT_EQ(defaults.contains(old_name), false) << old_name;
  }
  EXPECT_NE(mabdiParamError(json{{"mode", "adaptive"}}).find("units"), std::string::npos);
  // Names that never were parameters stay unknown ones, listing the valid names.
  EXPECT_NE(mabdiParamError(json{{"treshold", 1}}).find("an unknown parameter"), std::string::npos);
}

TEST(MabdiParamNames, EveryParameterIsUnitsOrStageDotField) {
  const std::vector<std::string> stages = {"clean", "sensor", "classify", "removal", "evidence", "adapt", "triangulate", "map"};
  const json defaults = defaultParams("mabdi");
  std::size_t grouped = 0;
  for (auto it = defaults.begin(); it != defaults.end(); ++it) {
    if (it.key() == "units") continue;
    const auto dot = it.key().find('.');
    ASSERT_NE(dot, std::string::npos) << it.key();
    EXPECT_NE(std::find(stages.begin(), stages.end(), it.key().substr(0, dot)), stages.end()) << it.key();
    ++grouped;
  }
  EXPECT_EQ(grouped + 1, defaults.size());
  EXPECT_EQ(defaults["units"], "zbuffer");
  EXPECT_EQ(defaults["removal.method"], "none");
}

TEST(MabdiParamNames, UnitsAndRemovalAreTwoChoicesAndTheirImpossibleCombinationsAreRefused) {
  EXPECT_EQ(mabdiParamError(json{{"units", "metric"}, {"removal.method", "evidence"}}), "");
  EXPECT_EQ(mabdiParamError(json{{"units", "zbuffer"}, {"removal.method", "immediate"}}), "");
  EXPECT_EQ(mabdiParamError(json{{"units", "metric"}, {"removal.method", "immediate"}, {"sensor.model", "auto"}}), "");
  EXPECT_EQ(mabdiParamError(json{{"removal.method", "none"}, {"evidence.track", true}}), "");
  std::string e = mabdiParamError(json{{"units", "metric"}, {"removal.method", "immediate"}});
  EXPECT_NE(e.find("units zbuffer"), std::string::npos) << e;
  e = mabdiParamError(json{{"removal.method", "immediate"}, {"evidence.track", true}});
  EXPECT_NE(e.find("evidence.track"), std::string::npos) << e;
  e = mabdiParamError(json{{"units", "reference"}});
  EXPECT_NE(e.find("one of: zbuffer, metric"), std::string::npos) << e;
  e = mabdiParamError(json{{"removal.method", "adaptive"}});
  EXPECT_NE(e.find("one of: none, immediate, evidence"), std::string::npos) << e;
}
