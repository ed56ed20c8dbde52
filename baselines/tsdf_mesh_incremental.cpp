// Incremental meshing (mesh_update "incremental"): each leaf node's triangles, made by the leaf's
// own mesher bit for bit as volumeToMesh makes them, re-made for the leaves a frame changed and
// their neighbours, and assembled into one mesh.
#include <array>
#include <cstring>

#include <openvdb/tools/VolumeToMesh.h>

#include "baselines/tsdf_vdb.hpp"
#include "core/errors.hpp"
#include "core/timing.hpp"

namespace mabdi {
namespace tsdf_detail {
namespace {

// The n-th of the 27 leaves around (and including, n = 13) the leaf at origin o.
Coord neighbourLeaf(const Coord& o, int n) {
  return Coord(o.x() + (n % 3 - 1) * kLeafDim, o.y() + (n / 3 % 3 - 1) * kLeafDim, o.z() + (n / 9 - 1) * kLeafDim);
}

}  // namespace

// A polygon reads the voxels one step around its own, and a voxel's mask the weights one step up.
std::vector<std::uint64_t> leavesToRemesh(std::vector<std::uint64_t> dirty, const FloatTree& wtree,
                                          const std::unordered_map<std::uint64_t, LeafMesh>& meshed) {
  std::sort(dirty.begin(), dirty.end());
  dirty.erase(std::unique(dirty.begin(), dirty.end()), dirty.end());
  std::vector<std::uint64_t> todo;
  todo.reserve(dirty.size() * 2);
  for (std::uint64_t k : dirty)
    for (int n = 0; n < 27; ++n) {
      const Coord q = neighbourLeaf(leafOrigin(k), n);
      const std::uint64_t qk = leafKeyOfVoxel(q.x(), q.y(), q.z());
      if (wtree.probeConstLeaf(q) || meshed.count(qk)) todo.push_back(qk);
    }
  std::sort(todo.begin(), todo.end());
  todo.erase(std::unique(todo.begin(), todo.end()), todo.end());
  return todo;
}

namespace {
namespace vtm = openvdb::tools::volume_to_mesh_internal;

// One leaf's polygons, the same as volumeToMesh (isovalue 0, no adaptivity) makes them for that
// leaf's voxels under the surface mask, without its trees. volumeToMesh makes a quad for each
// masked voxel v and each of its +x, +y and +z edges with a sign change, from one point in each
// of the four cells around that edge (a cell spans v .. v + 1; the point is the mean of the edge
// crossings of the cell's edge group that holds this edge, after the ambiguous-face correction of
// the cell's signs). Here the cells are computed by the header's own functions, so the points are
// bit for bit the same. The leaf's polygons read cells from o - 1 to o + 7 and values from o - 2
// to o + 9: its 26 neighbours' (leavesToRemesh).
class LeafMesher {
 public:
  explicit LeafMesher(const FloatGrid& tsdf) : acc_(tsdf.tree()), xform_(tsdf.transform()) {}

  LeafMesh mesh(const Coord& o, const VoxelMask& mask) {
    LeafMesh out;
    ++gen_;
    o_ = o;
    const FloatLeaf* leaf = acc_.probeConstLeaf(o);
    std::array<float, 8> v;
    for (auto it = mask.beginOn(); it; ++it) {
      const openvdb::Index pos = it.pos();
      const Coord local = FloatLeaf::offsetToLocalCoord(pos);
      const Coord ijk = o + local;
      if (leaf && vtm::isInternalLeafCoord<FloatLeaf>(local))
        vtm::getCellVertexValues(*leaf, pos, v);
      else
        vtm::getCellVertexValues(acc_, ijk, v);
      const std::uint8_t s = vtm::computeSignFlags(v, 0.f);
      if (s == 0 || s == 0xFF) continue;
      const bool inside = s & 0x01;
      // The voxel's own cell, from the values just read (its points are needed below).
      Cell& own = cellAt(ijk);
      if (own.gen != gen_) fill(own, ijk, v);
      // Corners 1, 4 and 3 are v + x, v + y and v + z; the cells around each edge and the edge's
      // index in each cell's numbering are volumeToMesh's.
      if (inside != ((s & 0x02) != 0))
        quad(out, {point(ijk, 1), point(ijk.offsetBy(0, -1, 0), 5), point(ijk.offsetBy(0, -1, -1), 7), point(ijk.offsetBy(0, 0, -1), 3)}, inside);
      if (inside != ((s & 0x10) != 0))
        quad(out, {point(ijk, 9), point(ijk.offsetBy(0, 0, -1), 12), point(ijk.offsetBy(-1, 0, -1), 11), point(ijk.offsetBy(-1, 0, 0), 10)}, inside);
      if (inside != ((s & 0x08) != 0))
        quad(out, {point(ijk, 4), point(ijk.offsetBy(0, -1, 0), 8), point(ijk.offsetBy(-1, -1, 0), 6), point(ijk.offsetBy(-1, 0, 0), 2)}, !inside);
    }
    out.points = std::move(used_);
    out.keys = std::move(keys_);
    used_.clear();
    keys_.clear();
    return out;
  }

 private:
  static constexpr int kSpan = kLeafDim + 1;  // cells o - 1 .. o + 7 on each axis
  struct Cell {
    std::uint64_t gen = 0;
    std::uint8_t signs = 0, n = 0;
    Vec3f p[4];
    std::uint64_t id_gen[4] = {0, 0, 0, 0};
    std::uint32_t id[4] = {0, 0, 0, 0};
  };

  Cell& cellAt(const Coord& c) {
    const int idx = ((c.x() - o_.x() + 1) * kSpan + (c.y() - o_.y() + 1)) * kSpan + (c.z() - o_.z() + 1);
    return cells_[static_cast<std::size_t>(idx)];
  }

  // The leaf-local index of the point of cell c for edge e (1..12), computed on first use.
  std::uint32_t point(const Coord& c, int e) {
    Cell& cell = cellAt(c);
    if (cell.gen != gen_) {
      std::array<float, 8> fv;
      vtm::getCellVertexValues(acc_, c, fv);
      fill(cell, c, fv);
    }
    const int g = vtm::sEdgeGroupTable[cell.signs][0] > 1 ? vtm::sEdgeGroupTable[cell.signs][e] - 1 : 0;
    if (g < 0 || g >= cell.n) throw Error("tsdf: incremental meshing found no point for a cell's edge; hint: set mesh_update to \"full\"");
    if (cell.id_gen[g] != gen_) {
      cell.id_gen[g] = gen_;
      cell.id[g] = static_cast<std::uint32_t>(used_.size());
      used_.push_back(cell.p[g]);
      keys_.push_back(PointKey{static_cast<std::uint32_t>(c.x()), static_cast<std::uint32_t>(c.y()),
                               static_cast<std::uint32_t>(c.z()) * 4u + static_cast<std::uint32_t>(g)});
    }
    return cell.id[g];
  }

  // Cell c's corrected signs and points from its 8 corner values.
  void fill(Cell& cell, const Coord& c, const std::array<float, 8>& fv) {
    cell.gen = gen_;
    std::uint8_t s = vtm::computeSignFlags(fv, 0.f);
    cell.n = 0;
    if (s != 0 && s != 0xFF) {
      if (const std::uint8_t amb = vtm::sAmbiguousFace[s]) vtm::correctCellSigns(s, amb, acc_, c, 0.f);
      std::array<double, 8> dv;
      for (int i = 0; i < 8; ++i) dv[i] = static_cast<double>(fv[i]);
      std::array<openvdb::Vec3d, 4> pts;
      cell.n = static_cast<std::uint8_t>(vtm::computeCellPoints(pts, dv, s, 0.0));
      for (int i = 0; i < cell.n; ++i) {
        const openvdb::Vec3d w = xform_.indexToWorld(pts[i] + c.asVec3d());
        cell.p[i] = Vec3f(static_cast<float>(w[0]), static_cast<float>(w[1]), static_cast<float>(w[2]));
      }
    }
    cell.signs = s;
  }

  // A quad as volumeToMesh orders it (reversed where the edge starts inside, for z where it
  // starts outside), split as meshUnderMask splits it.
  static void quad(LeafMesh& out, std::array<std::uint32_t, 4> q, bool reverse) {
    if (reverse) std::swap(q[0], q[3]), std::swap(q[1], q[2]);
    out.tris.push_back({q[0], q[1], q[2]});
    out.tris.push_back({q[0], q[2], q[3]});
  }

  FloatGrid::ConstAccessor acc_;
  const openvdb::math::Transform& xform_;
  Coord o_;
  std::uint64_t gen_ = 0;
  std::vector<Cell> cells_ = std::vector<Cell>(kSpan * kSpan * kSpan);
  std::vector<Vec3f> used_;
  std::vector<PointKey> keys_;
};

}  // namespace

std::vector<LeafMesh> meshLeaves(const std::vector<std::uint64_t>& todo, const FloatGrid& tsdf, const FloatGrid& weight,
                                 float min_w) {
  std::vector<LeafMesh> fresh(todo.size());
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, todo.size(), 16), [&](const tbb::blocked_range<std::size_t>& br) {
    LeafMesher mesher(tsdf);
    auto wa = weight.getConstUnsafeAccessor();
    for (std::size_t i = br.begin(); i < br.end(); ++i) {
      const Coord o = leafOrigin(todo[i]);
      const FloatLeaf* wl = weight.tree().probeConstLeaf(o);
      if (!wl) continue;
      const VoxelMask m = surfaceMaskOfLeaf(*wl, wa, min_w);
      if (!m.isOff()) fresh[i] = mesher.mesh(o, m);
    }
  });
  return fresh;
}

}  // namespace tsdf_detail

using namespace tsdf_detail;

TsdfMapper::LeafUpdate TsdfMapper::updateLeafMeshes() {
  LeafUpdate u;
  Impl& m = *impl_;
  if (m.dirty.empty()) return u;
  auto t0 = Clock::now();
  auto lap = [&t0](double& ms) {
    ms = msSince(t0);
    t0 = Clock::now();
  };
  const std::vector<std::uint64_t> todo = leavesToRemesh(std::move(m.dirty), m.weight->tree(), m.leaf_meshes);
  m.dirty.clear();
  u.leaves = todo.size();
  lap(u.select_ms);
  std::vector<LeafMesh> fresh = meshLeaves(todo, *m.tsdf, *m.weight, static_cast<float>(params_.min_weight));
  lap(u.mesher_ms);
  // Replace the triangles of every re-meshed leaf (in place: a leaf keeps its map node), and the
  // points that leave and enter, in two batches.
  std::vector<PointKey> gone, come;
  for (std::size_t i = 0; i < todo.size(); ++i) {
    LeafMesh& f = fresh[i];
    auto it = m.leaf_meshes.find(todo[i]);
    if (it == m.leaf_meshes.end()) {
      if (f.tris.empty()) continue;
      it = m.leaf_meshes.emplace(todo[i], LeafMesh{}).first;
    }
    LeafMesh& old = it->second;
    // Where the leaf uses the same points as before (moved or not), the table stays as it is.
    const bool same_points = old.keys.size() == f.keys.size() &&
                             std::memcmp(old.keys.data(), f.keys.data(), f.keys.size() * sizeof(PointKey)) == 0;
    if (!same_points) {
      gone.insert(gone.end(), old.keys.begin(), old.keys.end());
      come.insert(come.end(), f.keys.begin(), f.keys.end());
    }
    u.faces_replaced += old.tris.size();
    u.faces_remeshed += f.tris.size();
    m.leaf_faces = m.leaf_faces - old.tris.size() + f.tris.size();
    m.leaf_bytes = m.leaf_bytes - old.bytes() + f.bytes();
    if (f.tris.empty()) {
      m.leaf_meshes.erase(it);
    } else {
      std::swap(old, f);
    }
  }
  m.point_uses.removeAll(gone);
  m.point_uses.addAll(come);
  m.mesh_faces = m.leaf_faces;
  m.mesh_vertices = m.point_uses.size();
  ++m.surface_version;
  lap(u.store_ms);
  return u;
}

TriangleMesh TsdfMapper::assembleLeafMeshes() const {
  std::vector<std::uint64_t> keys;
  keys.reserve(impl_->leaf_meshes.size());
  for (const auto& kv : impl_->leaf_meshes) keys.push_back(kv.first);
  std::sort(keys.begin(), keys.end());
  TriangleMesh out;
  out.triangles.reserve(impl_->leaf_faces);
  out.vertices_W.reserve(impl_->point_uses.size());
  PointCounts index;  // here, by the point's identity: 1 + its vertex index
  index.reserve(impl_->point_uses.size());
  std::vector<std::uint32_t> global;
  for (std::uint64_t k : keys) {
    const LeafMesh& lm = impl_->leaf_meshes.at(k);
    global.resize(lm.points.size());
    for (std::size_t i = 0; i < lm.points.size(); ++i) {
      const std::uint32_t next = static_cast<std::uint32_t>(out.vertices_W.size()) + 1;
      const std::uint32_t got = index.getOrSet(lm.keys[i], next);
      if (got == next) out.vertices_W.push_back(lm.points[i]);
      global[i] = got - 1;
    }
    for (const auto& t : lm.tris) out.triangles.push_back({global[t[0]], global[t[1]], global[t[2]]});
  }
  return out;
}

}  // namespace mabdi
