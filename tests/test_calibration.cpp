// Calibration from the frames (calib/calibration.hpp) on analytic scenes: planes whose depth is
// known in closed form, noise of a known sigma(z), known steps, known pose errors and clocks.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <random>

#include "calib/calibration.hpp"
#include "harness/config/suite.hpp"
#include "harness/run/frame_source.hpp"
#include "test_util.hpp"

using namespace mabdi;

namespace {

struct Plane {
  Vec3d n;  // unit normal
  double d;  // n . x = d
};

// The depth image of the nearest plane along every pixel's ray (z = the ray's parameter: ray_C has z 1).
DepthImage renderPlanes(const Intrinsics& K, const Isometry3d& T_W_C, const std::vector<Plane>& planes) {
  DepthImage img(K.width_px, K.height_px);
  const Vec3d o = T_W_C.translation();
  for (int v = 0; v < K.height_px; ++v)
    for (int u = 0; u < K.width_px; ++u) {
      const Vec3d dir = T_W_C.linear() * K.ray_C(u, v);
      double best = 1e9;
      for (const auto& p : planes) {
        const double den = p.n.dot(dir);
        if (std::abs(den) < 1e-9) continue;
        const double s = (p.d - p.n.dot(o)) / den;
        if (s > 0.05 && s < best) best = s;
      }
      if (best < 1e8 && K.inRange(static_cast<float>(best))) img.at(u, v) = static_cast<float>(best);
    }
  return img;
}

Intrinsics camera() {
  Intrinsics K = Intrinsics::fromVerticalFov(160, 120, 50.0, 0.4, 6.0);
  return K;
}

// The inside of a box: floor, ceiling and four walls (every direction of a pose is fixed).
std::vector<Plane> room() {
  return {{{0, 1, 0}, 0.0},  {{0, -1, 0}, -2.6}, {{0, 0, -1}, -3.0}, {{0, 0, 1}, -3.0},
          {{1, 0, 0}, -2.5}, {{-1, 0, 0}, -2.5}, {{0.5774, 0.5774, 0.5774}, 0.9}};
}

double sigmaNguyen(double z) { return 0.0012 + 0.0019 * (z - 0.4) * (z - 0.4); }

Frame frameOf(const Intrinsics& K, const Isometry3d& T, double t, int index, DepthImage depth) {
  Frame f;
  f.K = K;
  f.T_W_C = T;
  f.timestamp_s = t;
  f.index = index;
  f.depth = std::move(depth);
  return f;
}

// A camera in the room at time t: swinging and bobbing (its velocity changes all the time).
Isometry3d swingPose(double t) {
  const Vec3d eye(0.6 * std::sin(2.0 * t), 1.3 + 0.2 * std::sin(3.1 * t), 0.3 * std::cos(1.7 * t));
  const Vec3d target(0.4 * std::sin(1.3 * t), 0.9, -3.0);
  return lookAt(eye, target, Vec3d::UnitY());
}

}  // namespace

TEST(Calibration, PlaneNoiseOfKnownSigmaGivesTheCurve) {
  // A wall facing the camera at depths 0.8 to 3.6 m (two frames each), N(0, sigma(z)) per pixel.
  const Intrinsics K = camera();
  std::mt19937 rng(7);
  std::vector<DepthImage> imgs;
  for (double z = 0.8; z <= 3.61; z += 0.2)
    for (int rep = 0; rep < 2; ++rep) {
      DepthImage d = renderPlanes(K, Isometry3d::Identity(), {{{0.2, 0.1, 0.9747}, 0.9747 * z}});
      std::normal_distribution<double> n(0.0, 1.0);
      for (float& x : d.depth_m)
        if (isValidDepth(x)) x = static_cast<float>(x + sigmaNguyen(x) * n(rng));
      imgs.push_back(std::move(d));
    }
  std::vector<const DepthImage*> ptrs;
  for (const auto& d : imgs) ptrs.push_back(&d);
  CalibrationParams p;
  const NoiseEstimate e = detail::estimateNoise(ptrs, K, p);
  ASSERT_TRUE(e.valid());
  for (double z : {1.0, 2.0, 3.0}) EXPECT_NEAR(e.at(z), sigmaNguyen(z), 0.10 * sigmaNguyen(z)) << "z " << z;
  EXPECT_NEAR(e.c2_per_m, 0.0019, 0.10 * 0.0019);
  EXPECT_NEAR(e.c0_m, 0.0012, 0.10 * 0.0012);
  EXPECT_NEAR(e.z0_m, 0.4, 0.1);
  EXPECT_LT(e.fit_rms_rel, 0.05);
  EXPECT_LT(e.lateral_px, 0.2);  // no lateral error was simulated
}

TEST(Calibration, QuantisedDepthsGiveTheirStep) {
  // A floor seen at a slant from 0.8 to 4 m, its inverse depth rounded to steps of 1/351.3 per m
  // (a structured light's disparity), with a third of a step's noise before the rounding.
  const Intrinsics K = camera();
  const double C = 351.3;
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0.0, 0.3);
  std::vector<DepthImage> imgs;
  for (int k = 0; k < 6; ++k) {
    const Isometry3d T = lookAt(Vec3d(0, 1.2 + 0.05 * k, 0), Vec3d(0, 0, -3.0), Vec3d::UnitY());
    DepthImage d = renderPlanes(K, T, {{{0, 1, 0}, 0.0}});
    for (float& x : d.depth_m)
      if (isValidDepth(x)) x = static_cast<float>(C / std::round(C / x + n(rng)));
    imgs.push_back(std::move(d));
  }
  std::vector<const DepthImage*> ptrs;
  for (const auto& d : imgs) ptrs.push_back(&d);
  const QuantisationEstimate q = detail::estimateQuantisation(ptrs, 5000.0);
  ASSERT_TRUE(q.detected);
  EXPECT_NEAR(q.inverse_step_per_m, 1.0 / C, 0.05 / C);
  EXPECT_NEAR(q.stepAt(2.0), 4.0 / C, 0.2 / C);
  // Gaussian depths fill every value the file holds: no steps.
  for (auto& d : imgs) {
    d = renderPlanes(K, lookAt(Vec3d(0, 1.2, 0), Vec3d(0, 0, -3.0), Vec3d::UnitY()), {{{0, 1, 0}, 0.0}});
    for (float& x : d.depth_m)
      if (isValidDepth(x)) x = static_cast<float>(x + 0.002 * n(rng));
  }
  EXPECT_FALSE(detail::estimateQuantisation(ptrs, 5000.0).detected);
}

TEST(Calibration, TwoFramesOfAPlaneGiveTheirPerturbation) {
  // Two frames of a wall, the second handed with its pose moved 5 mm along the wall's normal: the
  // pair's relative error along the one direction a plane fixes is those 5 mm (sqrt(2) per frame's).
  const Intrinsics K = camera();
  const Isometry3d T0 = Isometry3d::Identity();
  Isometry3d T1 = Isometry3d::Identity();
  T1.translation() = Vec3d(0.02, 0, 0);  // the camera slid 2 cm
  const std::vector<Plane> wall = {{{0, 0, -1}, -2.0}};
  std::vector<Frame> frames = {frameOf(K, T0, 0.0, 0, renderPlanes(K, T0, wall)), frameOf(K, T1, 1.0 / 30, 1, renderPlanes(K, T1, wall))};
  Isometry3d handed = T1;
  handed.translation() += Vec3d(0, 0, 0.005);
  const std::vector<StampedPose> track = {{0.0, T0}, {1.0 / 30, handed}};
  CalibrationParams p;
  NoiseEstimate noise;  // noise-free frames
  const PoseErrorEstimate e = estimatePoseError({&frames, &track, K}, noise, 0.0, p);
  EXPECT_EQ(e.pairs, 1);
  EXPECT_NEAR(e.t_m * std::sqrt(2.0), 0.005, 0.0005);
  EXPECT_LT(e.rot_rad, 2e-4);
}

TEST(Calibration, WhitePoseErrorOfKnownSigmaIsRecovered) {
  // Thirty frames in the room, handed with white errors of 2 mm and 0.1 degree per axis.
  const Intrinsics K = camera();
  std::mt19937 rng(11);
  std::normal_distribution<double> n(0.0, 1.0);
  const double st = 0.002, sr = 0.1 * SigmaModel::kPi / 180.0;
  std::vector<Frame> frames;
  std::vector<StampedPose> track;
  for (int k = 0; k < 30; ++k) {
    const double t = k / 30.0;
    const Isometry3d T = swingPose(t);
    DepthImage d = renderPlanes(K, T, room());
    for (float& x : d.depth_m)
      if (isValidDepth(x)) x = static_cast<float>(x + 0.0005 * n(rng));
    frames.push_back(frameOf(K, T, t, k, std::move(d)));
    Isometry3d E = Isometry3d::Identity();
    const Vec3d w(sr * n(rng), sr * n(rng), sr * n(rng));
    E.linear() = Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix();
    E.translation() = Vec3d(st * n(rng), st * n(rng), st * n(rng));
    track.push_back({t, T * E});
  }
  CalibrationParams p;
  p.pair_stride_px = 2;  // the small image's pixels: as many as a 640 x 480 frame's at the default stride
  const SensorCalibration c = calibrateFrames(frames, track, K, 5000.0, p);
  EXPECT_NEAR(c.pose.t_m, st, 0.25 * st);
  EXPECT_NEAR(c.pose.rot_rad, sr, 0.25 * sr);
}

TEST(Calibration, ClockOffsetOfADepthThatLagsIsFound) {
  // Depth stamped 33 ms after the instant it was taken (it lags its poses): a frame's pose is at its
  // stamp - 33 ms. The poses at 100 Hz.
  const Intrinsics K = camera();
  std::vector<Frame> frames;
  std::vector<StampedPose> track;
  for (int i = 0; i <= 250; ++i) track.push_back({i * 0.01, swingPose(i * 0.01)});
  for (int k = 0; k < 60; ++k) {
    const double t = 0.2 + k / 30.0;
    frames.push_back(frameOf(K, swingPose(t), t + 0.033, k, renderPlanes(K, swingPose(t), room())));
  }
  CalibrationParams p;
  NoiseEstimate noise;
  const ClockEstimate c = estimateClockOffset({&frames, &track, K}, noise, p);
  EXPECT_TRUE(c.clear_peak);
  EXPECT_NEAR(c.peak_ms, -33.0, 5.0);
  EXPECT_GT(c.peak_agreement, c.agreement_at_zero);
}

TEST(Calibration, AStaticSequenceShowsNoClockAndAppliesNone) {
  const Intrinsics K = camera();
  const Isometry3d T = swingPose(0.3);
  std::vector<Frame> frames;
  std::vector<StampedPose> track;
  for (int i = 0; i <= 100; ++i) track.push_back({i * 0.01, T});
  std::mt19937 rng(5);
  std::normal_distribution<double> n(0.0, 0.002);
  for (int k = 0; k < 25; ++k) {
    DepthImage d = renderPlanes(K, T, room());
    for (float& x : d.depth_m)
      if (isValidDepth(x)) x = static_cast<float>(x + n(rng));
    frames.push_back(frameOf(K, T, 0.15 + k / 30.0, k, std::move(d)));
  }
  const SensorCalibration c = calibrateFrames(frames, track, K, 5000.0, {});
  EXPECT_FALSE(c.clock.clear_peak);
  EXPECT_FALSE(c.clockOffset().has_value());
  EXPECT_TRUE(c.toJson().at("clock_offset_ms").is_null());
}

TEST(Calibration, ARecordingWithNoModelRunsWithAnEstimatedOne) {
  const std::string dir = test::tempDir("calib_unnamed");
  setenv("MABDI_CACHE_DIR", (dir + "/cache").c_str(), 1);
  test::writeText(dir + "/camera.json",
                  R"({"width_px": 640, "height_px": 480, "fx": 517.3, "fy": 516.5, "cx": 318.6, "cy": 255.3, "depth_scale": 5000,
                      "min_depth_m": 0.5, "max_depth_m": 4.0})");
  RunSpec run;
  run.name = "clip";
  run.dataset = std::string(MABDI_TEST_DATA_DIR) + "/tum_fr1_xyz_3";
  run.camera = dir + "/camera.json";
  {
    const auto src = makeFrameSource(run);
    const json d = src->describe();
    EXPECT_EQ(d.at("sensor_source"), "estimated");
    EXPECT_EQ(d.at("sensor").at("model"), "coefficients");
    EXPECT_TRUE(d.at("calibration").is_object());
    EXPECT_GT(d.at("calibration").at("sigma_m_at_depth").at("2").get<double>(), 0.0);
    const Frame f = src->frame(0, nullptr);
    EXPECT_EQ(f.sensor.kind, SigmaModel::Kind::kCoefficients);
    EXPECT_GT(f.sensor.axial(2.0), 0.0);
  }
  run.calibrate = false;  // --no-calibrate: as it says (nothing)
  EXPECT_EQ(makeFrameSource(run)->describe().at("sensor_source"), "none");
  run.calibrate = true;
  run.camera = "fr1";  // named: the preset
  EXPECT_EQ(makeFrameSource(run)->describe().at("sensor_source"), "named");
  unsetenv("MABDI_CACHE_DIR");
}
