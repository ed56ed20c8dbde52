// MABDI as a front end: the `filtered` wrapper over the other methods.
#include <gtest/gtest.h>

#include "core/errors.hpp"
#include "harness/config/registry.hpp"
#include "mabdi/front_end.hpp"
#include "scene/primitives.hpp"
#include "sensor/depth_sensor.hpp"
#include "sensor/ray_scene.hpp"
#include "test_util.hpp"

using namespace mabdi;

namespace {

Frame render(const RayScene& scene, const Intrinsics& K, const Isometry3d& T, int index) {
  DepthSensor sensor(scene, K, NoiseParams{}, 1);
  return sensor.capture(index, {index / 30.0, T});
}

double counter(const FrameResult& r, const std::string& name) {
  for (const auto& c : r.counters)
    if (c.first == name) return c.second;
  return -1;
}

std::string makeError(const json& params) {
  try {
    makeMapper("filtered", params, "s.json");
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST(FrontEnd, AFrameIdenticalToTheLastPassesNoPixel) {
  // Frame 0 sees the wall with a wider field of view, so that the map's own boundary lies outside
  // the later frames' view (and finer, so that the TSDF's 1 cm surface has no gaps between its
  // rays); frames 1 and 2 are identical and pass nothing.
  const Intrinsics K = test::smallCamera(64, 48), K_wide = test::smallCamera(256, 192, 100.0);
  const Isometry3d T = test::lookingDownMinusZ(Vec3d::Zero());
  RayScene world;
  world.addMesh(makePlane(Vec3d(0, 0, -2.0), Vec3d::UnitZ(), 20, 20));
  world.commit();
  const Frame wide = render(world, K_wide, T, 0), f = render(world, K, T, 1);
  for (const char* inner : {"append", "mabdi", "tsdf"}) {
    json p = {{"inner", inner}};
    if (std::string(inner) == "tsdf") p["inner_params"] = {{"extract_every", 1}};
    auto m = makeMapper("filtered", p);
    EXPECT_GT(counter(m->integrate(wide), "pixels_passed"), 0.9 * K_wide.numPixels()) << inner;
    for (int k = 1; k <= 2; ++k) {
      const FrameResult r = m->integrate(f);
      EXPECT_EQ(counter(r, "pixels_passed"), 0.0) << inner << " frame " << k;
      EXPECT_EQ(counter(r, "pixels_dropped"), static_cast<double>(f.depth.countValid())) << inner;
      EXPECT_EQ(counter(r, "expected_from_mesh"), 0.0) << inner;  // every method renders its own map
    }
  }
}

TEST(FrontEnd, FromItsOwnPoseTheMapMissesOnlyAtItsBoundary) {
  // The same frame twice from the same pose: the rays through the map's boundary vertices miss on
  // one side (Embree's watertight test gives a boundary edge to one triangle side only), so those
  // pixels, and only those, are novel again. MABDI itself re-adds them the same way.
  const Intrinsics K = test::smallCamera(64, 48);
  const Isometry3d T = test::lookingDownMinusZ(Vec3d::Zero());
  RayScene world;
  world.addMesh(makePlane(Vec3d(0, 0, -2.0), Vec3d::UnitZ(), 20, 20));
  world.commit();
  const Frame f = render(world, K, T, 0);
  auto m = makeMapper("filtered", {{"inner", "append"}, {"pass", "novel"}});
  m->integrate(f);
  DepthImage E;
  ASSERT_TRUE(m->renderExpected(K, T, E));
  std::size_t misses = 0;
  for (std::size_t i = 0; i < E.size(); ++i) misses += !isValidDepth(E.depth_m[i]);
  EXPECT_LT(misses, 0.05 * K.numPixels());
  EXPECT_EQ(counter(m->integrate(f), "pixels_passed"), static_cast<double>(misses));
}

TEST(FrontEnd, ANewBoxInFrontOfAKnownPlanePassesExactlyTheBoxPixels) {
  const Intrinsics K = test::smallCamera(64, 48), K_wide = test::smallCamera(64, 48, 100.0);
  const Isometry3d T = test::lookingDownMinusZ(Vec3d::Zero());
  RayScene world;
  world.addMesh(makePlane(Vec3d(0, 0, -3.0), Vec3d::UnitZ(), 20, 20));
  const std::uint32_t box = world.addMesh(makeBox(Vec3d(0.6, 0.6, 0.6), Vec3d(0, 0, -2.0)));
  world.setEnabled(box, false);
  world.commit();
  auto m = makeMapper("filtered", {{"inner", "append"}, {"pass", "novel"}});
  m->integrate(render(world, K_wide, T, 0));
  world.setEnabled(box, true);
  world.commit();
  RayScene box_only;
  box_only.addMesh(makeBox(Vec3d(0.6, 0.6, 0.6), Vec3d(0, 0, -2.0)));
  box_only.commit();
  const Frame box_frame = render(box_only, K, T, 1);
  ASSERT_GT(box_frame.depth.countValid(), 100u);
  const FrameResult r = m->integrate(render(world, K, T, 1));
  EXPECT_EQ(counter(r, "pixels_passed"), static_cast<double>(box_frame.depth.countValid()));
  // The mask the inner method is given: the box's pixels with their depth, nothing else.
  PixelMask pass(K.numPixels(), 0);
  for (std::size_t i = 0; i < pass.size(); ++i) pass[i] = isValidDepth(box_frame.depth.depth_m[i]);
  Frame out;
  const Frame both = render(world, K, T, 1);
  EXPECT_EQ(detail::maskFrame(both, pass, out), box_frame.depth.countValid());
  for (std::size_t i = 0; i < pass.size(); ++i)
    EXPECT_EQ(out.depth.depth_m[i], pass[i] ? both.depth.depth_m[i] : kInvalidDepth);
}

TEST(FrontEnd, OverAppendItAddsWhatMabdiAdds) {
  // The wrapper against the method it wraps: a box in front of a wall from three poses.
  const Intrinsics K = test::smallCamera(64, 48);
  RayScene world;
  world.addMesh(makePlane(Vec3d(0, 0, -3.0), Vec3d::UnitZ(), 20, 20));
  world.addMesh(makeBox(Vec3d(0.6, 0.6, 0.6), Vec3d(0, 0, -2.0)));
  world.commit();
  auto mabdi = makeMapper("mabdi", {{"units", "zbuffer"}});
  auto filtered = makeMapper("filtered", {{"inner", "append"}});
  for (int k = 0; k < 3; ++k) {
    const Frame f = render(world, K, lookAt(Vec3d(0.3 * k, 0.1 * k, 0), Vec3d(0, 0, -2.0), Vec3d::UnitY()), k);
    mabdi->integrate(f);
    filtered->integrate(f);
    const double a = static_cast<double>(*mabdi->stats().faces), b = static_cast<double>(*filtered->stats().faces);
    EXPECT_NEAR(b, a, 0.01 * a) << "frame " << k;
  }
}

TEST(FrontEnd, ItsParametersAreValidatedLikeEveryMethods) {
  EXPECT_NE(makeError({{"inner", "nope"}}).find("one of: mabdi, append, tsdf"), std::string::npos);
  EXPECT_NE(makeError({{"inner", "filtered"}}).find("inner"), std::string::npos);
  std::string e = makeError({{"thresh", 1}});
  EXPECT_NE(e.find("thresh"), std::string::npos) << e;
  EXPECT_NE(e.find("classify.threshold_zbuf"), std::string::npos) << e;  // the list of valid ones
  e = makeError({{"inner", "tsdf"}, {"inner_params", {{"voxel_size", 0.01}}}});
  EXPECT_NE(e.find("inner_params"), std::string::npos) << e;
  EXPECT_NE(e.find("voxel_size"), std::string::npos) << e;
  EXPECT_NE(makeError({{"pass", "all"}}).find("pass"), std::string::npos);
  EXPECT_NE(makeError({{"inner_params", 3}}).find("inner_params"), std::string::npos);
  EXPECT_NE(makeError({{"classify.threshold_zbuf", -1}}).find("classify.threshold_zbuf"), std::string::npos);
  // The flat names before the grouping are refused with their new ones, as MABDI's are.
  EXPECT_NE(makeError({{"classify_zbuf", 0.02}}).find("its new name: classify.threshold_zbuf"), std::string::npos);
  EXPECT_NE(makeError({{"mode", "metric"}}).find("its new name: units"), std::string::npos);
  EXPECT_NE(makeError({{"units", "reference"}}).find("\"zbuffer\" or \"metric\""), std::string::npos);
  EXPECT_EQ(makeError({{"inner", "tsdf"}, {"inner_params", {{"voxel_size_m", 0.02}}}}), "");
  // Dropped pixels are invalid, not free space: an inner method that carves misses is refused.
  e = makeError({{"inner", "tsdf"}, {"inner_params", {{"space_carving", true}, {"carve_misses", true}}}});
  EXPECT_NE(e.find("carve_misses"), std::string::npos) << e;
  e = makeError({{"inner", "mabdi"}, {"inner_params", {{"removal.method", "immediate"}, {"classify.miss_is_free_space", true}}}});
  EXPECT_NE(e.find("classify.miss_is_free_space"), std::string::npos) << e;
  const json d = defaultParams("filtered");
  EXPECT_EQ(d["inner"], "append");
  EXPECT_TRUE(d["inner_params"].is_object());
}
