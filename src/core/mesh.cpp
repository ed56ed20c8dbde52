#include "core/mesh.hpp"
#include "core/versions.hpp"

// OpenMesh's IO must be included before the mesh kernel in any unit that reads files.
#include <OpenMesh/Core/IO/MeshIO.hh>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <vector>

#include "core/atomic_file.hpp"
#include "core/errors.hpp"

namespace mabdi {

void TriangleMesh::append(const TriangleMesh& other) {
  const auto base = static_cast<std::uint32_t>(vertices_W.size());
  vertices_W.insert(vertices_W.end(), other.vertices_W.begin(), other.vertices_W.end());
  triangles.reserve(triangles.size() + other.triangles.size());
  for (const auto& t : other.triangles) triangles.push_back({t[0] + base, t[1] + base, t[2] + base});
}

void TriangleMesh::transform(const Eigen::Affine3d& T) {
  for (auto& v : vertices_W) v = (T * v.cast<double>()).cast<float>();
}

Aabb TriangleMesh::bounds() const {
  Aabb b;
  for (const auto& v : vertices_W) b.extend(v.cast<double>());
  return b;
}

double TriangleMesh::area() const {
  double a = 0;
  for (const auto& t : triangles) {
    const Vec3d p0 = vertices_W[t[0]].cast<double>();
    a += 0.5 * (vertices_W[t[1]].cast<double>() - p0).cross(vertices_W[t[2]].cast<double>() - p0).norm();
  }
  return a;
}

std::size_t omMeshBytes(const OmMesh& mesh) {
  std::size_t bytes = mesh.n_vertices() * sizeof(OpenMesh::ArrayItems::Vertex) +
                      mesh.n_edges() * sizeof(OmMesh::Edge) +
                      mesh.n_faces() * sizeof(OpenMesh::ArrayItems::Face);
  for (auto it = mesh.vprops_begin(); it != mesh.vprops_end(); ++it)
    if (*it) bytes += (*it)->size_of();
  for (auto it = mesh.hprops_begin(); it != mesh.hprops_end(); ++it)
    if (*it) bytes += (*it)->size_of();
  for (auto it = mesh.eprops_begin(); it != mesh.eprops_end(); ++it)
    if (*it) bytes += (*it)->size_of();
  for (auto it = mesh.fprops_begin(); it != mesh.fprops_end(); ++it)
    if (*it) bytes += (*it)->size_of();
  return bytes;
}

TriangleMesh toTriangleMesh(const OmMesh& mesh) {
  TriangleMesh out;
  out.vertices_W.reserve(mesh.n_vertices());
  // Deleted vertices (awaiting garbage collection) are skipped and the rest renumbered.
  const bool has_status = mesh.has_vertex_status();
  std::vector<std::uint32_t> remap(has_status ? mesh.n_vertices() : 0);
  for (const auto vh : mesh.all_vertices()) {
    if (has_status) {
      if (mesh.status(vh).deleted()) continue;
      remap[vh.idx()] = static_cast<std::uint32_t>(out.vertices_W.size());
    }
    const auto& p = mesh.point(vh);
    out.vertices_W.emplace_back(p[0], p[1], p[2]);
  }
  out.triangles.reserve(mesh.n_faces());
  for (const auto fh : mesh.faces()) {
    std::array<std::uint32_t, 3> t{};
    int k = 0;
    for (const auto vh : mesh.fv_range(fh)) {
      if (k < 3) t[k] = has_status ? remap[vh.idx()] : static_cast<std::uint32_t>(vh.idx());
      ++k;
    }
    if (k == 3) out.triangles.push_back(t);
  }
  return out;
}

void writePlyBinary(const TriangleMesh& mesh, const std::string& path) {
  writeFileAtomic(path, [&](std::ostream& out) {
    out << "ply\nformat binary_little_endian 1.0\ncomment written by mabdi-bench\n"
        << "element vertex " << mesh.vertices_W.size() << "\n"
        << "property float x\nproperty float y\nproperty float z\n"
        << "element face " << mesh.triangles.size() << "\n"
        << "property list uchar int vertex_indices\nend_header\n";
    // Whole blocks, not a write per record: append's 17.9 M faces took 2.4 s one record at a time.
    static_assert(sizeof(Vec3f) == 12, "vertices are packed xyz floats");
    out.write(reinterpret_cast<const char*>(mesh.vertices_W.data()), static_cast<std::streamsize>(12 * mesh.vertices_W.size()));
    constexpr std::size_t kRecord = 13, kBlock = 1 << 16;  // a face: count byte, three int32 indices
    std::vector<char> block(kRecord * kBlock);
    for (std::size_t f0 = 0; f0 < mesh.triangles.size(); f0 += kBlock) {
      const std::size_t n = std::min(kBlock, mesh.triangles.size() - f0);
      for (std::size_t i = 0; i < n; ++i) {
        char* rec = block.data() + kRecord * i;
        rec[0] = 3;
        const auto& t = mesh.triangles[f0 + i];
        const std::int32_t idx[3] = {static_cast<std::int32_t>(t[0]), static_cast<std::int32_t>(t[1]),
                                     static_cast<std::int32_t>(t[2])};
        std::memcpy(rec + 1, idx, 12);
      }
      out.write(block.data(), static_cast<std::streamsize>(kRecord * n));
    }
  }, /*binary=*/true);
}

namespace detail {
// OpenMesh's PLY reader can loop forever on a malformed header, so every PLY header is checked
// here first: magic, format line, known keywords, an end_header within 64 KiB, and (binary) a
// file long enough for its vertex records.
// A count read from a header, however large (no conversion to an integer type that could overflow).
std::string countText(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.0f", v);
  return buf;
}

// Stays whole: one pass over the header's lines, whose elements and sizes the body checks use.
std::string checkPlyHeader(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::string line;
  std::size_t read = 0;
  if (!std::getline(in, line) || (line != "ply" && line != "ply\r")) return "does not start with 'ply'";
  read += line.size() + 1;
  bool format = false, binary = false, end = false;
  std::size_t vertices = 0, vertex_bytes = 0;
  std::string element;
  // The least bytes the body can take, from every element's count and properties: a header that
  // promises more than the file holds would make OpenMesh allocate or loop on what it says.
  double body_min = 0, element_min = 0, element_count = 0;
  struct Element {
    std::string name;
    double count = 0;
    bool starts_with_list = false;
    int properties = 0;
  };
  std::vector<Element> elements;  // in order, for the text body's check
  auto closeElement = [&] { body_min += element_count * element_min; };
  auto type_size = [](const std::string& t) -> std::size_t {
    if (t == "char" || t == "uchar" || t == "int8" || t == "uint8") return 1;
    if (t == "short" || t == "ushort" || t == "int16" || t == "uint16") return 2;
    if (t == "int" || t == "uint" || t == "float" || t == "int32" || t == "uint32" || t == "float32") return 4;
    if (t == "double" || t == "float64") return 8;
    return 0;
  };
  while (std::getline(in, line)) {
    read += line.size() + 1;
    if (read > 65536) return "header longer than 64 KiB";
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::istringstream ss(line);
    std::string kw;
    ss >> kw;
    if (kw == "end_header") {
      end = true;
      closeElement();
      break;
    }
    if (kw == "comment" || kw == "obj_info" || kw.empty()) continue;
    std::string extra;
    if (kw == "format") {
      std::string f, v;
      ss >> f >> v;
      if (f != "ascii" && f != "binary_little_endian" && f != "binary_big_endian") return "unknown format '" + f + "'";
      if (v != "1.0" || (ss >> extra)) return "malformed format line '" + line + "' (expected 'format " + f + " 1.0')";
      format = true;
      binary = f != "ascii";
    } else if (kw == "element") {
      std::size_t n = 0;
      if (!(ss >> element >> n) || (ss >> extra)) return "malformed element line '" + line + "'";
      if (element == "vertex") vertices = n;
      closeElement();
      element_count = static_cast<double>(n);
      element_min = 0;
      elements.push_back({element, static_cast<double>(n), false, 0});
    } else if (kw == "property") {
      std::string t;
      ss >> t;
      if (element.empty()) return "a property before any element: '" + line + "'";
      if (t == "list") {
        std::string a, b, name;
        if (!(ss >> a >> b >> name) || !type_size(a) || !type_size(b) || (ss >> extra)) return "malformed property line '" + line + "'";
        if (elements.back().properties == 0) elements.back().starts_with_list = true;
        ++elements.back().properties;
        element_min += binary ? static_cast<double>(type_size(a)) : 2.0;  // at least the count
      } else {
        std::string name;
        if (!type_size(t)) return "unknown property type in '" + line + "'";
        if (!(ss >> name) || (ss >> extra)) return "malformed property line '" + line + "' (expected 'property TYPE NAME')";
        ++elements.back().properties;
        element_min += binary ? static_cast<double>(type_size(t)) : 2.0;  // a digit and a separator
        if (element == "vertex") vertex_bytes += type_size(t);
      }
    } else {
      return "unknown header keyword '" + kw + "'";
    }
  }
  if (!format) return "no format line";
  if (!end) return "no end_header";
  const auto size = std::filesystem::file_size(path);
  if (binary && size < read + vertices * vertex_bytes) return "file is truncated (shorter than its vertex records)";
  if (static_cast<double>(size) < static_cast<double>(read) + body_min)
    return "its header promises at least " + countText(body_min) + " bytes of elements, the file holds " +
           std::to_string(size - std::min<std::uintmax_t>(size, read));
  if (!binary) {
    // Text bodies: a line per element, and every face a corner count of 3 to 1000 with that many
    // vertex indices (OpenMesh's text reader loops on a count it cannot satisfy).
    double vertex_count = 0;
    for (const auto& e : elements) {
      if (e.name == "vertex") vertex_count = e.count;
      for (double i = 0; i < e.count; ++i) {
        if (!std::getline(in, line)) return "the body ends inside element '" + e.name + "'";
        std::istringstream ls(line);
        std::vector<std::string> t;
        for (std::string w; ls >> w;) t.push_back(w);
        if (static_cast<int>(t.size()) < e.properties) return "element '" + e.name + "': a line of " + std::to_string(t.size()) + " values";
        if (e.name != "face" || !e.starts_with_list) continue;
        char* stop = nullptr;
        const long k = std::strtol(t[0].c_str(), &stop, 10);
        if (*stop != '\0' || k < 3 || k > 1000 || static_cast<long>(t.size()) < 1 + k) return "a face line '" + line.substr(0, 60) + "'";
        for (long c = 1; c <= k; ++c) {
          const double id = std::strtod(t[static_cast<std::size_t>(c)].c_str(), &stop);
          if (*stop != '\0' || id < 0 || id >= vertex_count || id != std::floor(id)) return "a face corner '" + t[static_cast<std::size_t>(c)].substr(0, 30) + "' that is no vertex index";
        }
      }
    }
  }
  return "";
}

std::string checkOffHeader(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::string first;
  if (!(in >> first) || first.size() < 3 || first.compare(first.size() - 3, 3, "OFF") != 0)
    return "does not start with an OFF keyword";
  std::string word;
  std::vector<double> counts;
  bool binary = false;
  while (counts.size() < 3 && in >> word) {
    if (word == "BINARY") {
      binary = true;
      continue;
    }
    if (word[0] == '#') {
      std::getline(in, word);
      continue;
    }
    char* end = nullptr;
    const double v = std::strtod(word.c_str(), &end);
    if (*end != '\0' || !(v >= 0) || v != std::floor(v)) return "malformed counts (expected 'vertices faces edges' after OFF)";
    counts.push_back(v);
  }
  if (counts.size() < 2) return "no vertex and face counts";
  // At least "0 0 0\n" per vertex and "3 0 0 0\n" per face in text; 12 and 16 bytes in binary.
  const double need = binary ? 12 * counts[0] + 16 * counts[1] : 6 * counts[0] + 8 * counts[1];
  const auto size = std::filesystem::file_size(path);
  if (need > static_cast<double>(size))
    return "its header counts " + countText(counts[0]) + " vertices and " + countText(counts[1]) + " faces, more than its " +
           std::to_string(size) + " bytes can hold";
  return "";
}

std::string checkObjFaces(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::string line;
  long long vertices = 0, row = 0;
  while (std::getline(in, line)) {
    ++row;
    if (line.size() < 2) continue;
    if (line[0] == 'v' && (line[1] == ' ' || line[1] == '\t')) {
      ++vertices;
      continue;
    }
    if (line[0] != 'f' || (line[1] != ' ' && line[1] != '\t')) continue;
    std::istringstream ss(line.substr(2));
    std::string corner;
    int n = 0;
    while (ss >> corner) {
      char* end = nullptr;
      const long long i = std::strtoll(corner.c_str(), &end, 10);
      if (end == corner.c_str() || (*end != '\0' && *end != '/') || i == 0 || i > vertices || i < -vertices)
        return "line " + std::to_string(row) + ": face corner '" + corner + "' is not a vertex index in [1, " + std::to_string(vertices) +
               "] (or a negative one back to it)";
      ++n;
    }
    if (n < 3) return "line " + std::to_string(row) + ": a face with " + std::to_string(n) + " corners (expected at least 3)";
  }
  return "";
}
TriangleMesh readOff(const std::string& path) {
  // Text OFF read here rather than by OpenMesh, whose reader loops on some corrupt bodies.
  const std::string why = checkOffHeader(path);
  if (!why.empty()) throw IoError(path + ": corrupt OFF (" + why + ")");
  std::ifstream in(path, std::ios::binary);
  std::string line;
  std::vector<std::vector<std::string>> rows;  // non-empty, non-comment lines, as tokens
  while (std::getline(in, line)) {
    const auto hash = line.find('#');
    if (hash != std::string::npos) line.resize(hash);
    std::istringstream ss(line);
    std::vector<std::string> tokens;
    for (std::string t; ss >> t;) tokens.push_back(t);
    if (!tokens.empty()) rows.push_back(std::move(tokens));
  }
  auto fail = [&](const std::string& what) -> TriangleMesh { throw IoError(path + ": corrupt OFF (" + what + ")"); };
  if (rows.empty() || rows[0][0] != "OFF") return fail("expected the keyword OFF (text OFF only)");
  std::vector<std::string> header(rows[0].begin() + 1, rows[0].end());
  std::size_t r = 1;
  if (header.empty()) {
    if (rows.size() < 2) return fail("no counts");
    header = rows[r++];
  }
  auto number = [&](const std::string& t, double& v) {
    char* end = nullptr;
    v = std::strtod(t.c_str(), &end);
    return end != t.c_str() && *end == '\0' && std::isfinite(v);
  };
  double nv = 0, nf = 0;
  if (header.size() < 2 || !number(header[0], nv) || !number(header[1], nf) || nv < 0 || nf < 0 || nv != std::floor(nv) || nf != std::floor(nf))
    return fail("malformed counts (expected 'vertices faces edges')");
  if (static_cast<double>(rows.size()) < static_cast<double>(r) + nv + nf) return fail("fewer lines than its counts");  // before any cast
  TriangleMesh out;
  for (std::size_t i = 0; i < static_cast<std::size_t>(nv); ++i, ++r) {
    double x, y, z;
    if (rows[r].size() < 3 || !number(rows[r][0], x) || !number(rows[r][1], y) || !number(rows[r][2], z))
      return fail("vertex " + std::to_string(i) + ": expected three numbers");
    out.vertices_W.emplace_back(static_cast<float>(x), static_cast<float>(y), static_cast<float>(z));
  }
  for (std::size_t f = 0; f < static_cast<std::size_t>(nf); ++f, ++r) {
    double k = 0;
    if (!number(rows[r][0], k) || k < 3 || k != std::floor(k) || static_cast<double>(rows[r].size()) < 1 + k)
      return fail("face " + std::to_string(f) + ": expected a corner count of at least 3 and that many indices");
    std::vector<std::uint32_t> ids;
    for (std::size_t c = 1; c <= static_cast<std::size_t>(k); ++c) {
      double id = 0;
      if (!number(rows[r][c], id) || id < 0 || id >= nv || id != std::floor(id))
        return fail("face " + std::to_string(f) + ": corner '" + rows[r][c] + "' is not a vertex index below " + countText(nv));
      ids.push_back(static_cast<std::uint32_t>(id));
    }
    for (std::size_t c = 1; c + 1 < ids.size(); ++c) out.triangles.push_back({ids[0], ids[c], ids[c + 1]});
  }
  if (out.triangles.empty()) return fail("no faces (expected a triangle mesh)");
  return out;
}
}  // namespace detail

TriangleMesh readMeshFile(const std::string& path) {
  namespace fs = std::filesystem;
  requireRegularFile(path, "mesh file", "a PLY, OBJ, STL or OFF mesh");
  {
    std::ifstream probe(path, std::ios::binary);
    if (!probe) throw IoError(path + ": mesh file cannot be read");
  }
  std::string ext = fs::path(path).extension().string();
  for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  // OpenMesh's readers assert, loop or allocate on what a corrupt file says: each is checked first.
  if (ext == ".ply") {
    const std::string why = detail::checkPlyHeader(path);
    if (!why.empty()) throw IoError(path + ": corrupt PLY (" + why + "); expected a valid PLY, OBJ, STL or OFF file");
  } else if (ext == ".off") {
    return detail::readOff(path);
  } else if (ext == ".obj") {
    const std::string why = detail::checkObjFaces(path);
    if (!why.empty()) throw IoError(path + ": corrupt OBJ (" + why + ")");
  } else if (ext != ".stl") {
    throw IoError(path + ": unsupported mesh extension '" + ext + "'; expected .ply, .obj, .stl or .off");
  }
  OmMesh om;
  OpenMesh::IO::Options opt;
  if (!OpenMesh::IO::read_mesh(om, path, opt))
    throw IoError(path + ": not a readable mesh (expected a valid PLY, OBJ, STL or OFF file)");
  if (om.n_faces() == 0)
    throw IoError(path + ": mesh has no faces (expected a triangle mesh)");
  TriangleMesh out;
  out.vertices_W.reserve(om.n_vertices());
  for (const auto vh : om.all_vertices()) {
    const auto& p = om.point(vh);
    out.vertices_W.emplace_back(p[0], p[1], p[2]);
  }
  for (const auto fh : om.faces()) {
    std::vector<std::uint32_t> ids;
    for (const auto vh : om.fv_range(fh)) ids.push_back(static_cast<std::uint32_t>(vh.idx()));
    for (std::size_t k = 1; k + 1 < ids.size(); ++k) out.triangles.push_back({ids[0], ids[k], ids[k + 1]});
  }
  for (const auto& v : out.vertices_W)
    if (!v.allFinite()) throw IoError(path + ": mesh has a non-finite vertex coordinate");
  return out;
}

std::string openMeshVersion() {
  return std::to_string(OM_GET_VER) + "." + std::to_string(OM_GET_MAJ) + "." + std::to_string(OM_GET_MIN);
}
}  // namespace mabdi
