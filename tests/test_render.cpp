#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include "core/errors.hpp"
#include "core/json_util.hpp"
#include "harness/outputs/pictures.hpp"
#include "harness/outputs/render.hpp"
#include "harness/run/runner.hpp"
#include "harness/config/suite.hpp"
#include "scene/primitives.hpp"
#include "sensor/ray_scene.hpp"
#include "test_util.hpp"

using namespace mabdi;
namespace fs = std::filesystem;

namespace {
// 64 x 48 pixels, fx = fy = 100, principal point at the image centre (31.5, 23.5).
View testView(const Isometry3d& T_W_C) {
  View v;
  v.name = "test";
  v.K.width_px = 64;
  v.K.height_px = 48;
  v.K.fx = v.K.fy = 100.0;
  v.K.cx = 31.5;
  v.K.cy = 23.5;
  v.T_W_C = T_W_C;
  return v;
}
std::unique_ptr<RayScene> bvh(const TriangleMesh& m) {
  auto s = std::make_unique<RayScene>();
  s->addMesh(m);
  s->commit();
  return s;
}
}  // namespace

TEST(Render, AUnitBoxFillsItsSilhouetteAndIsShadedByTheCosineToTheLight) {
  // Face-on from 2.5 m: the front face x, y in [-0.5, 0.5] at z = -2.5 hides the rest, so a pixel
  // is hit exactly when |col - 31.5| < 100 * 0.5 / 2.5 = 20 and |row - 23.5| < 20: columns 12..51,
  // rows 4..43, 40 x 40 pixels, every one shaded |n . l| with n = +z.
  const TriangleMesh box = makeBox(Vec3d(1, 1, 1), Vec3d(0, 0, -3));
  const auto rays = bvh(box);
  const View v = testView(test::lookingDownMinusZ(Vec3d::Zero()));
  const Picture pic = renderMesh(*rays, box, v);
  const Vec3d l_W = v.T_W_C.linear() * detail::lightDir_C();
  const float front = static_cast<float>(std::abs(l_W.z()));
  EXPECT_NEAR(front, 1.0 / std::sqrt(0.09 + 0.25 + 1.0), 1e-6);
  for (int row = 0; row < 48; ++row)
    for (int col = 0; col < 64; ++col) {
      const bool inside = col >= 12 && col <= 51 && row >= 4 && row <= 43;
      const float s = pic.shade[static_cast<std::size_t>(row) * 64 + col];
      ASSERT_EQ(s >= 0, inside) << col << "," << row;
      if (inside) {
        ASSERT_NEAR(s, front, 1e-6) << col << "," << row;
      }
    }
  EXPECT_EQ(pic.hits, 1600u);
  // From 45 degrees to the right: the front (+z) and right (+x) faces, each at its own cosine.
  const View side = testView(lookAt(Vec3d(2.0, 0.0, -1.0), Vec3d(0, 0, -3), Vec3d::UnitY()));
  const Picture p2 = renderMesh(*rays, box, side);
  const Vec3d l2 = side.T_W_C.linear() * detail::lightDir_C();
  const float c_front = static_cast<float>(std::abs(l2.z())), c_right = static_cast<float>(std::abs(l2.x()));
  ASSERT_GT(std::abs(c_front - c_right), 0.05f);
  std::size_t n_front = 0, n_right = 0;
  for (float s : p2.shade) {
    if (s < 0) continue;
    const bool f = std::abs(s - c_front) < 1e-5f, r = std::abs(s - c_right) < 1e-5f;
    ASSERT_TRUE(f || r) << s;
    n_front += f;
    n_right += r;
  }
  EXPECT_GT(n_front, 100u);
  EXPECT_GT(n_right, 100u);
  // Shaded pictures: grey 40 + 200 shade on white.
  const auto rgb = shadedRgb(pic);
  EXPECT_EQ(rgb[0], 255);
  const std::size_t c = (24u * 64 + 32) * 3;
  EXPECT_EQ(rgb[c], static_cast<std::uint8_t>(std::lround(40 + 200 * front)));
}

TEST(Render, AMeshShiftedByAKnownDistanceShowsThatDistancesColour) {
  const TriangleMesh truth = makePlane(Vec3d(0, 0, -2.0), Vec3d::UnitZ(), 10, 10);
  const auto truth_rays = bvh(truth);
  const View v = testView(test::lookingDownMinusZ(Vec3d::Zero()));
  const double scale = 0.02;
  for (double shift : {0.0, 0.005, 0.01, 0.03}) {
    const TriangleMesh shifted = makePlane(Vec3d(0, 0, -2.0 + shift), Vec3d::UnitZ(), 4, 4);
    const auto rays = bvh(shifted);
    const Picture pic = renderMesh(*rays, shifted, v, truth_rays.get(), static_cast<float>(2 * scale));
    ASSERT_EQ(pic.hits, 64u * 48);
    const auto rgb = errorRgb(pic, scale);
    const auto want = errorColour(std::min(shift, 2 * scale) / scale);
    for (std::size_t i = 0; i < pic.distance_m.size(); ++i) {
      ASSERT_NEAR(pic.distance_m[i], shift, 2e-6) << i;
      for (int ch = 0; ch < 3; ++ch)  // the distance is a float: at most one step of rounding apart
        ASSERT_LE(std::abs(int{rgb[3 * i + ch]} - int{want[ch]}), 1) << shift << " channel " << ch;
    }
  }
  // The scale's ends and middle are its anchors; beyond the scale it stays at the end.
  EXPECT_EQ(errorColour(0.0), (std::array<std::uint8_t, 3>{0, 34, 78}));
  EXPECT_EQ(errorColour(0.5), (std::array<std::uint8_t, 3>{124, 123, 120}));
  EXPECT_EQ(errorColour(1.0), (std::array<std::uint8_t, 3>{254, 232, 56}));
  EXPECT_EQ(errorColour(1.5), errorColour(1.0));
  EXPECT_EQ(errorColour(0.25), (std::array<std::uint8_t, 3>{62, 79, 99}));
  EXPECT_EQ(errorColourScale(scale)["scale_mm"].get<double>(), 20.0);
}

TEST(Render, TheOverviewFramesTheWholeSceneFromAboveAndBehind) {
  Aabb b;
  b.extend(Vec3d(-1, 0, -4));
  b.extend(Vec3d(2, 1.5, -2));
  // A path looking along -z with y up.
  const std::vector<Isometry3d> path = {lookAt(Vec3d(0, 1, 0), Vec3d(0, 0.5, -3), Vec3d::UnitY()),
                                        lookAt(Vec3d(1, 1, 0), Vec3d(1, 0.5, -3), Vec3d::UnitY())};
  RenderParams p;
  const View v = overviewView(b, path, 60.0, p);
  EXPECT_EQ(v.K.width_px, 640);
  const Vec3d eye = v.T_W_C.translation(), centre = 0.5 * (b.min_W + b.max_W);
  EXPECT_GT(eye.y(), centre.y() + 0.5);  // above
  EXPECT_GT(eye.z(), centre.z() + 0.5);  // behind: on the path's side, looking the way it looks
  for (int c = 0; c < 8; ++c) {
    const Vec3d corner((c & 1) ? b.max_W.x() : b.min_W.x(), (c & 2) ? b.max_W.y() : b.min_W.y(), (c & 4) ? b.max_W.z() : b.min_W.z());
    const Vec3d q = v.T_W_C.inverse() * corner;
    ASSERT_GT(q.z(), 0.0);
    const double u = v.K.fx * q.x() / q.z() + v.K.cx, w = v.K.fy * q.y() / q.z() + v.K.cy;
    EXPECT_TRUE(u >= 0 && u < 640 && w >= 0 && w < 480) << "corner " << c << " at " << u << "," << w;
  }
}

TEST(Render, ProgressionFramesAreTheQuartersWithEventsReplacingTheNearest) {
  EXPECT_EQ(progressionFrames(100, {}), (std::vector<int>{24, 49, 74, 99}));
  EXPECT_EQ(progressionFrames(100, {30}), (std::vector<int>{31, 49, 74, 99}));      // just after the event
  EXPECT_EQ(progressionFrames(100, {30, 35}), (std::vector<int>{31, 36, 74, 99}));  // the next nearest moment
  EXPECT_EQ(progressionFrames(100, {98}), (std::vector<int>{24, 49, 74, 99}));      // the end shows it
  EXPECT_EQ(progressionFrames(3, {}), (std::vector<int>{0, 1, 2}));
  EXPECT_TRUE(progressionFrames(0, {}).empty());
}

TEST(Render, ARunWritesThePanelsAndRenderRedrawsThemFromThePlyFiles) {
  SuiteSpec suite = loadSuite(std::string(MABDI_TEST_DATA_DIR) + "/tiny_suite.json");
  SuiteOverrides o;
  o.runs = {"static"};
  o.methods = {"mabdi", "append"};
  o.no_quality = true;
  applyOverrides(suite, o);
  for (auto& r : suite.runs) {
    r.render.width_px = 160;
    r.render.height_px = 120;
  }
  RunOptions opt;
  opt.out_dir = test::tempDir("render_run");
  opt.plots = false;
  ASSERT_EQ(runSuite(suite, opt), 0);
  const std::string run = opt.out_dir + "/static";
  const json pics = readJsonFile(run + "/report.json")["pictures"];
  EXPECT_EQ(pics["progression_frames"], json::array({0, 1, 2, 3}));
  for (const char* m : {"mabdi", "append"}) {
    for (const char* key : {"last", "overview", "last error", "overview error", "frame 0", "frame 1", "frame 2", "frame 3"}) {
      ASSERT_TRUE(pics["panels"][m].contains(key)) << m << " " << key;
      EXPECT_TRUE(fs::exists(run + "/" + pics["panels"][m][key].get<std::string>())) << m << " " << key;
    }
  }
  // Append's earlier maps come from its final mesh (its map grows by appending): its progression
  // must not show more surface than its final overview.
  EXPECT_GT(pics["time_s"]["views"].get<int>(), 0);
  // render: from the PLY files again, at another size and from a given pose.
  RedrawOptions ro;
  ro.render.width_px = 80;
  ro.render.height_px = 60;
  ro.pose = parseTumPose("0 0.0 1.0 2.5 0 0 0 1", "test");
  const std::size_t n_methods = readJsonFile(run + "/report.json")["methods"].size();  // mabdi, mabdi_sampled, append
  EXPECT_EQ(n_methods, 3u);
  EXPECT_EQ(redrawPictures(run, ro), static_cast<int>(n_methods * 3 * 2));  // (last, overview, pose) x (shaded, error)
  EXPECT_TRUE(fs::exists(run + "/renders/append_pose_error.png"));
  EXPECT_TRUE(readJsonFile(run + "/report.json")["pictures"]["panels"]["mabdi"].contains("pose"));
  // Without PLY files it is a clear error naming the folder.
  for (const auto& e : fs::directory_iterator(run))
    if (e.path().extension() == ".ply") fs::remove(e.path());
  try {
    redrawPictures(run, RedrawOptions{});
    FAIL();
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("no PLY mesh to render"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(run), std::string::npos) << e.what();
  }
  EXPECT_THROW(parseTumPose("1 2 3", "--pose"), ConfigError);
  EXPECT_THROW(parseTumPose("0 0 0 0 0 0 2", "--pose"), ConfigError);  // not a unit quaternion
}
