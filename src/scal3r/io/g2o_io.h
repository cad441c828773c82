// g2o 3-D pose graphs: "VERTEX_SE3:QUAT id x y z qx qy qz qw" and
// "EDGE_SE3:QUAT a b x y z qx qy qz qw I11 I12 ... I16 I22 ... I66" (the upper triangle of the
// 6x6 information matrix, row by row, in (translation, rotation) order; the measurement is the
// pose of b in the frame of a). Quaternions are normalised on read. Other tags (FIX, ...) are
// errors, except comments ('#') and blank lines.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "scal3r/geometry/eigen_types.h"
#include "scal3r/geometry/rigid3.h"
#include "scal3r/util/types.h"

namespace scal3r {

struct G2oVertex {
  node_t id = 0;
  Rigid3d world_from_node;
};

struct G2oEdge {
  node_t a = 0, b = 0;
  Rigid3d a_from_b;
  Matrix6d information;  // (translation, rotation) order, symmetric
  size_t line = 0;       // source line, for messages
};

struct G2oGraph {
  std::vector<G2oVertex> vertices;  // file order
  std::vector<G2oEdge> edges;       // file order
};

// Throws scal3r::Error naming file and line for malformed lines, unknown tags, duplicate vertex
// ids and edges to unknown vertices.
G2oGraph ReadG2o(const std::filesystem::path& path);
// Full precision, atomically replaced.
void WriteG2o(const std::filesystem::path& path, const G2oGraph& graph);

}  // namespace scal3r
