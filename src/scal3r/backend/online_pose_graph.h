// The online pose-graph optimizer that replaces the reference's iSAM2 (docs/backend.md).
//
// Usage pattern of the reference: insert a node with its factors, update, read back the estimates
// of some nodes (the reference buffer), and optimise everything to convergence at the end.
// Per update the cost is bounded: a Levenberg-Marquardt solve over a window of the most recent
// nodes (older nodes held at their estimates). Global consistency comes from full solves in a
// background thread, scheduled after loop edges (and every `global_every` updates); their result is
// applied at the start of a later update, nodes added meanwhile are moved along with the
// correction of the last node the solve saw, and loops that arrived meanwhile are spread again
// over the result. Finalize() waits for the worker and solves the whole graph to convergence.
#pragma once

#include <condition_variable>
#include <deque>
#include <list>
#include <map>
#include <mutex>
#include <optional>
#include <thread>
#include <unordered_map>
#include <vector>

#include "scal3r/backend/pose_graph.h"
#include "scal3r/backend/pose_graph_optimizer.h"
#include "scal3r/util/binary_archive.h"

namespace scal3r {

struct OnlinePoseGraphOptions {
  // Most recent nodes re-optimised at every update. >= 1.
  int window_size = 10;
  // A factor whose nodes were inserted more than this many updates apart is a loop edge and
  // schedules a global solve. >= 1.
  int loop_gap = 50;
  // Also schedule a global solve every this many updates; 0 disables. >= 0.
  int global_every = 1000;
  // Run global solves in a background thread (false: synchronously, inside Update).
  bool background = true;
  // A background result computed before the latest loop correction lands anyway, the loops it
  // missed spread again over it (false: dropped and a new solve scheduled; loops arriving faster
  // than a solve takes then starve the global solves). On the bench pgo stream at 15 fps: 46 vs
  // 11 solves land, online ATE 18.9 vs 18.3 m (docs/backend.md).
  bool land_outdated_solves = true;
  // On a loop edge to an old node, spread the loop's correction of the newest node along the
  // nodes in between (linearly in the tangent space), at once and in O(loop length); the global
  // solve then refines it.
  bool distribute_loop_corrections = true;
  // Add the reference's weak prior (sigma 0.5 rad / 2.0) to a node that got no factor.
  bool weak_prior_for_isolated_nodes = true;
  PoseGraphOptimizerOptions window = WindowDefaults();
  PoseGraphOptimizerOptions global = GlobalDefaults();
  PoseGraphOptimizerOptions finalize = FinalizeDefaults();  // to convergence

  bool Check() const;
  static PoseGraphOptimizerOptions WindowDefaults();
  static PoseGraphOptimizerOptions GlobalDefaults();
  // To convergence: up to 100 iterations, stopping when a step lowers the cost by less than 1e-8
  // of it. IRLS with Huber converges linearly; with a contraction of at most 0.99 per step the cost
  // is then within 1e-6 of the optimum (on the bench pgo stream: 0.95, ~2e-7).
  static PoseGraphOptimizerOptions FinalizeDefaults();
};

struct OnlineUpdateResult {
  int factors_added = 0;      // factors that entered the graph in this update (queued ones too)
  bool global_applied = false;
  bool global_scheduled = false;
  PoseGraphOptimizerSummary window;
};

class OnlinePoseGraph {
 public:
  explicit OnlinePoseGraph(const OnlinePoseGraphOptions& options);
  ~OnlinePoseGraph();
  OnlinePoseGraph(const OnlinePoseGraph&) = delete;
  OnlinePoseGraph& operator=(const OnlinePoseGraph&) = delete;

  // Inserts node `id` (new) with `initial` and the factors that arrived with it. A factor whose
  // other node does not exist yet is queued and enters when that node is inserted. The first
  // node is held fixed by global solves; give it an anchor prior as the reference does.
  OnlineUpdateResult Update(node_t id, const Rigid3d& initial,
                            const std::vector<PoseGraphFactor>& factors);

  // Node `id` leaves the graph and becomes a fixed offset to `anchor` (an older node that stays:
  // its keyframe), as keyframe-based SLAM keeps its non-keyframes; memory stays bounded by the
  // nodes kept. Each factor of `id` is re-expressed exactly on `anchor` under that rigid attachment
  // (the residual is the same function of the poses) and kept when it is the only factor between
  // `anchor` and its other node, else dropped (its information is the approximation; the graph
  // stays connected). Applied at the next Update once `id` is outside the window (a background
  // solve running then still sees the node; its result skips it); the first node never leaves. Throws for an unknown id or
  // anchor, or an anchor that has left.
  void Retire(node_t id, node_t anchor);

  // Current estimate of a node (throws for unknown ids); a retired node's follows its anchor.
  Rigid3d Estimate(node_t id) const;
  // The nodes in the graph (retired ones are not).
  const std::map<node_t, Rigid3d>& estimates() const { return values_; }
  const std::vector<node_t>& insertion_order() const { return order_; }
  size_t num_retired() const { return retired_.size(); }
  size_t num_factors() const { return factors_.size(); }
  int num_global_solves_applied() const { return globals_applied_; }
  // Total cost (sum of factor costs) of the current estimates.
  double Cost() const;
  // The graph as a PoseGraph (copies).
  PoseGraph ToPoseGraph() const;

  // The whole state (nodes, factors, retirements, queued factors, schedule) into a run checkpoint,
  // after waiting for a running background solve (its result is saved as pending and applied at the
  // first Update after Load, as it would have been). Load restores it into a graph made with the
  // same options that has seen no Update; the results then continue bit for bit.
  void Save(BinaryWriter& w);
  void Load(BinaryReader& r);

  // Waits for background work, applies it, then solves the whole graph to convergence (first
  // node fixed).
  PoseGraphOptimizerSummary Finalize();

 private:
  struct Job {
    std::map<node_t, Rigid3d> values;
    std::vector<const PoseGraphFactor*> factors;
    node_t first_node = 0;  // held fixed
    node_t last_node = 0;
    int generation = 0;     // loop corrections applied before the job was made
  };
  struct Result {
    std::map<node_t, Rigid3d> values;
    node_t last_node = 0;
    int generation = 0;
  };

  using FactorList = std::list<PoseGraphFactor>;
  // `moved`: a factor re-expressed by a retirement (no new information: not a new loop edge).
  void AddFactor(const PoseGraphFactor& factor, bool moved = false);
  void ApplyRetirements();
  void RetireNow(node_t id, node_t anchor);
  // Index in order_ of the first node inserted after `position`.
  size_t FirstAfter(size_t position) const;
  void DistributeLoopCorrection(const PoseGraphFactor& loop);
  Job MakeJob() const;
  // Whether a finished background result is applied: always when it saw the latest loop
  // correction, else as land_outdated_solves says.
  bool Lands(const Result& result) const {
    return options_.land_outdated_solves || result.generation == generation_;
  }
  void ApplyResult(Result result);
  void WorkerLoop();

  OnlinePoseGraphOptions options_;
  FactorList factors_;  // stable addresses: the worker reads them by pointer
  FactorList graveyard_;  // factors of retired nodes a background solve may still read
  std::unordered_map<node_t, std::vector<FactorList::iterator>> factors_of_node_;
  std::unordered_map<node_t, size_t> position_;  // insertion index (kept nodes)
  size_t next_position_ = 0;
  std::vector<node_t> order_;                    // kept nodes in insertion order
  std::map<node_t, Rigid3d> values_;
  struct Retired {
    node_t anchor;
    Rigid3d anchor_from_node;
  };
  std::unordered_map<node_t, Retired> retired_;
  std::vector<std::pair<node_t, node_t>> to_retire_;  // (id, anchor) waiting for ApplyRetirements
  std::vector<PoseGraphFactor> queued_;
  bool want_global_ = false;
  int updates_since_global_ = 0;
  int globals_applied_ = 0;
  int generation_ = 0;  // loop corrections applied so far
  std::vector<const PoseGraphFactor*> new_loops_;
  // Background mode: each loop corrected, with the generation it made, until no solve can have
  // missed it (ApplyResult spreads the ones a solve missed again).
  std::deque<std::pair<int, PoseGraphFactor>> loop_log_;

  std::mutex mutex_;
  std::condition_variable cv_;
  std::optional<Job> job_;
  std::optional<Result> result_;
  bool busy_ = false;
  bool stop_ = false;
  std::thread worker_;
};

}  // namespace scal3r
