#pragma once
// The twin of a recorded clip: the scene is a mesh reconstructed from the clip (the TSDF's final
// mesh), the trajectory the clip's poses with its intrinsics and range, and the depth comes from a
// noise model of the simulator. The clip and its twins (one per noise model asked for) then run
// the same methods, and their per-frame statistics are compared side by side (twin.json, and a
// table in index.html):
//   * the share of invalid pixels;
//   * the median and p90 of |measured - rendered| against the reconstructed mesh (per frame, then
//     the median over the frames);
//   * MABDI reference's median share of novel pixels per frame;
//   * the depth-consistency shares at 1 and 5 cm of MABDI reference and of the TSDF.
#include <string>
#include <vector>

#include "core/json_util.hpp"

namespace mabdi {

struct TwinOptions {
  std::string dataset;                 // the recorded clip (TUM layout)
  std::string camera;                  // as `run --camera`: a camera JSON or fr1|fr2|fr3 (empty: camera.json)
  std::string name;                    // the clip's name in the results (empty: its folder's)
  std::vector<std::string> noises = {"structured_light", "kinect"};  // one twin per model
  std::string pose_error = "mocap";    // the twins' pose error (a preset or "T_MM,ROT_DEG"; empty: none)
  double voxel_size_m = 0.01;          // the reconstruction's TSDF
  /// structured_light's depth_camera_focal_px; -1: 585.5 for the TUM presets (their depth is
  /// registered to the colour camera), 0 otherwise.
  double depth_camera_focal_px = -1;
  int frames = -1;                     // -1: the whole clip
  std::uint64_t seed = 1;
  std::string out_dir;
  int threads = 0;
  bool plots = true;
};

/// Builds the twins under out_dir/twin/ (mesh, trajectory, scene), runs the clip and its twins with
/// MABDI reference and the TSDF into out_dir, and writes out_dir/twin.json. Returns the exit code.
int runTwin(const TwinOptions& opt);

/// The comparison of per-frame statistics, from the runs' reports and the statistics pass:
/// {"figures": [{"figure", "<run>": value, ...}], "runs": [...]}.
json twinTable(const std::vector<std::string>& runs, const std::vector<json>& reports, const std::vector<json>& frame_stats);

}  // namespace mabdi
