// Step 3 of a MABDI frame, grid triangulation (the 2016 thesis): two triangles per 2x2 pixel block.
#include "mabdi/triangulate.hpp"

#include <algorithm>

namespace mabdi {

// Stays whole: its two passes share the rows' usable spans and the scratch moved into locals
// (which the compiler keeps in registers; a reference to a thread_local it cannot).
TriangleMesh triangulateGrid(const DepthImage& D, const PixelMask& usable, const Intrinsics& K,
                             const Isometry3d& T_W_C, std::vector<std::uint32_t>* tri_pixel,
                             std::vector<std::uint32_t>* vertex_pixel) {
  const int W = D.width_px, H = D.height_px;
  TriangleMesh S;
  if (W < 2 || H < 2) return S;
  // Only the columns between a row's first and last usable pixel are visited (late MABDI frames
  // have a few novel slivers only); rows without one are skipped.
  std::vector<int> col_lo(H, W), col_hi(H, -1);
  for (int row = 0; row < H; ++row) {
    const std::uint8_t* u = usable.data() + static_cast<std::size_t>(row) * W;
    const std::uint8_t* first = std::find(u, u + W, std::uint8_t{1});
    if (first == u + W) continue;
    int last = W - 1;
    while (!u[last]) --last;
    col_lo[row] = static_cast<int>(first - u);
    col_hi[row] = last;
  }
  auto rowUsable = [&](int row) { return col_hi[row] >= 0; };
  auto pairUsable = [&](int row) { return rowUsable(row) && rowUsable(row + 1); };
  // Columns c of the 2x2 blocks (c, c + 1) of rows (row, row + 1) that can hold a triangle.
  auto pairCols = [&](int row, int& c0, int& c1) {
    c0 = std::max(0, std::min(col_lo[row], col_lo[row + 1]) - 1);
    c1 = std::min(W - 2, std::max(col_hi[row], col_hi[row + 1]));
  };
  // Pass 1: triangles kept and the pixels they reference.
  // Per-thread scratch, reused from call to call: fresh image-sized buffers every frame cost page
  // faults and cache misses that dominate a frame with few novel pixels.
  // The buffers are moved out of the scratch into locals (which the compiler can keep in
  // registers, unlike a reference to a thread_local) and handed back at the end.
  thread_local std::vector<std::uint8_t> tri_ok_scratch;
  thread_local std::vector<std::uint32_t> vid_scratch;
  std::vector<std::uint8_t> tri_ok = std::move(tri_ok_scratch);  // bit0: upper, bit1: lower
  std::vector<std::uint32_t> vid = std::move(vid_scratch);
  struct GiveBack {
    std::vector<std::uint8_t>& a;
    std::vector<std::uint32_t>& b;
    ~GiveBack() {
      tri_ok_scratch = std::move(a);
      vid_scratch = std::move(b);
    }
  } give_back{tri_ok, vid};
  tri_ok.assign(static_cast<std::size_t>(W - 1) * (H - 1), 0);
  vid.assign(D.size(), 0);
  std::size_t n_tris = 0;
  for (int row = 0; row + 1 < H; ++row) {
    if (!pairUsable(row)) continue;
    const std::uint8_t* u0 = usable.data() + static_cast<std::size_t>(row) * W;
    const std::uint8_t* u1 = u0 + W;
    int c0, c1;
    pairCols(row, c0, c1);
    for (int col = c0; col <= c1; ++col) {
      const bool a = u0[col], b = u0[col + 1], c = u1[col], d = u1[col + 1];
      const std::uint8_t t = static_cast<std::uint8_t>((a && b && c ? 1 : 0) | (b && d && c ? 2 : 0));
      if (!t) continue;
      tri_ok[static_cast<std::size_t>(row) * (W - 1) + col] = t;
      const std::size_t p = static_cast<std::size_t>(row) * W + col;
      if (t & 1) vid[p] = vid[p + 1] = vid[p + W] = 1, ++n_tris;
      if (t & 2) vid[p + 1] = vid[p + W + 1] = vid[p + W] = 1, ++n_tris;
    }
  }
  // Pass 2: compact the referenced pixels into vertices, back-projected to the world.
  const Eigen::Matrix3d R = T_W_C.linear();
  const Vec3d t_W = T_W_C.translation();
  std::uint32_t next = 0;
  // Every vertex is a usable pixel, so it lies within its row's usable span.
  for (int row = 0; row < H; ++row) {
    if (!rowUsable(row)) continue;
    const std::size_t base = static_cast<std::size_t>(row) * W;
    for (std::size_t p = base + col_lo[row]; p <= base + col_hi[row]; ++p)
      if (vid[p]) vid[p] = ++next;  // 1-based while counting
  }
  S.vertices_W.resize(next);
  if (vertex_pixel) vertex_pixel->resize(next);
  S.triangles.reserve(n_tris);
  if (tri_pixel) {
    tri_pixel->clear();
    tri_pixel->reserve(n_tris);
  }
  for (int row = 0; row < H; ++row) {
    if (!rowUsable(row)) continue;
    for (int col = col_lo[row]; col <= col_hi[row]; ++col) {
      const std::size_t p = static_cast<std::size_t>(row) * W + col;
      if (!vid[p]) continue;
      const double z = D.depth_m[p];
      S.vertices_W[vid[p] - 1] = (R * (K.ray_C(col, row) * z) + t_W).cast<float>();
      if (vertex_pixel) (*vertex_pixel)[vid[p] - 1] = static_cast<std::uint32_t>(p);
    }
  }
  for (int row = 0; row + 1 < H; ++row) {
    if (!pairUsable(row)) continue;
    int c0, c1;
    pairCols(row, c0, c1);
    for (int col = c0; col <= c1; ++col) {
      const std::uint8_t t = tri_ok[static_cast<std::size_t>(row) * (W - 1) + col];
      if (!t) continue;
      const std::size_t p = static_cast<std::size_t>(row) * W + col;
      if (t & 1) S.triangles.push_back({vid[p] - 1, vid[p + 1] - 1, vid[p + W] - 1});
      if (t & 2) S.triangles.push_back({vid[p + 1] - 1, vid[p + W + 1] - 1, vid[p + W] - 1});
      if (tri_pixel) {
        if (t & 1) tri_pixel->push_back(static_cast<std::uint32_t>(p));
        if (t & 2) tri_pixel->push_back(static_cast<std::uint32_t>(p));
      }
    }
  }
  return S;
}

}  // namespace mabdi
