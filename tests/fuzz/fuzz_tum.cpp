// Fuzz target: one file of a TUM RGB-D sequence (MABDI_FUZZ_TUM_FILE: depth.txt, groundtruth.txt
// or camera.json), the others valid, opened with TumSequence (listing, association, intrinsics)
// and its first frame read.
#include "core/errors.hpp"
#include "core/png_io.hpp"
#include "fuzz_common.hpp"
#include "scene/tum_reader.hpp"

namespace {
void put(const std::string& file, const std::string& text) {
  std::ofstream((mabdi::fuzz::workDir() / "seq" / file).string(), std::ios::trunc) << text;
}
void setUp() {
  static bool done = false;
  if (done) return;
  done = true;
  std::filesystem::create_directories(mabdi::fuzz::workDir() / "seq" / "depth");
  // A valid 2 x 2 16-bit depth PNG for the listing's first frame (written by the project's writer).
  mabdi::Gray16Image img;
  img.width_px = img.height_px = 2;
  img.pixels = {10000, 10000, 0, 12000};
  mabdi::writePng16((mabdi::fuzz::workDir() / "seq" / "depth" / "1.000000.png").string(), img);
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  setUp();
  const std::string seq = (mabdi::fuzz::workDir() / "seq").string();
  put("depth.txt", "# depth\n1.000000 depth/1.000000.png\n1.033000 depth/1.033000.png\n");
  put("groundtruth.txt", "# gt\n1.000000 0 0 0 0 0 0 1\n1.033000 0.01 0 0 0 0 0 1\n");
  put("camera.json", R"({"width_px": 2, "height_px": 2, "fx": 1, "fy": 1, "cx": 0.5, "cy": 0.5, "depth_scale": 5000, "min_depth_m": 0.5, "max_depth_m": 4})");
  std::ofstream(seq + "/" + MABDI_FUZZ_TUM_FILE, std::ios::binary | std::ios::trunc)
      .write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  try {
    const mabdi::TumSequence s(seq);
    if (!s.frames().empty()) (void)s.read(0);
  } catch (const mabdi::Error&) {
  }
  return 0;
}
