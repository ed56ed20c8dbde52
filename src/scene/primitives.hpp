#pragma once
// Closed-form triangle meshes for scene primitives.
#include "core/mesh.hpp"

namespace mabdi {

/// Axis-aligned box of edge lengths `size_m` centred at `center_m` (12 triangles).
TriangleMesh makeBox(const Vec3d& size_m, const Vec3d& center_m);
/// Closed cylinder with its axis along world y, centred at `center_m`, `facets` sides.
TriangleMesh makeCylinder(double radius_m, double height_m, int facets, const Vec3d& center_m);
/// Rectangle (two triangles) centred at `center_m` with unit `normal`; `width_m` along the
/// in-plane axis u = normalise(normal x ref) (ref = +y, or +x when the normal is near +-y),
/// `height_m` along v = normal x u.
TriangleMesh makePlane(const Vec3d& center_m, const Vec3d& normal, double width_m, double height_m);

}  // namespace mabdi
