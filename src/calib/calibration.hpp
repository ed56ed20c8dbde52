#pragma once
// Calibration from the frames: what a recording measures of itself before the methods are
// measured on it (`mabdi-bench calibrate`, and every recorded run whose sensor is not named).
//
// Stages, one file each (free functions over frames; internals in detail:: for the tests):
//   * noise_fit.cpp: the axial noise sigma(z), from the robust scatter of pixels about local
//     planes (7x7 windows, inverse depth fitted as a plane: exact for a planar patch), binned by
//     depth, a lateral error taken out, fitted as c0 + c2 (z - z0)^2 (z0 = 0 unless another in
//     [0, the nearest bin] fits clearly better); sigma by view angle beside it;
//   * quantisation.cpp: the discrete steps of the depths (a structured-light sensor's disparity:
//     a constant step in inverse depth), the PNG's own step and the share of invalid pixels;
//   * frame_pairs.cpp: frame-to-frame disagreement: frame i's pixels moved into frame j through
//     the poses (interpolated at the stamps plus a clock offset), against j's depth there;
//   * clock_offset.cpp: the agreement within tau as a function of the offset (+-100 ms), its peak,
//     and whether the peak is clear;
//   * pose_error.cpp: per frame pair, its relative pose error by point-to-plane least squares;
//     over pairs up to the turnover apart, their variance split into white error, a walk, a timing
//     error and an error in proportion to the motion; and what a frame meets in its map;
//   * calibrate.cpp: the stages in order, the report (JSON), the cache per dataset content.
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "core/json_util.hpp"
#include "core/sigma_model.hpp"
#include "core/types.hpp"
#include "sensor/trajectory.hpp"

namespace mabdi {

struct CalibrationParams {
  // Frames.
  int max_frames = 24;             // anchor frames read (evenly over the recording)
  // Noise.
  int window_px = 7;               // local-plane window side (odd)
  int window_stride_px = 6;        // window centres' spacing
  double bin_m = 0.25;             // depth bins of the noise curve
  int min_bin_windows = 25;        // windows for a bin to count
  double max_angle_deg = 60;       // windows steeper than this are left out of the axial fit (Nguyen's 10-60 degrees)
  double edge_window_factor = 2.5; // a window whose scatter exceeds this times its bin's median is an edge or a curve
  // Frame pairs.
  int pair_stride_px = 6;          // pixels of frame i moved into frame j
  std::vector<double> clock_gaps_s = {0.067, 0.167, 0.333};  // the pairs' time gaps for the clock
  double agreement_tau_m = 0.01;   // agreement: the share of pixels within tau
  // Clock.
  double clock_range_ms = 100;
  double clock_step_ms = 5;
  double min_peak_prominence = 0.01;  // the peak over both ends of the curve, in agreement share
  double max_pose_gap_s = 0.1;     // poses farther apart than this are not interpolated between
};

struct NoiseBin {
  double z_m = 0;           // the bin's mean window depth
  double sigma_m = 0;       // robust sigma of the residuals (at least the quantisation's, where detected)
  double measured_m = 0;    // the residuals' own robust sigma
  int windows = 0;
  std::size_t residuals = 0;
};

struct NoiseEstimate {
  std::vector<NoiseBin> bins;
  double c0_m = 0, c2_per_m = 0, z0_m = 0;
  double fit_rms_rel = 0;           // RMS of (model - bin) / bin over the bins
  double z_min_m = 0, z_max_m = 0;  // the depth range the bins cover
  int windows = 0;
  /// Windows' sigma over what the model and the lateral error expect, by view angle (bins 0-30,
  /// 30-45, 45-60, 60-75 degrees), as a ratio to the 0-30 bin's (0 where empty), and whether the
  /// steep bin's excess (a third) supports an angle term.
  std::vector<double> angle_ratio;
  std::vector<int> angle_windows;
  bool angle_term_supported = false;
  /// The lateral error (px): a pixel that reads its neighbour's depth errs by the depth's gradient
  /// times the shift, so a window's variance is sigma_axial^2 + lateral^2 |grad z|^2; fitted per bin
  /// between the flatter and the steeper half of its windows, the bins' median. The bins' sigmas
  /// are the axial part.
  double lateral_px = 0;
  bool valid() const { return !bins.empty(); }
  double at(double z_m) const { return c0_m + c2_per_m * (z_m - z0_m) * (z_m - z0_m); }
};

struct QuantisationEstimate {
  bool detected = false;
  double inverse_step_per_m = 0;  // the step of 1/z where detected
  double png_step_m = 0;          // the file's own step (1 / depth_scale)
  double value_step_units = 0;    // the smallest step between values present (file units)
  double invalid_share = 0;       // pixels without a measurement
  std::vector<std::pair<double, double>> gap_by_depth;  // (depth m, median step between values present, m)
  double stepAt(double z_m) const { return detected ? inverse_step_per_m * z_m * z_m : png_step_m; }
};

struct ClockEstimate {
  std::vector<std::pair<double, double>> curve;  // (offset ms, agreement within tau)
  double peak_ms = 0, peak_agreement = 0, agreement_at_zero = 0, prominence = 0, width_ms = 0;
  bool clear_peak = false;
  int pairs = 0;
};

struct PoseErrorEstimate {
  /// The parts of a pair's relative error, per axis: white (each frame's own), a walk's step (the
  /// gap's steps add up), and in proportion to the motion between the frames (rad per rad of turn,
  /// m per m of move: a clock's error, a rolling shutter's, a scale's).
  double t_m = 0, rot_rad = 0;
  double walk_t_m = 0, walk_rot_rad = 0;
  double t_per_move = 0, rot_per_turn = 0;
  double t_per_turn = 0;                  // m per rad of turn: a lever
  double time_t_s = 0, time_rot_s = 0;    // a timing error per frame (its speed and turn rate times this)
  bool walk = false;
  /// The turnover: the largest frame gap (1, 2, 4, ... 32) whose pairs still share half their view.
  int turnover_frames = 0;
  double turnover_s = 0;
  /// What a frame meets in its map (frames up to the turnover apart): the per-frame error (white
  /// and the walk's share) and the time whose motion gives the motion's share (the sigma model's
  /// pose error, TIME_MS included).
  double map_t_m = 0, map_rot_rad = 0, time_s = 0;
  struct Gap {
    int frames = 0;
    double median_overlap = 0;
    int pairs = 0;
  };
  std::vector<Gap> gaps;
  double excess_var_m2 = 0;  // the one-frame pairs' relative translation, per axis (m^2)
  int pairs = 0;             // one-frame pairs
  std::size_t samples = 0;
};

struct SensorCalibration {
  NoiseEstimate noise;
  QuantisationEstimate quantisation;
  ClockEstimate clock;
  PoseErrorEstimate pose;
  int frames_used = 0;
  double seconds = 0;
  std::string key;  // the dataset content's hash (the cache's key)
  double fx_ = 0;   // the camera's focal length (px): the lateral error's conversion
  /// The sensor model: coefficients with the lateral error, and the pose error a frame meets in its
  /// map (PoseErrorEstimate::map_t_m, map_rot_rad, time_s).
  SigmaModel model() const;
  /// The clock offset to apply (s): the peak, when it is clear.
  std::optional<double> clockOffset() const;
  /// The block `calibrate --json` prints (camera.json's sensor keys, the offset, the report).
  json toJson() const;
  /// Its "confidence": the noise's range, bins and fit, the angle check, the clock's curve, the pose error's parts.
  json confidenceJson() const;
};

/// Calibrates from frames (in time order) and the pose track (sorted). `depth_scale`: file units per
/// metre (the quantisation's reference: the files' values are depth * depth_scale). Frames' poses
/// are taken from the track at their stamps (plus the clock offset under test), not from Frame::T_W_C.
/// Throws ConfigError if no frame is given.
SensorCalibration calibrateFrames(const std::vector<Frame>& frames, const std::vector<StampedPose>& track,
                                  const Intrinsics& K, double depth_scale, const CalibrationParams& p = {});

/// Calibrates a recording in the TUM layout (scene/tum_reader.hpp): its whole listing, whatever
/// the run takes of it. Cached per dataset content (the camera file, the listing, the ground
/// truth and the depth files, and the calibration's version) under $MABDI_CACHE_DIR, else
/// $XDG_CACHE_HOME/mabdi-bench, else ~/.cache/mabdi-bench (no cache where none is writable), and
/// in memory: a suite calibrates a recording once. The dataset is only read.
SensorCalibration calibrateDataset(const std::string& dir, const std::string& camera, const CalibrationParams& p = {},
                                   bool use_cache = true, bool* from_cache = nullptr);

namespace detail {
/// Windows of one frame: (depth at the centre, robust sigma, view angle rad) and their residuals.
struct PlaneWindow {
  float z_m = 0, sigma_m = 0, theta_rad = 0;
  float grad2_m2 = 0;  // the depth's squared gradient at the centre (m^2 per px^2)
  std::vector<float> residuals_m;
};
std::vector<PlaneWindow> planeWindows(const DepthImage& depth, const Intrinsics& K, const CalibrationParams& p);
NoiseEstimate estimateNoise(const std::vector<const DepthImage*>& frames, const Intrinsics& K, const CalibrationParams& p);
/// Fits c0 + c2 (z - z0)^2 to the bins (weighted, c0, c2 >= 0, z0 in [0, the nearest bin]).
void fitSigmaCurve(NoiseEstimate& e);
QuantisationEstimate estimateQuantisation(const std::vector<const DepthImage*>& frames, double depth_scale);
/// Where the depths take steps (q detected), no bin's sigma below the rounding's step(z) / sqrt(12):
/// a window within one step reads as flatter than the sensor is (the camera's motion moves a
/// surface across the steps from frame to frame); the curve is fitted again. Marks the bins raised.
void applyQuantisationFloor(NoiseEstimate& e, const QuantisationEstimate& q);

/// One pixel of frame i seen in frame j: the axial disagreement, the point-to-plane factor
/// g = |n . (x, y, 1)|, both depths, and the bilinear weights' sum of squares at j (the share of an
/// independent noise's variance the interpolation keeps).
struct PairSample {
  float e_z_m = 0, g = 0, z_i_m = 0, z_j_m = 0, interp_w = 1;
  float p_m[3] = {0, 0, 0}, n[3] = {0, 0, 0};  // with normals: the point and its normal (towards the camera), camera j
};
/// Frame i's pixels (every stride-th) moved into frame j through T_W_i and T_W_j; with `normals`,
/// g, the point and the normal (else 0), the normal from i's pixels about the point where they are
/// planar (the 7 x 7 fit's RMS residual within 2 `noise` sigmas plus 1 mm), turned into j. Pixels that fall off j, on an edge,
/// or behind an occluder (farther than occlusion_m) are left out.
void pairSamples(const DepthImage& di, const Isometry3d& T_W_i, const DepthImage& dj, const Isometry3d& T_W_j,
                 const Intrinsics& K, int stride_px, bool normals, std::vector<PairSample>& out, double occlusion_m = 0.2,
                 const NoiseEstimate* noise = nullptr);
/// The median spacing of a track's stamps (s; 0 for fewer than two poses).
double medianSpacing(const std::vector<StampedPose>& track);
/// The pose at t from a local line (in time) through the track's poses, Gaussian-weighted with
/// sigma_s (translation; rotation in the tangent space at the interpolated rotation); false where
/// interpolatePose(track, t, max_gap_s) fails.
bool smoothedPose(const std::vector<StampedPose>& track, double t, double sigma_s, double max_gap_s, Isometry3d& T_W_C);
/// The robust (1.4826 MAD) sigma of values.
double robustSigma(std::vector<double> v);
}  // namespace detail

/// The clock curve and pose error stages (clock_offset.cpp, pose_error.cpp).
struct FramePairs {
  const std::vector<Frame>* frames = nullptr;
  const std::vector<StampedPose>* track = nullptr;
  Intrinsics K;
};
ClockEstimate estimateClockOffset(const FramePairs& fp, const NoiseEstimate& noise, const CalibrationParams& p);
PoseErrorEstimate estimatePoseError(const FramePairs& fp, const NoiseEstimate& noise, double clock_offset_s,
                                    const CalibrationParams& p);

}  // namespace mabdi
