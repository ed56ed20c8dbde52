#include <gtest/gtest.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <tuple>

#include "core/atomic_file.hpp"
#include "core/errors.hpp"
#include "core/json_util.hpp"
#include "core/key_counts.hpp"
#include "core/mesh.hpp"
#include "core/png_io.hpp"
#include "core/process.hpp"
#include "sensor/trajectory.hpp"
#include "test_util.hpp"

using namespace mabdi;

extern char** environ;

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

TEST(Mesh, PlyRoundTripKeepsEveryIndexAndCoordinate) {
  // A 6 x 5 grid with irregular coordinates (negative, tiny, large, not decimal-exact), its
  // vertices stored in a scrambled order and its triangles shuffled and rotated.
  const int nx = 6, ny = 5, nv = nx * ny;
  std::vector<std::uint32_t> slot(nv);
  for (int i = 0; i < nv; ++i) slot[i] = static_cast<std::uint32_t>((7 * i + 3) % nv);  // 7 is prime to 30
  TriangleMesh m;
  m.vertices_W.resize(nv);
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i)
      m.vertices_W[slot[j * nx + i]] = Vec3f(-1234.5678f + 0.1f * i + 1e-7f * j, 3.3333333f * j - 0.001f * i, std::ldexp(1.0f, i - j) - 0.7f);
  for (int j = 0; j + 1 < ny; ++j)
    for (int i = 0; i + 1 < nx; ++i) {
      const std::uint32_t a = slot[j * nx + i], b = slot[j * nx + i + 1], c = slot[(j + 1) * nx + i], d = slot[(j + 1) * nx + i + 1];
      m.triangles.push_back((i + j) % 3 == 0 ? std::array<std::uint32_t, 3>{a, b, c} : std::array<std::uint32_t, 3>{b, c, a});
      m.triangles.push_back({b, d, c});
    }
  std::reverse(m.triangles.begin() + 5, m.triangles.end());
  const std::string dir = test::tempDir("ply");
  const std::string path = dir + "/m.ply";
  writePlyBinary(m, path);
  EXPECT_FALSE(std::filesystem::exists(temporaryPath(path)));
  const TriangleMesh r = readMeshFile(path);
  ASSERT_EQ(r.numVertices(), m.numVertices());
  ASSERT_EQ(r.numFaces(), m.numFaces());
  for (std::size_t v = 0; v < m.numVertices(); ++v)
    for (int d = 0; d < 3; ++d) ASSERT_EQ(r.vertices_W[v][d], m.vertices_W[v][d]) << "vertex " << v;  // bit for bit
  for (std::size_t f = 0; f < m.numFaces(); ++f) ASSERT_EQ(r.triangles[f], m.triangles[f]) << "face " << f;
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

TEST(Mesh, HeadersThatPromiseTooMuchAndFacesWithoutCornersAreIoErrors) {
  // What fuzzing found in OpenMesh's readers (tests/fuzz/crashes/): an OBJ face corner without a
  // vertex index trips an assertion (abort), an OFF or PLY header with absurd counts makes it
  // allocate gigabytes or loop. Each is refused before OpenMesh reads the file.
  const std::string dir = test::tempDir("mesh_checks");
  const std::vector<std::tuple<std::string, std::string, std::string>> bad = {
      {"a.obj", "v 0 0 0\nv 1 0 0\nf /2 ///1 3//1\n", "line 3: face corner '/2'"},
      {"b.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", "not a vertex index in [1, 3]"},
      {"c.obj", "v 0 0 0\nv 1 0 0\nf 1 2\n", "a face with 2 corners"},
      {"d.off", "OFFOF", "does not start with an OFF keyword"},
      {"e.off", "OFF\n900000000 1 0\n0 0 0\n", "more than its"},
      {"f.ply", "ply\nformat ascii 1ele.0ementace 2\nend_header\n", "malformed format line"},
      {"g.ply", "ply\nformat ascii 1.0\nproperty float x\nend_header\n", "a property before any element"},
      {"h.ply", "ply\nformat ascii 1.0\nelement vertex 100000000\nproperty float x\nend_header\n0\n", "promises at least"},
  };
  for (const auto& [name, text, needle] : bad) {
    test::writeText(dir + "/" + name, text);
    try {
      readMeshFile(dir + "/" + name);
      ADD_FAILURE() << name << ": no error";
    } catch (const IoError& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << name << ": " << e.what();
      EXPECT_NE(std::string(e.what()).find(name), std::string::npos) << e.what();
    }
  }
  // Negative (relative) OBJ indices stay valid.
  test::writeText(dir + "/ok.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\n");
  EXPECT_EQ(readMeshFile(dir + "/ok.obj").numFaces(), 1u);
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

// ---- Atomic writes: a failed write keeps the old file and raises IoError -----------------------
namespace {
std::string readAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}
// Every writer of result files, writing something to `path`.
const std::vector<std::pair<const char*, std::function<void(const std::string&)>>>& writers() {
  static const std::vector<std::pair<const char*, std::function<void(const std::string&)>>> w = {
      {"json", [](const std::string& p) { writeJsonFileAtomic(p, json{{"new", std::string(100000, 'x')}}); }},
      {"ply",
       [](const std::string& p) {
         TriangleMesh m;
         m.vertices_W.assign(20000, Vec3f(1, 2, 3));
         m.triangles.assign(10000, {0, 1, 2});
         writePlyBinary(m, p);
       }},
      {"png",
       [](const std::string& p) {
         Gray16Image img;
         img.width_px = 256;
         img.height_px = 256;
         img.pixels.resize(256 * 256);
         for (std::size_t i = 0; i < img.pixels.size(); ++i) img.pixels[i] = static_cast<std::uint16_t>(i * 2654435761u >> 16);
         writePng16(p, img);
       }},
      {"tum trajectory",
       [](const std::string& p) { writeTumTrajectory(p, std::vector<StampedPose>(5000, StampedPose{})); }},
  };
  return w;
}
}  // namespace

TEST(AtomicWrite, AFullDiskKeepsTheOldFileRaisesIoErrorAndLeavesNoTemporary) {
  ASSERT_TRUE(std::filesystem::exists("/dev/full"));
  const std::string dir = test::tempDir("atomic_full");
  for (const auto& [what, write] : writers()) {
    const std::string path = dir + "/out_" + std::string(what);
    test::writeText(path, "old contents");
    std::filesystem::create_symlink("/dev/full", temporaryPath(path));  // every write to it fails: ENOSPC
    try {
      write(path);
      ADD_FAILURE() << what << ": no error";
    } catch (const IoError& e) {
      EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << what << ": " << e.what();
    }
    EXPECT_EQ(readAll(path), "old contents") << what;
    EXPECT_FALSE(std::filesystem::exists(std::filesystem::symlink_status(temporaryPath(path)))) << what;
  }
}

TEST(AtomicWrite, AFailedRenameIsAnIoErrorNotAFilesystemError) {
  // The target is a folder that is not empty: the rename cannot replace it.
  const std::string dir = test::tempDir("atomic_rename");
  for (const auto& [what, write] : writers()) {
    const std::string path = dir + "/out_" + std::string(what);
    std::filesystem::create_directories(path + "/keep");
    try {
      write(path);
      ADD_FAILURE() << what << ": no error";
    } catch (const IoError& e) {
      EXPECT_NE(std::string(e.what()).find("cannot rename into place"), std::string::npos) << what << ": " << e.what();
    } catch (const std::exception& e) {
      ADD_FAILURE() << what << ": not an IoError: " << e.what();
    }
    EXPECT_TRUE(std::filesystem::is_directory(path + "/keep")) << what;
    EXPECT_FALSE(std::filesystem::exists(temporaryPath(path))) << what;
  }
}

// The child of the test below: makes a temporary folder with a file in it, tells its path, exits.
TEST(HugePages, TheTunableIsAddedOnceAndAUsersOwnSettingStands) {
  EXPECT_EQ(detail::withHugePageTunable(""), "glibc.malloc.hugetlb=1");
  EXPECT_EQ(detail::withHugePageTunable("glibc.malloc.arena_max=2"), "glibc.malloc.arena_max=2:glibc.malloc.hugetlb=1");
  // Already named, whatever the value: nothing to add, so no exec (and no loop of them).
  EXPECT_EQ(detail::withHugePageTunable("glibc.malloc.hugetlb=1"), "");
  EXPECT_EQ(detail::withHugePageTunable("glibc.malloc.arena_max=2:glibc.malloc.hugetlb=0"), "");
  EXPECT_EQ(detail::withHugePageTunable("glibc.malloc.hugetlb"), "");
  // A longer name that starts the same is another tunable.
  EXPECT_EQ(detail::withHugePageTunable("glibc.malloc.hugetlbx=1"), "glibc.malloc.hugetlbx=1:glibc.malloc.hugetlb=1");
}

TEST(TestUtil, ChildMakesATempDir) {
  const char* out = std::getenv("MABDI_TEST_CHILD_OUT");
  if (!out) GTEST_SKIP() << "only as the child of TempDirsAreRemovedWhenTheTestProcessExits";
  const std::string dir = test::tempDir("cleanup_probe");
  test::writeText(dir + "/file.txt", "x");
  test::writeText(out, dir);
}

TEST(TestUtil, TempDirsAreRemovedWhenTheTestProcessExits) {
  // This test binary again, as a child process running only the test above; once it has exited
  // normally, its folder must be gone. (A new process, not a fork: the sanitizers' leak check
  // cannot stop the threads of a forked copy.)
  const std::string out = test::tempDir("cleanup_parent") + "/child_dir.txt";
  const std::string exe = std::filesystem::read_symlink("/proc/self/exe").string();
  ::setenv("MABDI_TEST_CHILD_OUT", out.c_str(), 1);
  ::unsetenv("MABDI_KEEP_TEST_DIRS");
  std::vector<std::string> args = {exe, "--gtest_filter=TestUtil.ChildMakesATempDir"};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  pid_t pid = 0;
  ASSERT_EQ(::posix_spawn(&pid, exe.c_str(), nullptr, nullptr, argv.data(), environ), 0);
  ::unsetenv("MABDI_TEST_CHILD_OUT");
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  std::ifstream in(out);
  const std::string dir((std::istreambuf_iterator<char>(in)), {});
  EXPECT_NE(dir.find("mabdi_test_cleanup_probe_"), std::string::npos) << dir;
  EXPECT_FALSE(std::filesystem::exists(dir)) << dir;
}

TEST(Readers, APathThatCannotBeExaminedIsAnIoErrorNotAFilesystemError) {
  // A name longer than NAME_MAX (found by fuzzing a TUM depth.txt): exists() would throw.
  const std::string dir = test::tempDir("long_name");
  const std::string long_name = dir + "/" + std::string(5000, 'I') + ".png";
  auto message = [](const std::function<void()>& f) {
    try {
      f();
    } catch (const IoError& e) {
      return std::string(e.what());
    }
    return std::string("no IoError");
  };
  EXPECT_NE(message([&] { readPng16(long_name); }).find("cannot be examined"), std::string::npos);
  EXPECT_NE(message([&] { readMeshFile(long_name + ".ply"); }).find("cannot be examined"), std::string::npos);
  EXPECT_NE(message([&] { readJsonFile(long_name + ".json"); }).find("cannot be examined"), std::string::npos);
  EXPECT_NE(message([&] { readPng16(dir + "/no_such_folder/depth.png"); }).find("depth image not found"), std::string::npos);
  EXPECT_FALSE(pathExists(long_name));
  EXPECT_FALSE(isDirectory(long_name));
}

TEST(KeyCounts, BatchesFromAnEmptyTableCountAsOneAtATime) {
  // addAll / removeAll fetch slots ahead: from an empty table too (UBSan checks the indexing).
  std::vector<PointKey> keys, twice;
  for (int i = 0; i < 3000; ++i) keys.push_back(pointKey(Vec3f(0.001f * i, 0.5f, -0.003f * i)));
  for (int i = 0; i < 3000; i += 3) twice.push_back(keys[i]);
  PointCounts batch, single;
  batch.removeAll(keys);  // empty: nothing
  batch.addAll({});
  EXPECT_EQ(batch.size(), 0u);
  batch.addAll(keys);
  batch.addAll(twice);
  for (const PointKey& k : keys) single.add(k);
  for (const PointKey& k : twice) single.add(k);
  EXPECT_EQ(batch.size(), 3000u);
  batch.removeAll(keys);  // those added twice stay
  EXPECT_EQ(batch.size(), twice.size());
  for (const PointKey& k : twice) EXPECT_FALSE(batch.insert(k));
  EXPECT_EQ(single.size(), 3000u);
}

TEST(KeyCounts, AddRemoveAndShiftBackAcrossCollisions) {
  PointCounts pc;
  std::vector<PointKey> keys;
  for (int i = 0; i < 5000; ++i) keys.push_back(pointKey(Vec3f(0.001f * i, -0.002f * i, 1.0f)));
  for (const PointKey& k : keys) pc.add(k);
  for (int i = 0; i < 5000; i += 2) pc.add(keys[i]);  // the even ones twice
  EXPECT_EQ(pc.size(), 5000u);
  for (const PointKey& k : keys) pc.remove(k);  // the odd ones leave, the even ones stay at 1
  EXPECT_EQ(pc.size(), 2500u);
  for (int i = 0; i < 5000; ++i) EXPECT_EQ(pc.getOrSet(keys[i], 7), i % 2 ? 7u : 1u) << i;  // the odd ones enter with 7
  EXPECT_EQ(pc.size(), 5000u);
  pc.remove(pointKey(Vec3f(9, 9, 9)));  // absent: nothing
  EXPECT_EQ(pc.size(), 5000u);
  EXPECT_FALSE(pc.insert(keys[0]));  // present: unchanged
  EXPECT_EQ(pc.getOrSet(keys[0], 9), 1u);
  EXPECT_TRUE(pc.insert(PointKey{1, 2, 3}));
  EXPECT_EQ(pc.size(), 5001u);
}
