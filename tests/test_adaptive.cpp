// The adaptive modes of MABDI (the proposal's four sets, removal, its memory, garbage collection)
// and the band edges, on small analytic scenes (mabdi_scenes.hpp).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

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

TEST(Adaptive, MapRimOverhangingASilhouetteIsNoRemoval) {
  // D: a wall at 3 m and a box face at 2 m (columns 10-19, rows 4-13). E: the same map, but its box
  // reaches 3 px farther right (a rim seen from a new pose), and a second box (columns 26-31,
  // rows 16-23) that is gone from D.
  const Intrinsics K = test::smallCamera(32, 24);
  DepthImage D(32, 24, 3.0f), E(32, 24, 3.0f);
  for (int r = 4; r < 14; ++r)
    for (int c = 10; c < 23; ++c) {
      E.at(c, r) = 2.0f;
      if (c < 20) D.at(c, r) = 2.0f;
    }
  for (int r = 16; r < 24; ++r)
    for (int c = 26; c < 32; ++c) E.at(c, r) = 2.0f;
  PixelMask cand(D.size(), 0);
  std::size_t n_cand = 0;
  for (std::size_t i = 0; i < D.size(); ++i) n_cand += cand[i] = E.depth_m[i] < D.depth_m[i];
  ASSERT_EQ(n_cand, 30u + 48u);
  auto countSet = [](const PixelMask& m) { return static_cast<std::size_t>(std::count(m.begin(), m.end(), 1)); };
  const PixelMask o3 = detail::overhangs(D, E, K, 0.01, 3, cand), o2 = detail::overhangs(D, E, K, 0.01, 2, cand);
  EXPECT_EQ(countSet(o3), 30u);  // the whole rim, nothing of the vanished box
  EXPECT_EQ(countSet(o2), 20u);  // columns 20 and 21 only
  for (int r = 16; r < 24; ++r)
    for (int c = 26; c < 32; ++c) EXPECT_EQ(o3[static_cast<std::size_t>(r) * 32 + c], 0);
  AdaptiveParams p;
  p.min_blob_px = 20;
  p.removal_erode_px = 0;
  p.removal_edge_guard_px = 0;
  EXPECT_EQ(classifyAdaptive(D, E, K, p).removed, 78u);
  p.removal_edge_guard_px = 3;
  const AdaptiveClassification guarded = classifyAdaptive(D, E, K, p);
  EXPECT_EQ(guarded.removed, 48u);
  EXPECT_EQ(countSet(guarded.removal_candidates), 78u);  // still candidates for remembered patches
  EXPECT_EQ(guarded.supporting + guarded.removed + guarded.unseen + guarded.new_object, D.size());
}

TEST(Adaptive, FourSetsFromExpectedAndMeasuredDepth) {
  const Intrinsics K = test::smallCamera(32, 24);
  DepthImage E(32, 24, 2.0f), D(32, 24, 2.0f);
  for (int r = 0; r < 24; ++r)
    for (int c = 0; c < 8; ++c) E.at(c, r) = kInvalidDepth;  // unseen strip
  for (int r = 4; r < 14; ++r)
    for (int c = 10; c < 20; ++c) D.at(c, r) = 1.5f;  // something new in front: 100 px
  for (int r = 16; r < 24; ++r)
    for (int c = 20; c < 30; ++c) D.at(c, r) = 3.0f;  // the known surface is gone: 80 px
  D.at(25, 2) = 2.5f;                                 // one noisy pixel
  AdaptiveParams p;
  p.min_blob_px = 20;
  p.removal_erode_px = 0;
  p.removal_edge_guard_px = 0;  // the D_r block continues the surface around it (see the overhang test)
  const AdaptiveClassification ac = classifyAdaptive(D, E, K, p);
  EXPECT_EQ(ac.unseen, 8u * 24);
  EXPECT_EQ(ac.new_object, 100u);
  EXPECT_EQ(ac.removed, 80u);
  EXPECT_EQ(ac.supporting, 32u * 24 - 8 * 24 - 100 - 80);  // the noisy pixel is supporting
}

namespace {
MabdiParams adaptiveParams() {
  MabdiParams p;
  p.removal.method = "immediate";
  p.removal.min_blob_px = 10;
  return p;
}
}  // namespace

TEST(Adaptive, RemovedBoxLeavesNoFacesAndTheWallBehindIsMeshed) {
  const Intrinsics K = test::smallCamera(64, 48);
  BoxWall s;
  MabdiMapper m(adaptiveParams());
  const Isometry3d T0 = lookAt(Vec3d(0.1, 0.1, 0), Vec3d(0, 0, -2.5), Vec3d::UnitY());
  const Isometry3d T1 = lookAt(Vec3d(-0.1, 0.05, 0), Vec3d(0, 0, -2.5), Vec3d::UnitY());
  m.integrate(renderFrame(s.world, K, T0, 0));
  auto countNear = [&](const TriangleMesh& mesh, bool box) {
    int n = 0;
    for (const auto& t : mesh.triangles) {
      const Vec3d c = ((mesh.vertices_W[t[0]] + mesh.vertices_W[t[1]] + mesh.vertices_W[t[2]]) / 3.0f).cast<double>();
      const bool on_box = distToBoxSurface(c, s.lo, s.hi) < 0.01;
      const bool behind_box = std::abs(c.z() + 3.0) < 0.01 && std::abs(c.x()) < 0.25 && std::abs(c.y()) < 0.25;
      n += box ? on_box : behind_box;
    }
    return n;
  };
  const TriangleMesh before = m.extractMesh();
  ASSERT_GT(countNear(before, true), 200);
  EXPECT_EQ(countNear(before, false), 0);  // hidden by the box
  s.world.setEnabled(s.box, false);
  s.world.commit();
  const FrameResult r = m.integrate(renderFrame(s.world, K, T1, 1));
  const TriangleMesh after = m.extractMesh();
  EXPECT_EQ(countNear(after, true), 0);
  EXPECT_GT(countNear(after, false), 60);
  double removed = 0, removed_px = 0;
  for (const auto& c : r.counters) {
    if (c.first == "faces_removed") removed = c.second;
    if (c.first == "pixels_removed") removed_px = c.second;
  }
  EXPECT_GT(removed, 200);
  EXPECT_GT(removed_px, 50);
  EXPECT_EQ(*m.stats().faces, after.numFaces());
  EXPECT_EQ(*m.stats().vertices, after.numVertices());
}

TEST(Adaptive, RememberedPatchesLoseTheirSliversToo) {
  // Frame 0 maps the box; it vanishes; frame 1 sees most of its former place (a large D_r blob,
  // removed); frame 2 sees the rest only as a strip thinner than the opening, which the blob test
  // alone would keep.
  const Intrinsics K = test::smallCamera(64, 48);
  auto facesOnBox = [](const TriangleMesh& mesh, const BoxWall& s) {
    int n = 0;
    for (const auto& t : mesh.triangles) {
      const Vec3d c = ((mesh.vertices_W[t[0]] + mesh.vertices_W[t[1]] + mesh.vertices_W[t[2]]) / 3.0f).cast<double>();
      n += distToBoxSurface(c, s.lo, s.hi) < 0.01;
    }
    return n;
  };
  int left[2] = {0, 0};
  double remembered_px = 0;
  for (int memory : {10, 0}) {
    BoxWall s;
    MabdiParams p = adaptiveParams();
    p.removal.min_blob_px = 30;
    p.removal.memory_frames = memory;
    p.removal.free_space_faces = false;  // the memory alone (the free-space rule takes the strip too)
    MabdiMapper m(p);
    m.integrate(renderFrame(s.world, K, test::lookingDownMinusZ(Vec3d::Zero()), 0));
    ASSERT_GT(facesOnBox(m.extractMesh(), s), 200);
    s.world.setEnabled(s.box, false);
    s.world.commit();
    m.integrate(renderFrame(s.world, K, test::lookingDownMinusZ(Vec3d(1.2, 0, 0)), 1));
    const int after1 = facesOnBox(m.extractMesh(), s);
    EXPECT_GT(after1, 20);  // the strip the second pose did not see
    const FrameResult r = m.integrate(renderFrame(s.world, K, test::lookingDownMinusZ(Vec3d::Zero()), 2));
    left[memory ? 0 : 1] = facesOnBox(m.extractMesh(), s);
    for (const auto& c : r.counters)
      if (c.first == "pixels_removed_remembered" && memory) remembered_px = c.second;
  }
  EXPECT_GT(left[1], 20);           // without the memory the strip stays
  EXPECT_LE(5 * left[0], left[1]);  // remembered: at least 80% of it goes (measured 108 -> 12)
  EXPECT_GT(remembered_px, 0.0);
}

TEST(Adaptive, FreeSpaceFacesGoWithoutAnyMemory) {
  // The scene of RememberedPatchesLoseTheirSliversToo, without the memory: the strip that the
  // second pose did not see is seen through from the third, face by face.
  const Intrinsics K = test::smallCamera(64, 48);
  BoxWall s;
  MabdiParams p = adaptiveParams();
  p.removal.min_blob_px = 30;
  p.removal.memory_frames = 0;
  p.removal.free_space_faces = true;
  MabdiMapper m(p);
  m.integrate(renderFrame(s.world, K, test::lookingDownMinusZ(Vec3d::Zero()), 0));
  s.world.setEnabled(s.box, false);
  s.world.commit();
  m.integrate(renderFrame(s.world, K, test::lookingDownMinusZ(Vec3d(1.2, 0, 0)), 1));
  const FrameResult r = m.integrate(renderFrame(s.world, K, test::lookingDownMinusZ(Vec3d::Zero()), 2));
  int on_box = 0;
  const TriangleMesh mesh = m.extractMesh();
  for (const auto& t : mesh.triangles) {
    const Vec3d c = ((mesh.vertices_W[t[0]] + mesh.vertices_W[t[1]] + mesh.vertices_W[t[2]]) / 3.0f).cast<double>();
    on_box += distToBoxSurface(c, s.lo, s.hi) < 0.01;
  }
  EXPECT_EQ(on_box, 0);
  double free_faces = 0;
  for (const auto& c : r.counters)
    if (c.first == "faces_removed_free_space") free_faces = c.second;
  EXPECT_GT(free_faces, 20.0);
}

TEST(Adaptive, FreeSpaceFacesNeedAllThreeVerticesSeenThrough) {
  // Isolated pixels far behind a mapped wall remove nothing; a 3x3 cluster removes exactly the
  // grid faces with all three corners inside it: 2 (3 - 1)(3 - 1) = 8.
  BoxWall s;
  const PushedPixels px(s.world);
  MabdiParams p = adaptiveParams();
  p.removal.free_space_faces = true;
  MabdiMapper m(p);
  m.integrate(px.f);
  const std::size_t faces = *m.stats().faces;
  auto counter = [](const FrameResult& fr, const char* name) {
    for (const auto& c : fr.counters)
      if (c.first == name) return c.second;
    return -1.0;
  };
  EXPECT_EQ(counter(m.integrate(px.scattered), "faces_removed_free_space"), 0.0);
  EXPECT_EQ(*m.stats().faces, faces);
  EXPECT_EQ(counter(m.integrate(px.cluster), "faces_removed_free_space"), 8.0);
  // Its own threshold: 0.5 m behind the box face at 1.7 m is 0.13 in z-buffer units, under 0.2.
  MabdiParams q = p;
  q.removal.free_space_zbuf = 0.2;
  MabdiMapper m2(q);
  m2.integrate(px.f);
  EXPECT_EQ(counter(m2.integrate(px.cluster), "faces_removed_free_space"), 0.0);
}

namespace {
// RememberedPatchesLoseTheirSliversToo's three poses: the box mapped from the origin, seen gone
// from 1.2 m to the right (most of its place), then from the origin again (the rest).
const Isometry3d kPoseMap = test::lookingDownMinusZ(Vec3d::Zero());
const Isometry3d kPoseAside = test::lookingDownMinusZ(Vec3d(1.2, 0, 0));
int facesOnTheBox(const TriangleMesh& mesh, const BoxWall& s) {
  int n = 0;
  for (const auto& t : mesh.triangles) {
    const Vec3d c = ((mesh.vertices_W[t[0]] + mesh.vertices_W[t[1]] + mesh.vertices_W[t[2]]) / 3.0f).cast<double>();
    n += distToBoxSurface(c, s.lo, s.hi) < 0.01;
  }
  return n;
}
// A mesh's triangles as corner positions, each rotated to start at its smallest corner (the
// orientation kept), sorted: equal for two meshes that differ only in their order of storage.
std::vector<std::array<float, 9>> trianglesByPosition(const TriangleMesh& mesh) {
  std::vector<std::array<float, 9>> out;
  for (const auto& t : mesh.triangles) {
    std::array<std::array<float, 3>, 3> c;
    for (int k = 0; k < 3; ++k) c[k] = {mesh.vertices_W[t[k]].x(), mesh.vertices_W[t[k]].y(), mesh.vertices_W[t[k]].z()};
    const int first = static_cast<int>(std::min_element(c.begin(), c.end()) - c.begin());
    std::array<float, 9> row;
    for (int k = 0; k < 3; ++k)
      for (int d = 0; d < 3; ++d) row[3 * k + d] = c[(first + k) % 3][d];
    out.push_back(row);
  }
  std::sort(out.begin(), out.end());
  return out;
}
double counterOf(const FrameResult& r, const char* name) {
  for (const auto& c : r.counters)
    if (c.first == name) return c.second;
  return -1;
}
}  // namespace

TEST(Adaptive, NoiseBelowTheBlobSizeRemovesNothingAtTheBlobSizeItRemoves) {
  // Scattered pixels and a 3x3 patch pushed far behind the box. Without the opening and the edge
  // guard (either would drop a 3x3 patch on its own), min_blob_px alone decides: 10 keeps the
  // map, 9 removes the faces behind the patch.
  BoxWall s;
  const PushedPixels px(s.world);
  Frame g = px.scattered;
  for (int r = 20; r < 23; ++r)
    for (int c = 30; c < 33; ++c) g.depth.at(c, r) = px.cluster.depth.at(c, r);
  double removed[2] = {-1, -1};
  for (int blob : {10, 9}) {
    MabdiParams np = adaptiveParams();
    np.removal.free_space_faces = false;  // the blob test alone (see FreeSpaceFacesNeedAllThreeVerticesSeenThrough)
    np.removal.erode_px = 0;
    np.removal.edge_guard_px = 0;
    np.removal.min_blob_px = blob;
    MabdiMapper m(np);
    m.integrate(px.f);
    const std::size_t faces = *m.stats().faces;
    const FrameResult r = m.integrate(g);
    removed[blob == 9] = counterOf(r, "faces_removed");
    if (blob == 10) {
      EXPECT_EQ(*m.stats().faces, faces);
    }
  }
  EXPECT_EQ(removed[0], 0.0);
  EXPECT_GT(removed[1], 0.0);
}


TEST(Adaptive, RemovalMemoryExpiresAfterItsFrames) {
  // One idle frame (the aside pose again) between the removal and the pose that sees the strip:
  // a memory of 2 frames still reaches it, a memory of 1 has expired (as if there were none).
  const Intrinsics K = test::smallCamera(64, 48);
  int left[3] = {0, 0, 0};
  for (int memory : {2, 1, 0}) {
    BoxWall s;
    MabdiParams p = adaptiveParams();
    p.removal.min_blob_px = 30;
    p.removal.memory_frames = memory;
    p.removal.free_space_faces = false;
    MabdiMapper m(p);
    m.integrate(renderFrame(s.world, K, kPoseMap, 0));
    s.world.setEnabled(s.box, false);
    s.world.commit();
    m.integrate(renderFrame(s.world, K, kPoseAside, 1));
    m.integrate(renderFrame(s.world, K, kPoseAside, 2));
    m.integrate(renderFrame(s.world, K, kPoseMap, 3));
    left[memory] = facesOnTheBox(m.extractMesh(), s);
  }
  EXPECT_GT(left[0], 20);          // no memory: the strip stays
  EXPECT_EQ(left[1], left[0]);     // expired: the same
  EXPECT_LE(5 * left[2], left[0]);  // remembered: at least 80% of it goes
}

TEST(Adaptive, GarbageCollectionKeepsLaterRemovalsExact) {
  // Box A before the wall; box B appears (its faces are the last of the map); A vanishes, then B.
  // Collecting garbage after every removal (gc_fraction 0.001) moves the last faces, B's, into
  // A's holes; B's removal must still take exactly the faces it takes without any collection
  // (gc_fraction 1), and leave the same mesh.
  const Intrinsics K = test::smallCamera(64, 48);
  constexpr int kFrames = 4;
  double faces[2][kFrames], removed[2][kFrames];
  int on_boxes[2] = {-1, -1}, boxes_before = 0;
  std::vector<std::array<float, 9>> kept;
  for (int gc : {0, 1}) {
    RayScene world;
    const Vec3d lo_a(-0.6, -0.3, -2.3), hi_a(-0.1, 0.3, -1.8), lo_b(0.1, -0.3, -2.3), hi_b(0.6, 0.3, -1.8);
    const auto a = world.addMesh(makeBox(hi_a - lo_a, 0.5 * (lo_a + hi_a)));
    const auto b = world.addMesh(makeBox(hi_b - lo_b, 0.5 * (lo_b + hi_b)));
    world.addMesh(makePlane(Vec3d(0, 0, -3.0), Vec3d::UnitZ(), 20, 20));
    world.commit();
    MabdiParams p = adaptiveParams();
    p.map.gc_fraction = gc ? 0.001 : 1.0;
    MabdiMapper m(p);
    const Isometry3d T = lookAt(Vec3d(0.05, 0.1, 0), Vec3d(0, 0, -2.5), Vec3d::UnitY());
    auto onBoxes = [&](const TriangleMesh& mesh) {
      int n = 0;
      for (const auto& t : mesh.triangles) {
        for (auto v : t) EXPECT_LT(v, mesh.numVertices());
        const Vec3d c = ((mesh.vertices_W[t[0]] + mesh.vertices_W[t[1]] + mesh.vertices_W[t[2]]) / 3.0f).cast<double>();
        n += distToBoxSurface(c, lo_a, hi_a) < 0.01 || distToBoxSurface(c, lo_b, hi_b) < 0.01;
      }
      return n;
    };
    world.setEnabled(b, false);
    world.commit();
    for (int k = 0; k < kFrames; ++k) {
      if (k == 1) world.setEnabled(b, true);
      if (k == 2) world.setEnabled(a, false);
      if (k == 3) world.setEnabled(b, false);
      world.commit();
      const FrameResult r = m.integrate(renderFrame(world, K, T, k));
      faces[gc][k] = static_cast<double>(*m.stats().faces);
      removed[gc][k] = counterOf(r, "faces_removed");
      if (k == 1) boxes_before = onBoxes(m.extractMesh());
    }
    const TriangleMesh mesh = m.extractMesh();
    EXPECT_EQ(static_cast<double>(mesh.numFaces()), faces[gc][kFrames - 1]);
    on_boxes[gc] = onBoxes(mesh);
    if (gc == 1) {
      EXPECT_EQ(trianglesByPosition(mesh), kept);  // the same triangles, in another order
    }
    kept = trianglesByPosition(mesh);
  }
  EXPECT_GT(boxes_before, 300);  // measured: 438
  EXPECT_GT(removed[0][2], 150.0);
  EXPECT_GT(removed[0][3], 150.0);
  for (int k = 0; k < kFrames; ++k) {
    EXPECT_EQ(faces[1][k], faces[0][k]) << "frame " << k;
    EXPECT_EQ(removed[1][k], removed[0][k]) << "frame " << k;
  }
  EXPECT_EQ(on_boxes[1], on_boxes[0]);
  EXPECT_LT(on_boxes[0] * 20, boxes_before);  // a few faces on the boxes' sides stay unseen
}

TEST(Adaptive, APatchRebuiltOnceHalfHiddenCastsExactlyItsRemainingFaces) {
  // Small patches (8 px): the first removal hides most of the box's patches (rebuilt over what
  // remains) and part of others (only hidden); the second takes the rest. After each, the map's
  // own rays must see exactly what a fresh BVH of its mesh sees, from a third pose.
  const Intrinsics K = test::smallCamera(64, 48);
  BoxWall s;
  MabdiParams p = adaptiveParams();
  p.removal.min_blob_px = 30;
  p.map.patch_px = 8;
  MabdiMapper m(p);
  m.integrate(renderFrame(s.world, K, kPoseMap, 0));
  s.world.setEnabled(s.box, false);
  s.world.commit();
  const Isometry3d T_check = lookAt(Vec3d(0.4, 0.2, 0.3), Vec3d(0, 0, -2.5), Vec3d::UnitY());
  double rebuilt = 0;
  for (const Isometry3d& T : {kPoseAside, kPoseMap}) {
    const FrameResult r = m.integrate(renderFrame(s.world, K, T, 1));
    EXPECT_GT(counterOf(r, "faces_removed"), 0.0);
    rebuilt += counterOf(r, "patches_rebuilt");
    DepthImage own;
    ASSERT_TRUE(m.renderExpected(K, T_check, own));
    RayScene fresh;
    fresh.addMesh(m.extractMesh());
    fresh.commit();
    RayHits h;
    fresh.render(K, T_check, h, false, true);
    std::size_t differ = 0, hits = 0;
    for (std::size_t i = 0; i < own.size(); ++i) {
      const float a = own.depth_m[i], b = h.depth.depth_m[i];
      hits += isValidDepth(b);
      differ += isValidDepth(a) != isValidDepth(b) || (isValidDepth(a) && std::abs(a - b) > 1e-5f);
    }
    EXPECT_GT(hits, 1000u);
    EXPECT_LE(differ, 3u);  // a ray along a shared edge may fall either way
  }
  EXPECT_GT(rebuilt, 0.0);  // measured: 3 patches
}

TEST(Adaptive, StaticSceneMatchesReference) {
  const Intrinsics K = test::smallCamera(64, 48);
  BoxWall s;
  MabdiMapper ref, ada(adaptiveParams());
  for (int k = 0; k < 4; ++k) {
    const Isometry3d T = lookAt(Vec3d(0.15 * k - 0.2, 0.1, 0), Vec3d(0, 0, -2.5), Vec3d::UnitY());
    const Frame f = renderFrame(s.world, K, T, k);
    ref.integrate(f);
    ada.integrate(f);
  }
  const double a = static_cast<double>(*ada.stats().faces), b = static_cast<double>(*ref.stats().faces);
  EXPECT_NEAR(a, b, 0.05 * b);
}

// ---- Band edges derived by hand from the z-buffer formula of MABDI.md --------------------------
// A plane mapped at E = 2 m, sensor range n = 0.8 m .. f = 4 m: d(z) = f/(f-n) (1 - n/z) = 1.25 -
// 1/z, so d(2) = 0.75 and a threshold of 0.01 puts the edges at d = 0.76 (z = 1 / 0.49 =
// 2.0408 m, behind) and d = 0.74 (z = 1 / 0.51 = 1.9608 m, in front). Metric, 0.01 D^2: D - 2 =
// 0.01 D^2 gives 2.04168 m behind and 2 - D = 0.01 D^2 gives 1.96152 m in front; unscaled, 2.01
// and 1.99 m. Each case is probed 1e-4 m inside and outside its edge.
namespace {
struct BandCase {
  const char* mode;
  bool scale_by_z2;
  double behind_m, front_m;
};
const BandCase kBandCases[] = {{"reference", true, 2.040816, 1.960784},
                               {"metric", true, 2.041685, 1.961524},
                               {"metric", false, 2.01, 1.99}};
}  // namespace

TEST(BandEdges, NovelPixelsAndTrianglesSwitchAtTheHandDerivedEdges) {
  const int W = 16, H = 12;
  const Intrinsics K = test::smallCamera(W, H);
  const DepthImage E(W, H, 2.0f);
  for (const BandCase& c : kBandCases) {
    ClassifyParams p;
    p.mode = c.mode;
    p.scale_by_z2 = c.scale_by_z2;
    const std::string what = std::string(c.mode) + (c.scale_by_z2 ? " z2" : "");
    for (double edge : {c.behind_m, c.front_m}) {
      const double out = edge > 2 ? 1 : -1;  // the direction away from the map
      const DepthImage inside(W, H, static_cast<float>(edge - out * 1e-4)), outside(W, H, static_cast<float>(edge + out * 1e-4));
      EXPECT_EQ(classify(inside, E, K, p).novel_pixels, 0u) << what << " edge " << edge;
      const ClassifyResult r = classify(outside, E, K, p);
      EXPECT_EQ(r.novel_pixels, static_cast<std::size_t>(W * H)) << what << " edge " << edge;
      EXPECT_EQ(triangulateGrid(outside, r.usable, K, Isometry3d::Identity()).numFaces(),
                static_cast<std::size_t>(2 * (W - 1) * (H - 1)))
          << what << " edge " << edge;
    }
  }
}

TEST(BandEdges, AdaptiveSetsSwitchAtTheZBufferEdges) {
  // D_s inside the band; beyond 2.0408 m the map's plane is in front of the measurement (D_r);
  // in front of 1.9608 m something new stands before it (D_n), meshed as 2 (w - 1)(h - 1).
  const int W = 16, H = 12;
  const Intrinsics K = test::smallCamera(W, H);
  const DepthImage E(W, H, 2.0f);
  AdaptiveParams p;
  p.min_blob_px = 1;
  p.removal_erode_px = 0;
  p.removal_edge_guard_px = 0;
  const std::size_t all = static_cast<std::size_t>(W * H);
  for (double z : {2.0407, 1.9609}) EXPECT_EQ(classifyAdaptive(DepthImage(W, H, static_cast<float>(z)), E, K, p).supporting, all) << z;
  EXPECT_EQ(classifyAdaptive(DepthImage(W, H, 2.0409f), E, K, p).removed, all);
  const DepthImage front(W, H, 1.9607f);
  const AdaptiveClassification n = classifyAdaptive(front, E, K, p);
  EXPECT_EQ(n.new_object, all);
  PixelMask usable;
  novelUsable(n, W, H, ClassifyParams{}, usable);
  EXPECT_EQ(triangulateGrid(front, usable, K, Isometry3d::Identity()).numFaces(), static_cast<std::size_t>(2 * (W - 1) * (H - 1)));
}

TEST(BandEdges, TheAdaptiveRaysEndWhereTheZBufferBandEnds) {
  // The rays of a pixel measured at 2 m stop at the band's far edge, d = 0.76: 2.0408 m (at 3 m:
  // 1 / (1/3 - 0.01) = 3.0928 m); a pixel without a measurement is free space as far as a
  // candidate could be, d = 1 - 0.01: 1 / 0.26 = 3.8462 m. Never short of the edge, and past it
  // by the documented slack only (x 1.0001 + 0.1 mm).
  const std::pair<float, double> cases[] = {{detail::bandEndMetric(2.0, 0.8, 4.0, 0.01), 1.0 / 0.49},
                                            {detail::bandEndMetric(3.0, 0.8, 4.0, 0.01), 1.0 / (1.0 / 3.0 - 0.01)},
                                            {detail::freeSpaceEndMetric(0.8, 4.0, 0.01), 1.0 / 0.26}};
  for (const auto& [got, edge] : cases) {
    EXPECT_GE(got, edge - 1e-6) << edge;
    EXPECT_LE(got, edge * 1.0001 + 1e-4 + 1e-6) << edge;
  }
}
