// The shipped SE-Sync graphs ($SCAL3R_POSEGRAPH_DATA, default ../shared/data/posegraphs): the
// initial cost in the Ceres convention and the optimum reached from the file's poses, against
// Ceres 2.1 with correct weighting (expected.json), to 1e-4 relative.
#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "scal3r/backend/g2o_graph.h"
#include "scal3r/backend/pose_graph_optimizer.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

TEST(PosegraphOptima, ReachesCeresOptimum) {
  const auto dir = testing::DataDir("SCAL3R_POSEGRAPH_DATA", "data/posegraphs");
  SCAL3R_SKIP_IF_MISSING(dir / "expected.json");
  std::ifstream in(dir / "expected.json");
  const nlohmann::json expected = nlohmann::json::parse(in);
  ASSERT_FALSE(expected.at("graphs").empty());
  for (const auto& [name, g] : expected.at("graphs").items()) {
    SCOPED_TRACE(name);
    const G2oGraph g2o = ReadG2o(dir / g.at("file").get<std::string>());
    EXPECT_EQ(g2o.vertices.size(), g.at("vertices").get<size_t>());
    EXPECT_EQ(g2o.edges.size(), g.at("edges").get<size_t>());
    EXPECT_EQ(LowestVertexId(g2o), g.at("fixed_vertex_id").get<node_t>());
    PoseGraph graph = PoseGraphFromG2o(g2o, G2oPoseGraphOptions());
    const double initial = g.at("initial_cost").at("correct_weighting").get<double>();
    EXPECT_NEAR(graph.Cost(), initial, 1e-9 * initial);
    const auto summary = PoseGraphOptimizer(PoseGraphOptimizerOptions()).Optimize(&graph, {LowestVertexId(g2o)});
    const double optimum = g.at("ceres_correct_weighting").at("final_cost").get<double>();
    EXPECT_TRUE(summary.converged) << summary.message;
    EXPECT_NEAR(summary.final_cost, optimum, 1e-4 * optimum);
    EXPECT_NEAR(graph.Cost(), summary.final_cost, 1e-9 * optimum);
  }
}

}  // namespace
}  // namespace scal3r
