#include "harness/export.hpp"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "core/atomic_file.hpp"
#include "core/errors.hpp"
#include "core/png_io.hpp"

namespace mabdi {
namespace fs = std::filesystem;

std::string tumStamp(double t) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.6f", t);
  return buf;
}

TumWriter::TumWriter(const std::string& dir, const Intrinsics& K, double depth_scale)
    : dir_(dir), K_(K), scale_(depth_scale) {
  std::error_code ec;
  fs::create_directories(fs::path(dir) / "depth", ec);
  if (ec) throw IoError(dir + ": cannot create output folder: " + ec.message());
}

void TumWriter::write(const Frame& f) {
  Gray16Image img;
  img.width_px = f.depth.width_px;
  img.height_px = f.depth.height_px;
  img.pixels.resize(f.depth.size());
  for (std::size_t i = 0; i < f.depth.size(); ++i) {
    const float z = f.depth.depth_m[i];
    const double v = isValidDepth(z) ? std::round(z * scale_) : 0.0;
    img.pixels[i] = static_cast<std::uint16_t>(std::min(v, 65535.0));
  }
  const std::string rel = "depth/" + tumStamp(f.timestamp_s) + ".png";
  writePng16((fs::path(dir_) / rel).string(), img);
  depth_rows_.push_back(tumStamp(f.timestamp_s) + " " + rel);
  poses_.push_back({f.timestamp_s, f.T_W_C});
}

void TumWriter::close() {
  writeFileAtomic((fs::path(dir_) / "depth.txt").string(), [&](std::ostream& out) {
    out << "# depth maps\n# written by mabdi-bench simulate\n# timestamp filename\n";
    for (const auto& r : depth_rows_) out << r << '\n';
  });
  writeTumTrajectory((fs::path(dir_) / "groundtruth.txt").string(), poses_);
  writeJsonFileAtomic((fs::path(dir_) / "camera.json").string(), cameraJson(K_, scale_));
}

json cameraJson(const Intrinsics& K, double depth_scale) {
  return {{"width_px", K.width_px}, {"height_px", K.height_px}, {"fx", K.fx},  {"fy", K.fy},
          {"cx", K.cx},             {"cy", K.cy},               {"depth_scale", depth_scale},
          {"min_depth_m", K.min_depth_m}, {"max_depth_m", K.max_depth_m}};
}

}  // namespace mabdi
