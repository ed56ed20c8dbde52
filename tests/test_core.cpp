#include <gtest/gtest.h>

#include <filesystem>

#include "core/errors.hpp"
#include "core/json_util.hpp"
#include "core/mesh.hpp"
#include "core/png_io.hpp"
#include "test_util.hpp"

using namespace mabdi;

TEST(Intrinsics, ReferenceCameraFromFov) {
  const Intrinsics K = Intrinsics::fromVerticalFov(640, 480, 60.0, 0.8, 4.0);
  EXPECT_NEAR(K.fx, 415.69219, 1e-4);
  EXPECT_NEAR(K.fy, 415.69219, 1e-4);
  EXPECT_DOUBLE_EQ(K.cx, 319.5);
  EXPECT_DOUBLE_EQ(K.cy, 239.5);
  EXPECT_NO_THROW(K.validate());
}

TEST(Intrinsics, ImpossibleValuesAreErrors) {
  Intrinsics K;
  K.fx = -1;
  try {
    K.validate("cam.json");
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("cam.json: field 'fx'"), std::string::npos) << e.what();
  }
  K = Intrinsics();
  K.max_depth_m = 0.5;
  EXPECT_THROW(K.validate(), ConfigError);
}

TEST(Mesh, PlyRoundTripKeepsCounts) {
  TriangleMesh m;
  m.vertices_W = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 1, 0}};
  m.triangles = {{0, 1, 2}, {1, 3, 2}};
  const std::string dir = test::tempDir("ply");
  const std::string path = dir + "/m.ply";
  writePlyBinary(m, path);
  EXPECT_FALSE(std::filesystem::exists(path + ".tmp"));
  const TriangleMesh r = readMeshFile(path);
  EXPECT_EQ(r.numVertices(), 4u);
  EXPECT_EQ(r.numFaces(), 2u);
  EXPECT_FLOAT_EQ(r.vertices_W[3].x(), 1.0f);
}

TEST(Mesh, MissingAndCorruptFilesAreIoErrors) {
  const std::string dir = test::tempDir("corrupt");
  EXPECT_THROW(readMeshFile(dir + "/nope.ply"), IoError);
  test::writeText(dir + "/bad.ply", "ply\nformat ascii 1.0\nelement vertex 3\nthis is not a ply\n");
  try {
    readMeshFile(dir + "/bad.ply");
    FAIL();
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("bad.ply"), std::string::npos);
  }
}

TEST(Png, Depth16RoundTripAndRejects8Bit) {
  const std::string dir = test::tempDir("png");
  Gray16Image img;
  img.width_px = 5;
  img.height_px = 3;
  for (int i = 0; i < 15; ++i) img.pixels.push_back(static_cast<std::uint16_t>(i * 4000));
  writePng16(dir + "/d.png", img);
  const Gray16Image r = readPng16(dir + "/d.png");
  EXPECT_EQ(r.width_px, 5);
  EXPECT_EQ(r.pixels, img.pixels);
  writePngRgb8(dir + "/c.png", 2, 2, std::vector<std::uint8_t>(12, 7));
  try {
    readPng16(dir + "/c.png");
    FAIL();
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("expected a 16-bit"), std::string::npos) << e.what();
  }
}

namespace {
struct DemoParams {
  double size_m = 1.0;
  int count = 3;
  bool flag = false;
  std::string mode = "a";
  template <class V>
  void forEachField(V&& v) {
    v("size_m", size_m);
    v("count", count);
    v("flag", flag);
    v("mode", mode);
  }
};
}  // namespace

TEST(Params, JsonInAndOutWithStrictKeys) {
  DemoParams p;
  paramsFromJson(p, json{{"size_m", 2.5}, {"count", 7}}, "demo");
  EXPECT_DOUBLE_EQ(p.size_m, 2.5);
  EXPECT_EQ(p.count, 7);
  EXPECT_EQ(paramsToJson(p)["mode"], "a");
  try {
    paramsFromJson(p, json{{"sizee", 1}}, "suite.json: methods.demo");
    FAIL();
  } catch (const ConfigError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("sizee"), std::string::npos);
    EXPECT_NE(m.find("size_m, count, flag, mode"), std::string::npos) << m;
  }
  EXPECT_THROW(paramsFromJson(p, json{{"count", 1.5}}, "demo"), ConfigError);
  EXPECT_THROW(paramsFromJson(p, json{{"flag", "yes"}}, "demo"), ConfigError);
}

TEST(Json, SyntaxErrorNamesTheFile) {
  const std::string dir = test::tempDir("json");
  test::writeText(dir + "/s.json", "{ \"a\": ");
  try {
    readJsonFile(dir + "/s.json");
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("s.json"), std::string::npos);
  }
}
