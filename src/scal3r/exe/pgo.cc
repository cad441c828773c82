// scal3r pgo: optimise a g2o 3-D pose graph from its initial values (lowest id fixed) and report
// the cost in the Ceres pose_graph_3d convention with correct weighting, 1/2 sum e^T info e.
#include <cstdio>
#include <string>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "scal3r/backend/g2o_graph.h"
#include "scal3r/backend/pose_graph_optimizer.h"
#include "scal3r/exe/command.h"
#include "scal3r/io/g2o_io.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/process_stats.h"

namespace scal3r {

int RunPgo(int argc, char** argv) {
  CLI::App app("Optimise a g2o pose graph (VERTEX_SE3:QUAT / EDGE_SE3:QUAT) from its initial "
               "values with the lowest vertex id fixed.",
               "scal3r pgo");
  std::string g2o_path, out_path, json_path;
  int max_iterations = 100;
  app.add_option("--g2o", g2o_path, "Input g2o file")->required();
  app.add_option("--out", out_path, "Write the optimised graph (g2o)");
  app.add_option("--json", json_path,
                 "Write {initial_cost, final_cost, iterations, seconds, converged}");
  app.add_option("--max-iterations", max_iterations, "Levenberg-Marquardt iteration limit")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  if (const auto code = ParseCommandLine(app, argc, argv)) return *code;
  return RunGuarded([&] {
    SetOpenBlasThreads(1);  // the solver's BLAS calls are too small for OpenBLAS's threads
    const G2oGraph g2o = ReadG2o(g2o_path);
    PoseGraph graph = PoseGraphFromG2o(g2o, G2oPoseGraphOptions());
    PoseGraphOptimizerOptions options;
    options.max_iterations = max_iterations;
    const PoseGraphOptimizerSummary s =
        PoseGraphOptimizer(options).Optimize(&graph, {LowestVertexId(g2o)});
    std::printf("%s: %zu vertices, %zu edges, vertex %lld fixed\n", g2o_path.c_str(),
                g2o.vertices.size(), g2o.edges.size(), static_cast<long long>(LowestVertexId(g2o)));
    std::printf("  initial cost  %.10g\n  final cost    %.10g\n  iterations    %d (%d successful)\n"
                "  time          %.3f s\n  converged     %s (%s)\n",
                s.initial_cost, s.final_cost, s.iterations, s.successful_steps, s.seconds,
                s.converged ? "yes" : "no", s.message.c_str());
    if (!out_path.empty()) WriteG2o(out_path, WithPoses(g2o, graph));
    if (!json_path.empty()) {
      nlohmann::ordered_json j;
      j["initial_cost"] = s.initial_cost;
      j["final_cost"] = s.final_cost;
      j["iterations"] = s.iterations;
      j["seconds"] = s.seconds;
      j["converged"] = s.converged;
      WriteFileAtomically(json_path, j.dump(2) + "\n");
    }
    return kExitSuccess;
  });
}

}  // namespace scal3r
