// The structured-light noise model (sensor/noise.hpp) on analytic scenes.
#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <cmath>

#include "core/sigma_model.hpp"
#include "harness/run/frame_source.hpp"
#include "harness/config/suite.hpp"
#include "scene/scene.hpp"
#include "scene/primitives.hpp"
#include "sensor/depth_sensor.hpp"
#include "sensor/noise.hpp"
#include "test_util.hpp"

using namespace mabdi;

namespace {

NoiseParams structuredLight() {
  NoiseParams np;
  np.model = NoiseModel::kStructuredLight;
  return np;
}

Frame capture(const RayScene& world, const Intrinsics& K, const NoiseParams& np, int index = 0, std::uint64_t seed = 3) {
  DepthSensor sensor(world, K, np, seed);
  return sensor.capture(index, {0.0, test::lookingDownMinusZ(Vec3d::Zero())});
}

}  // namespace

TEST(StructuredLight, APlaneTakesTheDisparityStepsWithNguyensSpread) {
  const Intrinsics K = Intrinsics::fromVerticalFov(160, 120, 45.0, 0.5, 4.0);
  const NoiseParams np = structuredLight();
  const double C = np.structured_light.disparity_constant;
  SigmaModel nguyen;
  nguyen.kind = SigmaModel::Kind::kNguyen;
  for (double z : {1.0, 2.0, 3.0}) {
    RayScene world;
    world.addMesh(makePlane(Vec3d(0, 0, -z), Vec3d::UnitZ(), 40, 40));
    world.commit();
    double s = 0, s2 = 0;
    std::size_t n = 0;
    for (int k = 0; k < 4; ++k) {
      const Frame f = capture(world, K, np, k);
      for (float d : f.depth.depth_m) {
        ASSERT_GT(d, 0.0f);
        // On the disparity lattice: C / z (in cm) is a whole number of steps.
        const double steps = C / (100.0 * d);
        EXPECT_NEAR(steps, std::round(steps), 1e-3) << z;
        s += d;
        s2 += static_cast<double>(d) * d;
        ++n;
      }
    }
    const double mean = s / n, sd = std::sqrt(s2 / n - mean * mean);
    EXPECT_NEAR(mean, z, 0.2 * nguyen.axial(z)) << z;
    EXPECT_NEAR(sd, nguyen.axial(z), 0.15 * nguyen.axial(z)) << z;
  }
}

TEST(StructuredLight, TheProjectorsShadowFallsOnTheSideAwayFromTheProjectorOnly) {
  // A box 50 cm in front of a wall, no lateral shift and no mixed pixels: only the shadow is invalid.
  const Intrinsics K = Intrinsics::fromVerticalFov(200, 150, 45.0, 0.5, 4.0);
  RayScene world;
  world.addMesh(makePlane(Vec3d(0, 0, -2.0), Vec3d::UnitZ(), 40, 40));
  world.addMesh(makeBox(Vec3d(0.3, 0.3, 0.3), Vec3d(0, 0, -1.35)));
  world.commit();
  for (double side : {1.0, -1.0}) {
    NoiseParams np = structuredLight();
    np.structured_light.lateral_sigma_px = 0;
    np.structured_light.mixed_prob = 0;
    np.structured_light.projector_x_m = 0.075 * side;
    const Frame f = capture(world, K, np);
    // Invalid pixels of the middle row left and right of the image centre.
    const int row = K.height_px / 2;
    std::size_t left = 0, right = 0;
    for (int col = 0; col < K.width_px; ++col)
      if (!isValidDepth(f.depth.at(col, row))) (col < K.width_px / 2 ? left : right) += 1;
    // The shadow of the wall behind the box: 7.5 cm at 0.65 m behind, seen from 2 m: a few pixels.
    if (side > 0) {
      EXPECT_GT(left, 3u);
      EXPECT_EQ(right, 0u);
    } else {
      EXPECT_EQ(left, 0u);
      EXPECT_GT(right, 3u);
    }
  }
}

TEST(StructuredLight, APlaneSeenAt80DegreesOrMoreReturnsNothing) {
  // Planes through (0, 0, -2) tilted about the vertical axis: each pixel's angle between its ray and
  // the plane's normal is known in closed form; at 80 degrees or more it has no measurement.
  const Intrinsics K = Intrinsics::fromVerticalFov(64, 48, 30.0, 0.5, 4.0);
  std::size_t steep = 0, shallow = 0;
  for (double tilt : {60.0, 75.0, 82.0, 86.0}) {
    const double a = tilt * SigmaModel::kPi / 180.0;
    const Vec3d normal_W(std::sin(a), 0, std::cos(a));
    RayScene world;
    world.addMesh(makePlane(Vec3d(0, 0, -2.0), normal_W, 40, 40));
    world.commit();
    NoiseParams np = structuredLight();
    np.structured_light.lateral_sigma_px = 0;
    const Frame f = capture(world, K, np);
    NoiseParams none;
    const Frame clean = capture(world, K, none);
    const Isometry3d T = test::lookingDownMinusZ(Vec3d::Zero());
    for (int row = 1; row + 1 < K.height_px; ++row)
      for (int col = 1; col + 1 < K.width_px; ++col) {
        const float z = clean.depth.at(col, row);
        if (!(z > 0.6f && z < 3.6f)) continue;  // off the plane, or where the noise may take it out of range
        const Vec3d ray_W = T.linear() * K.ray_C(col, row);
        const double theta = std::acos(std::abs(ray_W.normalized().dot(normal_W))) * 180.0 / SigmaModel::kPi;
        if (theta >= 80.5) {
          EXPECT_FALSE(isValidDepth(f.depth.at(col, row))) << tilt << " " << theta;
          ++steep;
        } else if (theta <= 79.0) {
          EXPECT_TRUE(isValidDepth(f.depth.at(col, row))) << tilt << " " << theta;
          ++shallow;
        }
      }
  }
  EXPECT_GT(steep, 500u);
  EXPECT_GT(shallow, 500u);
}

TEST(StructuredLight, TheSameSeedGivesTheSameImageWithOneAndTwoThreads) {
  const Intrinsics K = Intrinsics::fromVerticalFov(160, 120, 45.0, 0.5, 4.0);
  RayScene world;
  world.addMesh(makePlane(Vec3d(0, 0, -2.0), Vec3d::UnitZ(), 40, 40));
  world.addMesh(makeBox(Vec3d(0.3, 0.3, 0.3), Vec3d(0.1, 0, -1.35)));
  world.commit();
  const NoiseParams np = structuredLight();
  DepthImage one, two;
  {
    tbb::global_control limit(tbb::global_control::max_allowed_parallelism, 1);
    one = capture(world, K, np, 5, 11).depth;
  }
  {
    tbb::global_control limit(tbb::global_control::max_allowed_parallelism, 2);
    two = capture(world, K, np, 5, 11).depth;
  }
  EXPECT_EQ(one.depth_m, two.depth_m);
  EXPECT_NE(one.depth_m, capture(world, K, np, 5, 12).depth.depth_m);  // another seed, another image
  EXPECT_NE(one.depth_m, capture(world, K, np, 6, 11).depth.depth_m);  // another frame, too
}

namespace {
std::unique_ptr<FrameSource> poseErrorSource(const char* model, int frames, std::uint64_t seed) {
  const json suite = {{"name", "pose"},
                      {"methods", {{"append", json::object()}}},
                      {"runs", {{{"name", "r"},
                                 {"scene", std::string(MABDI_TEST_DATA_DIR) + "/tiny_scene.json"},
                                 {"frames", frames},
                                 {"seed", seed},
                                 {"pose_error", {{"model", model}, {"t_mm", 4.0}, {"rot_deg", 0.3}}}}}}};
  return makeFrameSource(parseSuite(suite, "test").runs.at(0));
}
// Per axis in the camera frame: the sigma of translation (m) and rotation (deg) of a pose error.
void addError(const Isometry3d& truth, const Isometry3d& handed, double scale2, double& s2_t, double& s2_r) {
  const Isometry3d d = truth.inverse() * handed;
  s2_t += d.translation().squaredNorm() / (3 * scale2);
  s2_r += std::pow(Eigen::AngleAxisd(d.linear()).angle() * 180.0 / SigmaModel::kPi, 2) / (3 * scale2);
}
}  // namespace

TEST(PoseError, TheHandedOverPosesHaveTheAskedSpreadAndTheImagesAreTheTruePoses) {
  {
    // White noise: every frame's error has the asked sigma per axis.
    std::unique_ptr<FrameSource> src = poseErrorSource("white", 400, 9);
    const std::vector<Isometry3d> truth = src->truePoses(), handed = src->poses();
    ASSERT_EQ(truth.size(), 400u);
    double s2_t = 0, s2_r = 0;
    for (std::size_t k = 0; k < truth.size(); ++k) addError(truth[k], handed[k], 1.0, s2_t, s2_r);
    EXPECT_NEAR(std::sqrt(s2_t / 400), 0.004, 0.0004);
    EXPECT_NEAR(std::sqrt(s2_r / 400), 0.3, 0.03);
    // Frame 3: rendered from the true pose, handed over with the perturbed one and its sigma.
    const Frame f = src->frame(3, nullptr);
    EXPECT_TRUE(f.T_W_C.isApprox(handed[3]));
    EXPECT_FALSE(f.T_W_C.isApprox(truth[3]));
    const SceneSpec spec = loadScene(std::string(MABDI_TEST_DATA_DIR) + "/tiny_scene.json");
    SimScene scene(spec, 400);
    scene.setFrame(3);
    RayHits at_truth;
    scene.rays().render(spec.K, truth[3], at_truth, false, true);
    EXPECT_EQ(f.depth.depth_m, at_truth.depth.depth_m);
    EXPECT_NEAR(f.sensor.pose_t_m, 0.004, 1e-12);
  }
  {
    // A random walk: the error after k + 1 steps has sqrt(k + 1) times the step's sigma (over
    // independent walks: one walk's errors are correlated).
    double s2_t = 0, s2_r = 0;
    const int n = 50, walks = 60;
    for (int w = 0; w < walks; ++w) {
      std::unique_ptr<FrameSource> src = poseErrorSource("walk", n, 100 + static_cast<std::uint64_t>(w));
      addError(src->truePoses().back(), src->poses().back(), static_cast<double>(n), s2_t, s2_r);
    }
    EXPECT_NEAR(std::sqrt(s2_t / walks), 0.004, 0.0008);
    EXPECT_NEAR(std::sqrt(s2_r / walks), 0.3, 0.06);
    EXPECT_NEAR(poseErrorSource("walk", n, 1)->frame(3, nullptr).sensor.pose_t_m, 0.004 * 2.0, 1e-12);
  }
}
