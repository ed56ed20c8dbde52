// The Python method host (src/python/host): a frame reaches Python as read-only numpy views of the
// harness's own buffers (no copy), parameters come from the constructor's defaults, and its
// counts come back as it reported them.
#include <gtest/gtest.h>

#include <cstdint>

#include "core/errors.hpp"
#include "harness/config/registry.hpp"
#include "python/host/python_methods.hpp"

namespace mabdi {
namespace {

std::string pyMethod(const std::string& file_class) { return "python:" + std::string(MABDI_TEST_PYTHON_DIR) + "/" + file_class; }

struct Registered {
  Registered() { registerPythonMethods(); }
};
void ensureRegistered() { static Registered once; }

Frame smallFrame() {
  Frame f;
  f.K.width_px = 8;
  f.K.height_px = 6;
  f.K.fx = f.K.fy = 10;
  f.K.cx = 3.5;
  f.K.cy = 2.5;
  f.depth = DepthImage(8, 6, 1.5f);
  for (int c = 0; c < 8; ++c) f.depth.at(c, 0) = 0;  // one row without measurements
  f.T_W_C.translation() = Vec3d(0.25, -1, 2);
  return f;
}

double counter(const MapStats& s, const std::string& name) {
  for (const auto& [k, v] : s.counters)
    if (k == name) return v;
  ADD_FAILURE() << "no counter " << name;
  return -1;
}

TEST(PythonHost, AFramesDepthIsAReadOnlyViewOfTheHarnessBuffer) {
  ensureRegistered();
  auto m = makeMapper(pyMethod("faulty.py:Probe"), json::object());
  const Frame f = smallFrame();
  m->integrate(f);
  const MapStats s = m->stats();
  EXPECT_EQ(static_cast<std::uint64_t>(counter(s, "address")), reinterpret_cast<std::uintptr_t>(f.depth.depth_m.data()));
  EXPECT_EQ(counter(s, "writeable"), 0);
  EXPECT_EQ(counter(s, "owndata"), 0);
  EXPECT_EQ(counter(s, "pose_03"), 0.25);  // T_W_C[0, 3]: row 0, column 3, as numpy indexes it
}

TEST(PythonHost, CountsComeBackAsTheMethodReportedThem) {
  ensureRegistered();
  auto m = makeMapper(pyMethod("count_pixels.py:CountPixels"), json{{"min_depth_m", 0.5}});
  const Frame f = smallFrame();
  const FrameResult r = m->integrate(f);
  ASSERT_EQ(r.counters.size(), 1u);
  EXPECT_EQ(r.counters[0].first, "valid_px");
  EXPECT_EQ(r.counters[0].second, 8 * 5);  // 6 rows, one of them empty
  ASSERT_EQ(r.stages_ms.size(), 1u);       // none of its own: the call's time, as "integrate"
  EXPECT_EQ(r.stages_ms[0].first, "integrate");
  m->integrate(f);
  const MapStats s = m->stats();
  EXPECT_EQ(s.vertices.value(), 80u);
  EXPECT_EQ(s.faces.value(), 0u);
  EXPECT_FALSE(s.voxels.has_value());
  EXPECT_EQ(s.map_bytes, 16u);
  EXPECT_TRUE(m->extractMesh().empty());
}

TEST(PythonHost, ParametersAreTheConstructorsDefaults) {
  ensureRegistered();
  EXPECT_EQ(defaultParams(pyMethod("count_pixels.py:CountPixels")), (json{{"min_depth_m", 0.0}, {"log_path", ""}}));
  EXPECT_THROW(validateMethodParams(pyMethod("count_pixels.py:CountPixels"), json{{"min_depth_m", "near"}}, "t"), ConfigError);
  try {
    validateMethodParams(pyMethod("count_pixels.py:CountPixels"), json{{"bogus", 1}}, "suite.json");
    FAIL() << "an unknown parameter was accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("suite.json"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("bogus"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("one of: min_depth_m, log_path"), std::string::npos) << e.what();
  }
}

TEST(PythonHost, AnExceptionNamesItsTypeMessageAndLine) {
  ensureRegistered();
  auto m = makeMapper(pyMethod("faulty.py:RaisesAtFrame3"), json{{"frame", 0}});
  try {
    m->integrate(smallFrame());
    FAIL() << "integrate did not raise";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("ValueError: no map for frame 0 (at "), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("faulty.py:11 in integrate"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace mabdi
