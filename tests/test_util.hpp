#pragma once
// Small analytic scenes and cameras shared by the tests.
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>
#include <unistd.h>

#include "core/types.hpp"
#include "sensor/trajectory.hpp"

namespace mabdi::test {

inline Intrinsics smallCamera(int w = 64, int h = 48, double vfov_deg = 60.0) {
  return Intrinsics::fromVerticalFov(w, h, vfov_deg, 0.8, 4.0);
}

/// Unsigned distance from p to the surface of the axis-aligned box [lo, hi].
inline double distToBoxSurface(const Vec3d& p, const Vec3d& lo, const Vec3d& hi) {
  const Vec3d c = 0.5 * (lo + hi), h = 0.5 * (hi - lo);
  const Vec3d q = (p - c).cwiseAbs() - h;
  return std::abs(q.cwiseMax(0.0).norm() + std::min(q.maxCoeff(), 0.0));
}

/// Camera at `eye` looking along world -z (x right = world +x, y down = world -y).
inline Isometry3d lookingDownMinusZ(const Vec3d& eye) {
  return lookAt(eye, eye + Vec3d(0, 0, -1), Vec3d::UnitY());
}

namespace detail {
/// The folders tempDir made in this process, removed when it exits (each test runs in its own
/// process under ctest), unless MABDI_KEEP_TEST_DIRS is set, to look at them after a failure.
struct TempDirs {
  std::vector<std::filesystem::path> made;
  ~TempDirs() {
    if (std::getenv("MABDI_KEEP_TEST_DIRS")) return;
    for (const auto& p : made) {
      std::error_code ec;
      std::filesystem::remove_all(p, ec);
    }
  }
};
inline TempDirs& tempDirs() {
  static TempDirs dirs;
  return dirs;
}
}  // namespace detail

/// A fresh temporary folder for one test, removed at the end of the test process.
inline std::string tempDir(const std::string& name) {
  const auto p = std::filesystem::temp_directory_path() / ("mabdi_test_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(p);
  std::filesystem::create_directories(p);
  auto& made = detail::tempDirs().made;
  if (std::find(made.begin(), made.end(), p) == made.end()) made.push_back(p);
  return p.string();
}

inline void writeText(const std::string& path, const std::string& text) {
  std::ofstream(path) << text;
}

}  // namespace mabdi::test
