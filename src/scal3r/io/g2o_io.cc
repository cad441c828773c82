#include "scal3r/io/g2o_io.h"

#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <set>
#include <sstream>

#include "scal3r/io/trajectory_io.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

bool ParseNumbers(std::istringstream& s, double* out, int n) {
  for (int k = 0; k < n; ++k) {
    std::string token;
    if (!(s >> token)) return false;
    char* end = nullptr;
    out[k] = std::strtod(token.c_str(), &end);
    if (end == token.c_str() || *end != '\0' || !std::isfinite(out[k])) return false;
  }
  return true;
}

Rigid3d PoseFrom(const double* v, const std::string& where) {
  Eigen::Quaterniond q(v[6], v[3], v[4], v[5]);  // file order x y z w
  SCAL3R_THROW_CHECK(q.squaredNorm() > 1e-20) << where << ": quaternion is zero";
  return Rigid3d(q.normalized(), Eigen::Vector3d(v[0], v[1], v[2]));
}

}  // namespace

G2oGraph ReadG2o(const std::filesystem::path& path) {
  std::ifstream in(path);
  SCAL3R_THROW_CHECK(in.good()) << "cannot open " << path.string() << ": " << std::strerror(errno);
  G2oGraph graph;
  std::set<node_t> ids;
  std::string line;
  size_t number = 0;
  while (std::getline(in, line)) {
    ++number;
    const std::string where = path.string() + ":" + std::to_string(number);
    std::istringstream s(line);
    std::string tag;
    if (!(s >> tag) || tag[0] == '#') continue;
    if (tag == "VERTEX_SE3:QUAT") {
      long long id = 0;
      double v[7];
      SCAL3R_THROW_CHECK((s >> id) && ParseNumbers(s, v, 7))
          << where << ": expected VERTEX_SE3:QUAT id x y z qx qy qz qw";
      SCAL3R_THROW_CHECK(ids.insert(id).second) << where << ": vertex " << id << " defined twice";
      graph.vertices.push_back({id, PoseFrom(v, where)});
    } else if (tag == "EDGE_SE3:QUAT") {
      long long a = 0, b = 0;
      double v[7], info[21];
      SCAL3R_THROW_CHECK((s >> a >> b) && ParseNumbers(s, v, 7) && ParseNumbers(s, info, 21))
          << where << ": expected EDGE_SE3:QUAT a b x y z qx qy qz qw and 21 information values";
      SCAL3R_THROW_CHECK(ids.count(a) > 0 && ids.count(b) > 0)
          << where << ": edge " << a << " -> " << b << " refers to an undefined vertex";
      G2oEdge edge;
      edge.a = a;
      edge.b = b;
      edge.a_from_b = PoseFrom(v, where);
      edge.line = number;
      int k = 0;
      for (int r = 0; r < 6; ++r) {
        for (int c = r; c < 6; ++c) {
          edge.information(r, c) = info[k];
          edge.information(c, r) = info[k];
          ++k;
        }
      }
      graph.edges.push_back(edge);
    } else {
      SCAL3R_THROW() << where << ": unsupported g2o tag '" << tag
                     << "' (VERTEX_SE3:QUAT and EDGE_SE3:QUAT only)";
    }
  }
  SCAL3R_THROW_CHECK(!graph.vertices.empty()) << path.string() << ": no vertices";
  return graph;
}

void WriteG2o(const std::filesystem::path& path, const G2oGraph& graph) {
  std::string out;
  const auto pose = [&](const Rigid3d& T) {
    const Eigen::Quaterniond& q = T.rotation().quaternion();
    const double v[7] = {T.translation().x(), T.translation().y(), T.translation().z(),
                         q.x(), q.y(), q.z(), q.w()};
    for (double x : v) out += " " + FormatDouble(x);
  };
  for (const G2oVertex& v : graph.vertices) {
    out += "VERTEX_SE3:QUAT " + std::to_string(v.id);
    pose(v.world_from_node);
    out += "\n";
  }
  for (const G2oEdge& e : graph.edges) {
    out += "EDGE_SE3:QUAT " + std::to_string(e.a) + " " + std::to_string(e.b);
    pose(e.a_from_b);
    for (int r = 0; r < 6; ++r) {
      for (int c = r; c < 6; ++c) out += " " + FormatDouble(e.information(r, c));
    }
    out += "\n";
  }
  WriteFileAtomically(path, out);
}

}  // namespace scal3r
