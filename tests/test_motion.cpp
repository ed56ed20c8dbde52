// Moving objects, the static sensor, and the scene-truth figures (stale faces, missing surface).
#include <gtest/gtest.h>

#include <filesystem>

#include "core/errors.hpp"
#include "harness/run/runner.hpp"
#include "harness/figures/scene_truth.hpp"
#include "harness/config/suite.hpp"
#include "scene/primitives.hpp"
#include "scene/scene.hpp"
#include "test_util.hpp"

using namespace mabdi;

namespace {

// A 0.2 m cube (object frame centred on 0) on a keyframed path, seen by a static sensor at
// (0, 0, 3) looking at the origin (along world -z), 320x240, no floor.
std::string cubeScene(const std::string& motion, int frames) {
  return std::string(R"({"name": "cube", "objects": [{"name": "cube", "box": {"size_m": [0.2, 0.2, 0.2]}}],
    "motions": [{"object": "cube", )") + motion + R"(}],
    "sensor": {"width_px": 320, "height_px": 240, "vfov_deg": 60, "min_depth_m": 0.5, "max_depth_m": 5},
    "trajectory": {"type": "static", "eye_m": [0, 0, 3], "look_at_m": [0, 0, 0]}, "frames": )" +
         std::to_string(frames) + "}";
}

SceneSpec parse(const std::string& text) { return parseScene(json::parse(text), "test.json"); }

std::string sceneError(const std::string& text) {
  try {
    parse(text);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

// The pixel (col, row) where a world point projects.
std::pair<int, int> project(const Intrinsics& K, const Isometry3d& T_W_C, const Vec3d& p_W) {
  const Vec3d c = T_W_C.inverse() * p_W;
  return {static_cast<int>(std::floor(K.fx * c.x() / c.z() + K.cx)), static_cast<int>(std::floor(K.fy * c.y() / c.z() + K.cy))};
}

}  // namespace

TEST(Motion, ABoxOnALineIsRenderedWhereItsKeyframesSay) {
  const SceneSpec s = parse(cubeScene(R"("keyframes": [{"frame": 0, "position_m": [-0.5, 0, 0]},
                                                        {"frame": 10, "position_m": [0.5, 0, 0]}])", 11));
  SimScene sim(s, 11);
  const auto poses = s.poses(11);
  RayHits hits;
  for (int k = 0; k < 11; ++k) {
    sim.setFrame(k);
    const double x = -0.5 + 0.1 * k;
    sim.rays().render(s.K, poses[k].T_W_C, hits, false, true);
    // The front face (z = 0.1) at the cube's centre is 2.9 m away; 5 cm beyond either side is empty.
    for (double dx : {0.0, -0.07, 0.07}) {
      const auto [c, r] = project(s.K, poses[k].T_W_C, Vec3d(x + dx, 0.01, 0.1));
      EXPECT_NEAR(hits.depth.at(c, r), 2.9, 1e-4) << "frame " << k << " dx " << dx;
    }
    for (double dx : {-0.15, 0.15}) {
      const auto [c, r] = project(s.K, poses[k].T_W_C, Vec3d(x + dx, 0.01, 0.1));
      EXPECT_FALSE(isValidDepth(hits.depth.at(c, r))) << "frame " << k << " dx " << dx;
    }
  }
  const auto spans = sim.motionSpans();
  ASSERT_EQ(spans.size(), 1u);
  EXPECT_EQ(spans[0].first_frame, 1);
  EXPECT_EQ(spans[0].last_frame, 10);
  // The truth surface moves with it.
  EXPECT_NEAR(sim.surfaceAt(10).bounds().min_W.x(), 0.4, 1e-6);
}

TEST(Motion, KeyframesSlerpAndTheShorthands) {
  SceneSpec s = parse(cubeScene(R"("keyframes": [{"frame": 2, "position_m": [0, 0, 0], "rotate_deg": [0, 0, 0]},
                                                  {"frame": 6, "position_m": [1, 0, 0], "quat_xyzw": [0, 0.7071068, 0, 0.7071068]}])", 8));
  const ObjectMotion& m = s.motions[0];
  EXPECT_LT((m.poseAt(0, 8).translation()).norm(), 1e-12);  // held before the first keyframe
  const Isometry3d mid = m.poseAt(4, 8);
  EXPECT_NEAR(mid.translation().x(), 0.5, 1e-12);
  EXPECT_NEAR(Eigen::AngleAxisd(mid.linear()).angle(), M_PI / 4, 1e-6);  // half of 90 degrees about y
  EXPECT_NEAR(Eigen::AngleAxisd(m.poseAt(7, 8).linear()).angle(), M_PI / 2, 1e-6);  // held after the last
  s = parse(cubeScene(R"("line": {"from_m": [0, 0, 0], "to_m": [0, 0, -1], "fractions": [0, 0.5]})", 10));
  EXPECT_NEAR(s.motions[0].poseAt(4, 10).translation().z(), -1.0, 1e-12);  // fraction 0.5 of 10: frame 4
  EXPECT_NEAR(s.motions[0].poseAt(2, 10).translation().z(), -0.5, 1e-12);  // fraction 0: frame 0 (not -1)
  s = parse(cubeScene(R"("circle": {"center_m": [0, 0, 0], "radius_m": 0.5, "frames": [0, 4], "spin": true})", 5));
  EXPECT_LT((s.motions[0].poseAt(0, 5).translation() - Vec3d(0.5, 0, 0)).norm(), 1e-12);
  EXPECT_LT((s.motions[0].poseAt(1, 5).translation() - Vec3d(0, 0, -0.5)).norm(), 1e-12);  // a quarter turn about +y
  EXPECT_NEAR(Eigen::AngleAxisd(s.motions[0].poseAt(2, 5).linear()).angle(), M_PI, 1e-6);
}

TEST(Motion, BadMotionsNameTheFieldAndTheExpectedForm) {
  std::string e = sceneError(cubeScene(R"("keyframes": [{"frame": 5, "position_m": [0, 0, 0]}, {"frame": 3, "position_m": [1, 0, 0]}])", 8));
  EXPECT_NE(e.find("motions[0].keyframes[1].frame"), std::string::npos) << e;
  EXPECT_NE(e.find("increasing"), std::string::npos) << e;
  e = sceneError(cubeScene(R"("keyframes": [{"frame": 0, "position_m": [0, 0, 0], "quat_xyzw": [0, 0, 0, 2]}])", 8));
  EXPECT_NE(e.find("quat_xyzw"), std::string::npos) << e;
  EXPECT_NE(e.find("unit quaternion"), std::string::npos) << e;
  e = sceneError(R"({"objects": [{"name": "a", "box": {"size_m": [1, 1, 1]}}],
                     "motions": [{"object": "b", "line": {"from_m": [0,0,0], "to_m": [1,0,0], "frames": [0, 2]}}]})");
  EXPECT_NE(e.find("motions[0].object"), std::string::npos) << e;
  EXPECT_NE(e.find("'b' is not one"), std::string::npos) << e;
  e = sceneError(R"({"objects": [{"name": "a", "box": {"size_m": [1, 1, 1]}, "translate_m": [1, 0, 0]}],
                     "motions": [{"object": "a", "line": {"from_m": [0,0,0], "to_m": [1,0,0], "frames": [0, 2]}}]})");
  EXPECT_NE(e.find("translate_m"), std::string::npos) << e;
  e = sceneError(cubeScene(R"("line": {"from_m": [0,0,0], "to_m": [1,0,0], "frames": [3, 3]})", 8));
  EXPECT_NE(e.find("first < last"), std::string::npos) << e;
  e = sceneError(cubeScene(R"("wobble": {})", 8));
  EXPECT_NE(e.find("wobble"), std::string::npos) << e;
}

TEST(Motion, AStaticTrajectoryGivesIdenticalPoses) {
  const SceneSpec s = parse(cubeScene(R"("keyframes": [{"frame": 0, "position_m": [0, 0, 0]}])", 6));
  const auto poses = s.poses(6);
  ASSERT_EQ(poses.size(), 6u);
  for (const auto& p : poses) EXPECT_TRUE(p.T_W_C.matrix() == poses[0].T_W_C.matrix());
  EXPECT_LT((poses[0].T_W_C.translation() - Vec3d(0, 0, 3)).norm(), 1e-12);
  EXPECT_LT((poses[0].T_W_C.linear().col(2) - Vec3d(0, 0, -1)).norm(), 1e-12);  // looking at the origin
  EXPECT_NE(sceneError(R"({"objects": [{"name": "a", "box": {"size_m": [1, 1, 1]}}],
                           "trajectory": {"type": "static", "eye_m": [0, 0, 3], "look_at_m": [0, 0, 3]}})").find("look_at_m"),
            std::string::npos);
}

TEST(SceneTruth, SamplesOfATriangleCarryItsWholeArea) {
  std::vector<Vec3f> pts;
  std::vector<float> areas;
  detail::sampleTriangle(Vec3f(0, 0, 0), Vec3f(10, 0, 0), Vec3f(0, 0.1f, 0), 0.02f, pts, areas);
  double sum = 0;
  for (float a : areas) sum += a;
  EXPECT_NEAR(sum, 0.5, 1e-5);
  // A thin 10 m triangle: longest-edge bisection gives about 17 pieces per (2 cm)^2 here (its
  // pieces near the tip stay thin), where 500^2 equal pieces of the whole would be 200 per (2 cm)^2.
  EXPECT_LT(pts.size(), 20 * 0.5 / (0.02 * 0.02));
  EXPECT_GT(pts.size(), 0.5 / (0.02 * 0.02));
  for (const auto& p : pts) EXPECT_TRUE(p.x() >= 0 && p.y() >= 0 && p.x() / 10 + p.y() / 0.1f <= 1.0001f);
}

TEST(SceneTruth, StaleFacesAndMissingSurfaceAreExactForACubeThatJumpsByItsWidth) {
  // The cube is at x = 0 in frame 0 and at x = 0.2 from frame 1. The map is the cube where it was.
  const SceneSpec s = parse(cubeScene(R"("keyframes": [{"frame": 0, "position_m": [0, 0, 0]},
                                                        {"frame": 1, "position_m": [0.2, 0, 0]}])", 2));
  const auto poses = s.poses(2);
  const TriangleMesh map = makeBox(Vec3d(0.2, 0.2, 0.2), Vec3d::Zero());
  SceneTruthParams p;
  p.distance_m = 1e-3;  // no sample lies within 1 mm of the old cube unless it is on its surface
  SceneTruth truth(s, 2, p);
  truth.setFrame(0);
  truth.observe(s.K, poses[0].T_W_C);
  SceneTruthFigures f = truth.measure(map);
  // Frame 0: only the front face (0.04 m^2) is in sight; the map covers it; nothing is stale.
  EXPECT_EQ(f.stale_faces, 0);
  EXPECT_EQ(f.moving_faces, 12);
  EXPECT_NEAR(f.visible_area_m2, 0.04, 1e-6);
  EXPECT_NEAR(f.moving_visible_area_m2, 0.04, 1e-6);
  EXPECT_NEAR(f.missing_area_m2, 0.0, 1e-9);
  truth.setFrame(1);
  f = truth.measure(map);
  // Moved, and not yet seen where it is now: nothing visible so far.
  EXPECT_NEAR(f.visible_area_m2, 0.0, 1e-9);
  truth.observe(s.K, poses[1].T_W_C);
  f = truth.measure(map);
  // Frame 1: the old cube's +x face (2 triangles) lies on the new cube's -x face; its other 10 are
  // stale. The new front face (0.04) and the -x face, now in sight at a grazing angle (0.04), are
  // seen; the -x face is covered by the old +x face, the front face is missing.
  EXPECT_EQ(f.stale_faces, 10);
  EXPECT_EQ(f.stale_faces_in_view, 10);  // the true scene (the new cube) hides none of them
  EXPECT_EQ(f.moving_faces, 2);
  EXPECT_EQ(f.faces_tested, 12u);
  EXPECT_NEAR(f.visible_area_m2, 0.08, 1e-6);
  EXPECT_NEAR(f.missing_area_m2, 0.04, 1e-6);
  EXPECT_NEAR(f.moving_missing_area_m2, 0.04, 1e-6);
  // An empty map misses everything seen.
  EXPECT_NEAR(truth.measure(TriangleMesh()).missing_area_m2, 0.08, 1e-6);
}

TEST(SceneTruth, ASuiteReportsTheFiguresAndTheMotion) {
  const std::string dir = test::tempDir("motion_suite");
  test::writeText(dir + "/cube.json", cubeScene(R"("line": {"from_m": [-0.3, 0, 0], "to_m": [0.3, 0, 0], "frames": [1, 5]})", 7));
  test::writeText(dir + "/suite.json", R"({"name": "m", "methods": {"mabdi_adaptive": {"method": "mabdi", "removal.method": "immediate",
      "classify.miss_is_free_space": true}, "append": {}},
      "runs": [{"name": "slide", "scene": "cube.json", "noise": "none", "stale_faces": true, "missing_surface": true,
                "quality": {"enabled": false}}]})");
  const SuiteSpec suite = loadSuite(dir + "/suite.json");
  RunOptions o;
  o.out_dir = dir + "/out";
  o.plots = false;
  ASSERT_EQ(runSuite(suite, o), 0);
  const json rep = readJsonFile(dir + "/out/slide/report.json");
  ASSERT_EQ(rep["run"]["motions"].size(), 1u);
  EXPECT_EQ(rep["run"]["motions"][0]["first_frame"], 2);
  EXPECT_EQ(rep["run"]["motions"][0]["last_frame"], 5);
  for (const char* m : {"mabdi_adaptive", "append"}) {
    const json& frames = rep["methods"][m]["frames"];
    ASSERT_EQ(frames.size(), 7u);
    for (const char* k : {"stale_faces", "moving_faces", "missing_area_m2", "visible_area_m2", "moving_missing_area_m2"})
      EXPECT_TRUE(frames.back().contains(k)) << m << " " << k;
    const json& d = rep["methods"][m]["summary"]["dynamics"];
    EXPECT_EQ(d["motion_frames"], 2);  // frames 4 and 5: from the third frame of motion on
  }
  // Append keeps every old cube: its stale faces grow with the motion; adaptive MABDI removes them.
  const json& app = rep["methods"]["append"]["frames"];
  EXPECT_GT(app[5]["stale_faces"].get<double>(), app[1]["stale_faces"].get<double>());
  EXPECT_LT(rep["methods"]["mabdi_adaptive"]["frames"][5]["stale_faces"].get<double>(), app[5]["stale_faces"].get<double>());
}

TEST(SceneTruth, BadMissingSurfaceSettingsNameTheField) {
  const std::string dir = test::tempDir("motion_bad");
  test::writeText(dir + "/cube.json", cubeScene(R"("line": {"from_m": [0, 0, 0], "to_m": [0.3, 0, 0], "frames": [0, 2]})", 3));
  auto error = [&](const std::string& ms) {
    test::writeText(dir + "/suite.json", R"({"methods": {"append": {}}, "runs": [{"name": "r", "scene": "cube.json", "missing_surface": )" +
                                             ms + "}]}");
    try {
      loadSuite(dir + "/suite.json");
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  std::string e = error(R"({"spacing_m": 0})");
  EXPECT_NE(e.find("runs[0].missing_surface.spacing_m"), std::string::npos) << e;
  EXPECT_NE(e.find("[0.002, 1]"), std::string::npos) << e;
  e = error(R"({"max_samples": 5})");
  EXPECT_NE(e.find("max_samples"), std::string::npos) << e;
  e = error(R"({"distance": 0.01})");
  EXPECT_NE(e.find("distance"), std::string::npos) << e;
  EXPECT_EQ(error("true"), "");
}
