// g2o graphs as PoseGraphs.
#pragma once

#include <vector>

#include "scal3r/backend/pose_graph.h"
#include "scal3r/io/g2o_io.h"

namespace scal3r {

struct G2oPoseGraphOptions {
  // kQuaternion: Ceres' pose_graph_3d residual, information in the file's (translation,
  // rotation) order, W = L^T with L L^T = information, so 1/2 |W e|^2 = 1/2 e^T info e.
  // kLog: gtsam's BetweenFactor residual; the information is permuted to (rotation, translation).
  ResidualType residual = ResidualType::kQuaternion;
  RobustKernel robust = RobustKernel::None();
};

// An information matrix with its 3x3 blocks swapped: g2o's (translation, rotation) order to gtsam's
// (rotation, translation) and back (the permutation is its own inverse).
Matrix6d SwapTranslationRotationBlocks(const Matrix6d& information);

// Every vertex becomes a node with the file's pose, every edge a between factor. Throws
// scal3r::Error listing the edges (file lines) whose information matrix is not positive definite.
PoseGraph PoseGraphFromG2o(const G2oGraph& g2o, const G2oPoseGraphOptions& options);

// The vertex with the smallest id (the gauge the Ceres example fixes).
node_t LowestVertexId(const G2oGraph& g2o);

// The g2o graph with the vertices replaced by `graph`'s node values.
G2oGraph WithPoses(const G2oGraph& g2o, const PoseGraph& graph);

}  // namespace scal3r
