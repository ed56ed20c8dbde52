#include "baselines/leaf_mesh_store.hpp"

#include <algorithm>
#include <cmath>

namespace mabdi {

namespace detail {
bool polygonVoxel(const Vec3f* corners, int n, double inv_vs, int voxel[3]) {
  if (n != 4) return false;
  int cell[4][3];
  for (int i = 0; i < 4; ++i)
    for (int a = 0; a < 3; ++a) cell[i][a] = static_cast<int>(std::floor(static_cast<double>(corners[i][a]) * inv_vs));
  int v[3];
  int along = -1;
  for (int a = 0; a < 3; ++a) {
    int lo = cell[0][a], hi = cell[0][a];
    for (int i = 1; i < 4; ++i) {
      lo = std::min(lo, cell[i][a]);
      hi = std::max(hi, cell[i][a]);
    }
    if (hi - lo > 1) return false;
    if (hi == lo) {
      if (along >= 0) return false;
      along = a;
    }
    v[a] = hi;
  }
  if (along < 0) return false;
  std::copy(v, v + 3, voxel);
  return true;
}
}  // namespace detail

}  // namespace mabdi
