#include "scal3r/backend/g2o_graph.h"

#include <Eigen/Cholesky>

#include "scal3r/util/logging.h"

namespace scal3r {

Matrix6d SwapTranslationRotationBlocks(const Matrix6d& information) {
  Matrix6d P = Matrix6d::Zero();
  P.block<3, 3>(0, 3).setIdentity();
  P.block<3, 3>(3, 0).setIdentity();
  return P * information * P.transpose();
}

PoseGraph PoseGraphFromG2o(const G2oGraph& g2o, const G2oPoseGraphOptions& options) {
  PoseGraph graph;
  for (const G2oVertex& v : g2o.vertices) graph.SetNode(v.id, v.world_from_node);
  std::vector<size_t> bad_lines;
  for (const G2oEdge& e : g2o.edges) {
    Matrix6d info = e.information;
    if (options.residual == ResidualType::kLog) info = SwapTranslationRotationBlocks(info);
    const Eigen::LLT<Matrix6d> llt(info);
    if (llt.info() != Eigen::Success) {
      bad_lines.push_back(e.line);
      continue;
    }
    PoseGraphFactor f;
    f.kind = PoseGraphFactor::Kind::kBetween;
    f.a = e.a;
    f.b = e.b;
    f.measured = e.a_from_b;
    f.sqrt_information = llt.matrixL().transpose();
    f.residual = options.residual;
    f.robust = options.robust;
    graph.AddFactor(f);
  }
  if (!bad_lines.empty()) {
    std::string lines;
    for (size_t k = 0; k < bad_lines.size() && k < 10; ++k) lines += (k ? ", " : "") + std::to_string(bad_lines[k]);
    SCAL3R_THROW() << bad_lines.size()
                   << " edge(s) have an information matrix that is not positive definite (lines "
                   << lines << (bad_lines.size() > 10 ? ", ..." : "") << ")";
  }
  return graph;
}

node_t LowestVertexId(const G2oGraph& g2o) {
  node_t lowest = g2o.vertices.front().id;
  for (const G2oVertex& v : g2o.vertices) lowest = std::min(lowest, v.id);
  return lowest;
}

G2oGraph WithPoses(const G2oGraph& g2o, const PoseGraph& graph) {
  G2oGraph out = g2o;
  for (G2oVertex& v : out.vertices) v.world_from_node = graph.node(v.id);
  return out;
}

}  // namespace scal3r
