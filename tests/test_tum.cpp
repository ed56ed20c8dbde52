#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>

#include "core/atomic_file.hpp"
#include "core/errors.hpp"
#include "core/png_io.hpp"
#include "harness/outputs/export.hpp"
#include "harness/outputs/report.hpp"
#include "harness/run/runner.hpp"
#include "harness/config/suite.hpp"
#include "scene/scene.hpp"
#include "scene/tum_reader.hpp"
#include "sensor/depth_sensor.hpp"
#include "test_util.hpp"

using namespace mabdi;
namespace fs = std::filesystem;

namespace {
const std::string kData = MABDI_TEST_DATA_DIR;
const std::string kTum = kData + "/tum_fr1_xyz_3";

TumOptions fr1() {
  TumOptions o;
  o.camera = "fr1";
  return o;
}

// A copy of the shipped sequence that a test may break.
std::string copyOfTum(const std::string& name) {
  const std::string dir = test::tempDir(name) + "/seq";
  fs::copy(kTum, dir, fs::copy_options::recursive);
  return dir;
}
}  // namespace

TEST(Tum, ReadsTheShippedFramesSizeValidPixelsAndPose) {
  TumSequence seq(kTum, fr1());
  ASSERT_EQ(seq.frames().size(), 3u);
  EXPECT_EQ(seq.name(), "tum_fr1_xyz_3");
  EXPECT_DOUBLE_EQ(seq.intrinsics().fx, 517.3);
  const Frame f = seq.read(1);  // 1305031102.194330
  EXPECT_EQ(f.depth.width_px, 640);
  EXPECT_EQ(f.depth.height_px, 480);
  EXPECT_EQ(f.depth.countValid(), 230226u);
  EXPECT_NEAR(f.depth.at(320, 240), 5222 / 5000.0, 1e-6);
  EXPECT_NEAR(f.timestamp_s, 1305031102.194330, 1e-6);
  // Nearest ground-truth row: 1305031102.1958 1.3352 0.6261 1.6519 0.6564 0.6139 -0.2963 -0.3231.
  EXPECT_NEAR(seq.frames()[1].pose.timestamp_s, 1305031102.1958, 1e-6);
  EXPECT_LT((f.T_W_C.translation() - Vec3d(1.3352, 0.6261, 1.6519)).norm(), 1e-9);
  const Eigen::Quaterniond q(f.T_W_C.linear());
  const Eigen::Quaterniond expect(-0.3231, 0.6564, 0.6139, -0.2963);
  EXPECT_NEAR(std::abs(q.dot(expect.normalized())), 1.0, 1e-6);
}

TEST(Tum, AssociationPicksTheNearestPoseWithinTolerance) {
  std::vector<StampedPose> poses;
  for (double t : {0.0, 0.1, 0.2, 0.35}) poses.push_back({t, Isometry3d::Identity()});
  EXPECT_EQ(nearestPose(poses, 0.04, 0.05), 0);
  EXPECT_EQ(nearestPose(poses, 0.06, 0.05), 1);
  EXPECT_EQ(nearestPose(poses, 0.19, 0.05), 2);
  EXPECT_EQ(nearestPose(poses, 0.28, 0.05), -1);  // 0.08 from 0.2 and 0.07 from 0.35
  EXPECT_EQ(nearestPose(poses, 0.33, 0.05), 3);
  EXPECT_EQ(nearestPose(poses, 9.0, 0.05), -1);
}

TEST(Tum, FramesWithoutAPoseAreSkippedAndCounted) {
  const std::string dir = copyOfTum("tum_skip");
  std::ofstream(dir + "/depth.txt", std::ios::app) << "1305031109.000000 depth/1305031102.226738.png\n";
  TumSequence seq(dir, fr1());
  EXPECT_EQ(seq.frames().size(), 3u);
  ASSERT_EQ(seq.skipped().size(), 1u);
  EXPECT_NE(seq.skipped()[0].reason.find("no valid pose"), std::string::npos);
}

TEST(Tum, BadQuaternionsAreCountedNotUsed) {
  const std::string dir = copyOfTum("tum_quat");
  std::ofstream(dir + "/groundtruth.txt", std::ios::app) << "1305031102.1600 1 2 3 0.9 0.9 0.9 0.9\n"
                                                          << "1305031102.1601 1 2 3 nan 0 0 1\n";
  TumSequence seq(dir, fr1());
  EXPECT_EQ(seq.rejectedPoses().size(), 2u);
  EXPECT_NE(seq.rejectedPoses()[0].find("unit norm"), std::string::npos) << seq.rejectedPoses()[0];
  EXPECT_GT((seq.frames()[0].pose.T_W_C.translation() - Vec3d(1, 2, 3)).norm(), 0.1);
}

TEST(Tum, MissingFilesAndWrongImagesAreClearErrors) {
  auto message = [](const std::function<void()>& f) -> std::string {
    try {
      f();
    } catch (const Error& e) {
      return e.what();
    }
    return "";
  };
  const std::string missing = test::tempDir("tum_missing") + "/no_such_seq";
  EXPECT_NE(message([&] { TumSequence(missing, fr1()); }).find("dataset folder not found"), std::string::npos);
  const std::string nocam = copyOfTum("tum_nocam");
  EXPECT_NE(message([&] { TumSequence s(nocam); }).find("camera.json"), std::string::npos);
  const std::string nogt = copyOfTum("tum_nogt");
  fs::remove(nogt + "/groundtruth.txt");
  EXPECT_NE(message([&] { TumSequence(nogt, fr1()); }).find("groundtruth.txt"), std::string::npos);
  // An 8-bit or colour PNG, and a frame of another size.
  const std::string bad = copyOfTum("tum_badpng");
  writePngRgb8(bad + "/depth/1305031102.194330.png", 640, 480, std::vector<std::uint8_t>(640 * 480 * 3, 9));
  Gray16Image small;
  small.width_px = 320;
  small.height_px = 240;
  small.pixels.assign(320 * 240, 5000);
  writePng16(bad + "/depth/1305031102.226738.png", small);
  TumSequence seq(bad, fr1());
  EXPECT_NE(message([&] { seq.read(1); }).find("expected a 16-bit single-channel"), std::string::npos);
  EXPECT_NE(message([&] { seq.read(2); }).find("expected 640x480"), std::string::npos);
  EXPECT_NO_THROW(seq.read(0));
}

TEST(Tum, SimulateExportRoundTripsPosesDepthAndCounts) {
  const SceneSpec spec = loadScene(kData + "/tiny_scene.json");
  const int n = 4;
  const auto poses = spec.poses(n);
  SimScene scene(spec, n);
  NoiseParams np;
  np.model = NoiseModel::kKinect;
  DepthSensor sensor(scene.rays(), spec.K, np, 5);
  const std::string dir = test::tempDir("roundtrip");
  TumWriter writer(dir + "/seq", spec.K);
  std::vector<Frame> frames;
  for (int k = 0; k < n; ++k) {
    scene.setFrame(k);
    frames.push_back(sensor.capture(k, poses[k]));
    writer.write(frames.back());
  }
  writer.close();
  TumSequence seq(dir + "/seq");
  ASSERT_EQ(seq.frames().size(), static_cast<std::size_t>(n));
  for (int k = 0; k < n; ++k) {
    const Frame back = seq.read(k);
    EXPECT_LT((back.T_W_C.matrix() - frames[k].T_W_C.matrix()).cwiseAbs().maxCoeff(), 1e-6);
    for (std::size_t i = 0; i < back.depth.size(); ++i) {
      const float a = frames[k].depth.depth_m[i], b = back.depth.depth_m[i];
      EXPECT_EQ(isValidDepth(a), isValidDepth(b));
      if (isValidDepth(a)) {
        EXPECT_NEAR(a, b, 0.5 / kTumDepthScale + 1e-6);
      }
    }
  }
  // The same methods on the in-memory frames and on the sequence read back.
  SuiteSpec mem;
  mem.name = "mem";
  RunSpec r;
  r.name = r.base_name = "mem";
  r.scene = kData + "/tiny_scene.json";
  r.frames = n;
  r.noise = "kinect";
  r.seed = 5;
  for (const char* m : {"mabdi", "append", "tsdf"}) r.methods.push_back({m, m, json{{"voxel_size_m", 0.04}}, m, json::object()});
  r.methods[0].params = json::object();
  r.methods[1].params = json::object();
  r.render.enabled = false;
  mem.runs.push_back(r);
  SuiteSpec rec = mem;
  rec.runs[0].name = "rec";
  rec.runs[0].scene.clear();
  rec.runs[0].dataset = dir + "/seq";
  RunOptions opt;
  opt.out_dir = dir + "/out";
  opt.plots = false;
  ASSERT_EQ(runSuite(mem, opt), 0);
  ASSERT_EQ(runSuite(rec, opt), 0);
  const json a = readJsonFile(opt.out_dir + "/mem/report.json"), b = readJsonFile(opt.out_dir + "/rec/report.json");
  EXPECT_EQ(validateReport(b), "");
  EXPECT_EQ(b["run"]["dataset"], dir + "/seq");
  for (const char* m : {"mabdi", "append", "tsdf"}) {
    const double fa = a["methods"][m]["summary"]["faces"].get<double>(), fb = b["methods"][m]["summary"]["faces"].get<double>();
    // 0.2 mm quantisation only flips threshold decisions at a few pixels.
    EXPECT_NEAR(fa, fb, 0.02 * fa) << m;
  }
}

TEST(Tum, ShippedSuiteRunsOnTheShippedFrames) {
  SuiteSpec s = loadSuite("tum_fr1_xyz");
  ASSERT_EQ(s.runs.size(), 1u);
  s.runs[0].dataset = kTum;
  SuiteOverrides o;
  o.methods = {"mabdi"};
  o.frames = 2;
  applyOverrides(s, o);
  RunOptions opt;
  opt.out_dir = test::tempDir("tumsuite");
  opt.plots = false;
  ASSERT_EQ(runSuite(s, opt), 0);
  const json rep = readJsonFile(opt.out_dir + "/tum_fr1_xyz/report.json");
  EXPECT_EQ(validateReport(rep), "");
  EXPECT_EQ(rep["run"]["frames"], 2);
  const auto& mf = rep["methods"]["mabdi"]["frames"];
  EXPECT_GT(mf[0]["faces"].get<double>(), 100000);
  // The second frame re-observes the same desk 34 ms later: MABDI adds a small fraction of it.
  EXPECT_LT(mf[1]["faces_added"].get<double>(), 0.5 * mf[0]["faces"].get<double>());
  // Real data: depth consistency of the final map with the measured frames.
  const json& q = rep["methods"]["mabdi"]["summary"]["quality"];
  EXPECT_EQ(q["kind"], "depth_consistency");
  EXPECT_EQ(q["frames"], 2);
  EXPECT_GT(q["per_tau"][1]["explained_ratio"].get<double>(), 0.8);
}

TEST(Tum, AWriterThatCannotPlaceItsIndexRaisesIoError) {
  // depth.txt is a folder that is not empty: the rename of the finished index cannot replace it.
  const std::string dir = test::tempDir("tum_writer") + "/seq";
  TumWriter writer(dir, test::smallCamera(8, 6));
  Frame f;
  f.K = test::smallCamera(8, 6);
  f.depth = DepthImage(8, 6, 2.0f);
  writer.write(f);
  fs::create_directories(dir + "/depth.txt/keep");
  try {
    writer.close();
    FAIL() << "no error";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("depth.txt"), std::string::npos) << e.what();
  } catch (const std::exception& e) {
    FAIL() << "not an IoError: " << e.what();
  }
  EXPECT_FALSE(fs::exists(temporaryPath(dir + "/depth.txt")));
}

TEST(Tum, ACorruptFrameMidRunKeepsTheFramesBeforeItAndFailsTheRun) {
  // Frame 2 of the three is cut to half its bytes. Every method keeps frames 0 and 1, writes its
  // mesh, and measures depth consistency over the frames it saw; the run fails, naming the file.
  const std::string seq = copyOfTum("tum_corrupt");
  const std::string png = seq + "/depth/1305031102.226738.png";
  const auto size = fs::file_size(png);
  fs::resize_file(png, size / 2);
  SuiteSpec s = loadSuite("tum_fr1_xyz");
  s.runs[0].dataset = seq;
  SuiteOverrides o;
  o.methods = {"append"};
  applyOverrides(s, o);
  s.runs[0].render.width_px = 160;  // the pictures of the frames before the corrupt one, small
  s.runs[0].render.height_px = 120;
  RunOptions opt;
  opt.out_dir = test::tempDir("tum_corrupt_out");
  opt.plots = false;
  EXPECT_EQ(runSuite(s, opt), 1);
  const json rep = readJsonFile(opt.out_dir + "/tum_fr1_xyz/report.json");
  EXPECT_EQ(validateReport(rep), "");
  EXPECT_EQ(rep["status"], "failed");
  EXPECT_EQ(rep["run"]["frames_read"], 2);
  EXPECT_NE(rep["error"].get<std::string>().find("1305031102.226738.png"), std::string::npos) << rep["error"];
  for (const char* m : {"append"}) {
    const json& mj = rep["methods"][m];
    EXPECT_EQ(mj["status"], "failed") << m;
    EXPECT_NE(mj["error"].get<std::string>().find("1305031102.226738.png"), std::string::npos) << mj["error"];
    EXPECT_EQ(mj["frames"].size(), 2u) << m;
    EXPECT_GT(mj["summary"]["faces"].get<double>(), 100000) << m;
    EXPECT_TRUE(fs::exists(opt.out_dir + "/tum_fr1_xyz/" + std::string(m) + ".ply")) << m;
    EXPECT_EQ(mj["summary"]["quality"]["frames"], 2) << m;
  }
  const json summary = readJsonFile(opt.out_dir + "/summary.json");
  EXPECT_EQ(summary["runs"][0]["status"], "failed");
  EXPECT_EQ(summary["runs"][0]["methods"]["append"]["status"], "failed");
  const std::string table = formatTable(summary);
  EXPECT_NE(table.find("failed"), std::string::npos) << table;
}

TEST(Tum, ASequenceNamesItsSensorModelAndPoseErrorInCameraJson) {
  const std::string dir = test::tempDir("tum_sensor");
  Intrinsics K = tumSensorIntrinsics("fr1");
  for (const char* model : {"zbuffer", "kinect", "kinect_nguyen", "coefficients"}) {
    SigmaModel m;
    applySensorNames(m, model, "2.5,0.2,7", "test");
    m.near_m = K.min_depth_m;
    m.far_m = K.max_depth_m;
    m.zbuffer_sigma = 0.003;
    if (m.kind == SigmaModel::Kind::kCoefficients) {
      m.c0_m = 0.002;
      m.c2_per_m = 0.004;
      m.z0_m = 0.3;
    }
    writeJsonFileAtomic(dir + "/camera.json", cameraJson(K, 5000.0, m));
    double scale = 0;
    SigmaModel back;
    loadCameraFile(dir + "/camera.json", &scale, &back);
    EXPECT_EQ(back.kind, m.kind) << model;
    EXPECT_NEAR(back.pose_t_m, 0.0025, 1e-9) << model;
    EXPECT_NEAR(back.pose_rot_rad, 0.2 * SigmaModel::kPi / 180.0, 1e-9) << model;
    EXPECT_NEAR(back.pose_time_s, 0.007, 1e-9) << model;
    for (double z : {0.7, 1.5, 3.0}) EXPECT_NEAR(back.at(z), m.at(z), 1e-9) << model << " " << z;
  }
  // The fr1 preset: Nguyen's Kinect with motion-capture poses; the command line's names win.
  TumOptions o;
  o.camera = "fr1";
  const TumSequence fr1_seq(kTum, o);
  EXPECT_EQ(fr1_seq.sensor().kind, SigmaModel::Kind::kNguyen);
  EXPECT_NEAR(fr1_seq.sensor().pose_t_m, 0.003, 1e-12);
  // Each frame adds its motion: the clip's camera moves, so its frames' pose error is larger.
  const Frame f = fr1_seq.read(1);
  EXPECT_GT(f.sensor.pose_t_m, fr1_seq.sensor().pose_t_m);
  o.sensor_model = "kinect";
  o.pose_error = "exact";
  const TumSequence named(kTum, o);
  EXPECT_EQ(named.sensor().kind, SigmaModel::Kind::kKhoshelham);
  EXPECT_EQ(named.read(1).sensor.pose_t_m, 0.0);
  o.sensor_model = "kinect3";
  EXPECT_THROW(TumSequence(kTum, o), ConfigError);
  // A bad key or value in camera.json names the file and the field.
  std::ofstream(dir + "/bad.json") << R"({"width_px": 64, "height_px": 48, "fx": 50, "fy": 50, "cx": 32, "cy": 24, "sensor_model": "laser"})";
  double scale = 0;
  try {
    loadCameraFile(dir + "/bad.json", &scale, nullptr);
    ADD_FAILURE() << "no error";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("bad.json"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("sensor_model"), std::string::npos) << e.what();
  }
}
