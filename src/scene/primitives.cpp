#include "scene/primitives.hpp"

#include <cmath>

namespace mabdi {

TriangleMesh makeBox(const Vec3d& s, const Vec3d& c) {
  TriangleMesh m;
  for (int i = 0; i < 8; ++i) {
    const Vec3d corner((i & 1) ? 0.5 : -0.5, (i & 2) ? 0.5 : -0.5, (i & 4) ? 0.5 : -0.5);
    m.vertices_W.push_back((c + corner.cwiseProduct(s)).cast<float>());
  }
  // Outward-facing faces (counter-clockwise seen from outside).
  const std::uint32_t f[12][3] = {{0, 2, 3}, {0, 3, 1}, {4, 5, 7}, {4, 7, 6},   // z-, z+
                                  {0, 1, 5}, {0, 5, 4}, {2, 6, 7}, {2, 7, 3},   // y-, y+
                                  {0, 4, 6}, {0, 6, 2}, {1, 3, 7}, {1, 7, 5}};  // x-, x+
  for (const auto& t : f) m.triangles.push_back({t[0], t[1], t[2]});
  return m;
}

TriangleMesh makeCylinder(double r, double h, int facets, const Vec3d& c) {
  TriangleMesh m;
  for (int i = 0; i < facets; ++i) {
    const double a = 2.0 * M_PI * i / facets;
    const double x = c.x() + r * std::cos(a), z = c.z() + r * std::sin(a);
    m.vertices_W.emplace_back(x, c.y() - h / 2, z);
    m.vertices_W.emplace_back(x, c.y() + h / 2, z);
  }
  const auto bottom = static_cast<std::uint32_t>(m.vertices_W.size());
  m.vertices_W.emplace_back(c.x(), c.y() - h / 2, c.z());
  m.vertices_W.emplace_back(c.x(), c.y() + h / 2, c.z());
  const std::uint32_t top = bottom + 1;
  for (int i = 0; i < facets; ++i) {
    const auto j = static_cast<std::uint32_t>((i + 1) % facets);
    const auto b0 = static_cast<std::uint32_t>(2 * i), t0 = b0 + 1, b1 = 2 * j, t1 = b1 + 1;
    m.triangles.push_back({b0, t0, t1});
    m.triangles.push_back({b0, t1, b1});
    m.triangles.push_back({bottom, b0, b1});
    m.triangles.push_back({top, t1, t0});
  }
  return m;
}

TriangleMesh makePlane(const Vec3d& c, const Vec3d& normal, double w, double h) {
  const Vec3d n = normal.normalized();
  const Vec3d ref = std::abs(n.y()) > 0.9 ? Vec3d::UnitX() : Vec3d::UnitY();
  const Vec3d u = n.cross(ref).normalized();
  const Vec3d v = n.cross(u);
  TriangleMesh m;
  for (int i = 0; i < 4; ++i) {
    const double su = (i & 1) ? 0.5 : -0.5, sv = (i & 2) ? 0.5 : -0.5;
    m.vertices_W.push_back((c + u * (su * w) + v * (sv * h)).cast<float>());
  }
  m.triangles = {{0, 1, 3}, {0, 3, 2}};
  return m;
}

}  // namespace mabdi
