#include <gtest/gtest.h>

#include <filesystem>

#include "core/errors.hpp"
#include "scene/scene.hpp"
#include "test_util.hpp"

using namespace mabdi;
namespace fs = std::filesystem;

namespace {
// Parses `text` as a scene file in a temp folder; returns the error message or "".
std::string sceneError(const std::string& text, const std::string& extra_file = "", const std::string& extra = "") {
  const std::string dir = test::tempDir("scene");
  if (!extra_file.empty()) test::writeText(dir + "/" + extra_file, extra);
  test::writeText(dir + "/s.json", text);
  try {
    loadScene(dir + "/s.json");
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}
const char* kBox = R"({"name": "b", "box": {"size_m": [1, 1, 1], "center_m": [0, 0.5, 0]}})";
std::string withObjects(const std::string& objs, const std::string& more = "") {
  return std::string("{\"name\": \"t\", \"objects\": [") + objs + "]" + more + "}";
}
}  // namespace

TEST(Scene, BuiltinScenesLoad) {
  const SceneSpec table = loadScene("table");
  EXPECT_EQ(table.objects.size(), 8u);
  EXPECT_EQ(table.frames, 30);
  const Aabb b = table.boundsWithoutFloor();
  EXPECT_NEAR(b.max_W.x() - b.min_W.x(), 1.0, 1e-6);
  EXPECT_NEAR(b.max_W.z() - b.min_W.z(), 0.75, 1e-6);
  const SceneSpec bunnies = loadScene("bunnies_dynamic");
  ASSERT_EQ(bunnies.objects.size(), 4u);
  EXPECT_EQ(bunnies.objects[1].mesh_W.numFaces(), 69451u);
  EXPECT_NEAR(bunnies.objects[2].mesh_W.bounds().min_W.y(), 0.33 - 0.2, 0.01);
  // The middle bunny appears at round(n/2) - 1.
  const int mid = bunnies.objectIndex("bunny_middle");
  EXPECT_FALSE(bunnies.present(mid, 23, 50));
  EXPECT_TRUE(bunnies.present(mid, 24, 50));
  EXPECT_TRUE(bunnies.present(1, 0, 50));
}

TEST(Scene, TableHelixRadiiFollowTheReference) {
  const SceneSpec table = loadScene("table");
  const auto poses = table.poses(30);
  // rx = (1 + 3 + 1)/2 = 2.5, rz = (0.75 + 3 + 0.5)/2 = 2.125; frame 0 sits at (0, 0.75, rz).
  EXPECT_LT((poses[0].T_W_C.translation() - Vec3d(0, 0.75, 2.125)).norm(), 1e-9);
  EXPECT_LT((poses[29].T_W_C.translation() - Vec3d(0, 1.5, 2.125)).norm(), 1e-9);
}

TEST(Scene, DynamicEventsToggleObjectsInTheSimulator) {
  const SceneSpec s = loadScene("bunnies_dynamic");
  SimScene sim(s, 50);
  sim.setFrame(0);
  EXPECT_FALSE(sim.rays().isEnabled(2));
  sim.setFrame(30);
  EXPECT_TRUE(sim.rays().isEnabled(2));
  EXPECT_EQ(sim.eventFrames(), std::vector<int>{24});
  EXPECT_EQ(sim.surfaceAt(0).numFaces() + 69451u, sim.surfaceAt(30).numFaces());
}

TEST(Scene, UnknownKeyListsAllowedKeys) {
  const std::string e = sceneError(withObjects(kBox, ", \"colour\": 3"));
  EXPECT_NE(e.find("s.json"), std::string::npos) << e;
  EXPECT_NE(e.find("'colour'"), std::string::npos) << e;
  EXPECT_NE(e.find("one of: name, description, objects"), std::string::npos) << e;
}

TEST(Scene, WrongTypeNamesFieldAndExpectedForm) {
  const std::string e = sceneError(withObjects(R"({"name": "b", "box": {"size_m": "big"}})"));
  EXPECT_NE(e.find("objects[0].box.size_m"), std::string::npos) << e;
  EXPECT_NE(e.find("three numbers"), std::string::npos) << e;
}

TEST(Scene, NegativeSizeIsRejected) {
  const std::string e = sceneError(withObjects(R"({"name": "b", "box": {"size_m": [1, -1, 1]}})"));
  EXPECT_NE(e.find("objects[0].box.size_m"), std::string::npos) << e;
  EXPECT_NE(e.find("positive"), std::string::npos) << e;
}

TEST(Scene, ZeroFramesIsRejected) {
  const std::string e = sceneError(withObjects(kBox, ", \"frames\": 0"));
  EXPECT_NE(e.find("'frames'"), std::string::npos) << e;
  EXPECT_NE(e.find("positive"), std::string::npos) << e;
}

TEST(Scene, FacetCountOutOfRangeIsRejected) {
  const std::string e = sceneError(withObjects(R"({"name": "c", "cylinder": {"radius_m": 0.1, "height_m": 1, "facets": 2}})"));
  EXPECT_NE(e.find("objects[0].cylinder.facets"), std::string::npos) << e;
  EXPECT_NE(e.find("[3, 4096]"), std::string::npos) << e;
}

TEST(Scene, MissingMeshFileNamesSceneFieldAndPath) {
  const std::string e = sceneError(withObjects(R"({"name": "m", "mesh": {"file": "nothere.ply"}})"));
  EXPECT_NE(e.find("s.json"), std::string::npos) << e;
  EXPECT_NE(e.find("objects[0].mesh.file"), std::string::npos) << e;
  EXPECT_NE(e.find("nothere.ply"), std::string::npos) << e;
  EXPECT_NE(e.find("not found"), std::string::npos) << e;
}

TEST(Scene, CorruptMeshFileIsAnError) {
  const std::string e = sceneError(withObjects(R"({"name": "m", "mesh": {"file": "bad.ply"}})"), "bad.ply", "garbage\n");
  EXPECT_NE(e.find("bad.ply"), std::string::npos) << e;
  EXPECT_NE(e.find("expected a valid PLY"), std::string::npos) << e;
}

TEST(Scene, UnknownObjectInEventAndBadSyntax) {
  std::string e = sceneError(withObjects(kBox, R"(, "events": [{"object": "ghost", "action": "appear", "frame": 3}])"));
  EXPECT_NE(e.find("events[0].object"), std::string::npos) << e;
  e = sceneError("{ not json");
  EXPECT_NE(e.find("not valid JSON"), std::string::npos) << e;
  e = sceneError(withObjects(R"({"name": "b", "box": {"size_m": [1, 1, 1]}, "sphere": {}})"));
  EXPECT_NE(e.find("'objects[0].sphere'"), std::string::npos) << e;
}

TEST(Scene, UnknownBuiltinListsTheShippedScenes) {
  try {
    loadScene("no_such_scene");
    FAIL();
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("bunnies, bunnies_dynamic"), std::string::npos) << e.what();
  }
}
