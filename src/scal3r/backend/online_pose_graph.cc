#include "scal3r/backend/online_pose_graph.h"

#include <algorithm>
#include <cstdlib>
#include <unordered_set>

#include "scal3r/backend/scal3r_factors.h"
#include "scal3r/util/logging.h"

namespace scal3r {

PoseGraphOptimizerOptions OnlinePoseGraphOptions::WindowDefaults() {
  PoseGraphOptimizerOptions o;
  o.max_iterations = 3;
  o.function_tolerance = 1e-6;
  return o;
}

PoseGraphOptimizerOptions OnlinePoseGraphOptions::GlobalDefaults() {
  PoseGraphOptimizerOptions o;
  o.max_iterations = 15;
  o.function_tolerance = 1e-6;
  return o;
}

bool OnlinePoseGraphOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(window_size, 1);
  SCAL3R_CHECK_OPTION_GE(loop_gap, 1);
  SCAL3R_CHECK_OPTION_GE(global_every, 0);
  return window.Check() && global.Check() && finalize.Check();
}

OnlinePoseGraph::OnlinePoseGraph(const OnlinePoseGraphOptions& options) : options_(options) {
  SCAL3R_THROW_CHECK(options_.Check()) << "invalid OnlinePoseGraphOptions";
  if (options_.background) worker_ = std::thread([this] { WorkerLoop(); });
}

OnlinePoseGraph::~OnlinePoseGraph() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  cv_.notify_all();
  if (worker_.joinable()) worker_.join();
}

void OnlinePoseGraph::AddFactor(const PoseGraphFactor& factor) {
  factors_.push_back(factor);
  const PoseGraphFactor* f = &factors_.back();
  factors_of_node_[f->a].push_back(f);
  if (f->b != f->a) factors_of_node_[f->b].push_back(f);
  const size_t pa = position_.at(f->a), pb = position_.at(f->b);
  if ((pa > pb ? pa - pb : pb - pa) > static_cast<size_t>(options_.loop_gap)) {
    want_global_ = true;
    if (f->kind == PoseGraphFactor::Kind::kBetween) new_loops_.push_back(f);
  }
}

void OnlinePoseGraph::DistributeLoopCorrection(const PoseGraphFactor& loop) {
  // Older end r, newer end t; the loop says x_t = x_r * r_from_t.
  const bool a_older = position_.at(loop.a) < position_.at(loop.b);
  const node_t r = a_older ? loop.a : loop.b;
  const node_t t = a_older ? loop.b : loop.a;
  const Rigid3d r_from_t = a_older ? loop.measured : loop.measured.Inverse();
  const Rigid3d target = values_.at(r) * r_from_t;
  const Vector6d xi = (target * values_.at(t).Inverse()).Log();  // world-frame correction
  const size_t pr = position_.at(r), pt = position_.at(t);
  for (size_t k = pr + 1; k < order_.size(); ++k) {
    const double alpha = k >= pt ? 1.0 : static_cast<double>(k - pr) / static_cast<double>(pt - pr);
    Rigid3d& x = values_.at(order_[k]);
    x = Rigid3d::Exp(alpha * xi) * x;
  }
  ++generation_;
}

OnlinePoseGraph::Job OnlinePoseGraph::MakeJob() const {
  Job job;
  job.values = values_;
  job.factors.reserve(factors_.size());
  for (const PoseGraphFactor& f : factors_) job.factors.push_back(&f);
  job.first_node = order_.front();
  job.last_node = order_.back();
  job.generation = generation_;
  return job;
}

void OnlinePoseGraph::ApplyResult(Result result) {
  const auto it = values_.find(result.last_node);
  // Correction of the newest node the solve saw, for the nodes added since.
  const Rigid3d correction = result.values.at(result.last_node) * it->second.Inverse();
  const size_t last_position = position_.at(result.last_node);
  for (size_t k = last_position + 1; k < order_.size(); ++k) {
    Rigid3d& x = values_.at(order_[k]);
    x = correction * x;
  }
  for (auto& [id, x] : result.values) values_.at(id) = x;
  ++globals_applied_;
}

void OnlinePoseGraph::WorkerLoop() {
  while (true) {
    Job job;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      cv_.wait(lock, [this] { return stop_ || job_.has_value(); });
      if (stop_) return;
      job = std::move(*job_);
      job_.reset();
    }
    std::vector<node_t> variables;
    variables.reserve(job.values.size());
    for (const auto& [id, x] : job.values) {
      (void)x;
      if (id != job.first_node) variables.push_back(id);
    }
    PoseGraphOptimizer(options_.global).Optimize(&job.values, job.factors, variables);
    {
      std::lock_guard<std::mutex> lock(mutex_);
      result_ = Result{std::move(job.values), job.last_node, job.generation};
      busy_ = false;
    }
    cv_.notify_all();
  }
}

OnlineUpdateResult OnlinePoseGraph::Update(node_t id, const Rigid3d& initial,
                                           const std::vector<PoseGraphFactor>& factors) {
  SCAL3R_THROW_CHECK(values_.count(id) == 0) << "node " << id << " inserted twice";
  OnlineUpdateResult out;
  // A finished background solve is applied before the new node arrives.
  if (options_.background) {
    std::optional<Result> result;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      result.swap(result_);
    }
    // A solve that started before the latest loop correction would undo it: drop it (a newer
    // one is scheduled below).
    if (result.has_value() && result->generation == generation_) {
      ApplyResult(std::move(*result));
      out.global_applied = true;
    } else if (result.has_value()) {
      want_global_ = true;
    }
  }
  values_[id] = initial;
  position_[id] = order_.size();
  order_.push_back(id);

  // New factors and queued ones whose nodes now exist.
  bool touched = false;
  std::vector<PoseGraphFactor> still_queued;
  const auto enter_or_queue = [&](const PoseGraphFactor& f) {
    if (values_.count(f.a) && values_.count(f.b)) {
      AddFactor(f);
      ++out.factors_added;
      touched = touched || f.a == id || f.b == id;
    } else {
      still_queued.push_back(f);
    }
  };
  for (const PoseGraphFactor& f : factors) {
    SCAL3R_THROW_CHECK(f.a == id || f.b == id || (values_.count(f.a) && values_.count(f.b)))
        << "factor " << f.a << " -> " << f.b << " involves neither the new node " << id
        << " nor known nodes";
    enter_or_queue(f);
  }
  for (const PoseGraphFactor& f : queued_) enter_or_queue(f);
  queued_.swap(still_queued);
  if (!touched && options_.weak_prior_for_isolated_nodes) {
    AddFactor(WeakPrior(id, initial));
    ++out.factors_added;
  }
  if (options_.distribute_loop_corrections) {
    for (const PoseGraphFactor* loop : new_loops_) DistributeLoopCorrection(*loop);
  }
  new_loops_.clear();

  // Window solve over the most recent nodes.
  const size_t w = std::min<size_t>(static_cast<size_t>(options_.window_size), order_.size());
  std::vector<node_t> window(order_.end() - static_cast<long>(w), order_.end());
  if (order_.size() > 1 && window.front() == order_.front()) window.erase(window.begin());
  // The window's factors once each, in the order the nodes and their factors were added: never in
  // pointer order, which depends on the heap's layout and would make the solve's summation order
  // (and so its last bits) differ between processes.
  std::vector<const PoseGraphFactor*> window_factors;
  std::unordered_set<const PoseGraphFactor*> in_window;
  for (const node_t n : window) {
    const auto it = factors_of_node_.find(n);
    if (it == factors_of_node_.end()) continue;
    for (const PoseGraphFactor* f : it->second) {
      if (in_window.insert(f).second) window_factors.push_back(f);
    }
  }
  if (!window.empty()) {
    out.window = PoseGraphOptimizer(options_.window).Optimize(&values_, window_factors, window);
  }

  // Global solves after loops and periodically.
  ++updates_since_global_;
  if (options_.global_every > 0 && updates_since_global_ >= options_.global_every) want_global_ = true;
  if (want_global_ && order_.size() > 1) {
    if (options_.background) {
      std::lock_guard<std::mutex> lock(mutex_);
      if (!busy_) {
        job_ = MakeJob();
        busy_ = true;
        want_global_ = false;
        updates_since_global_ = 0;
        out.global_scheduled = true;
        cv_.notify_all();
      }
    } else {
      Job job = MakeJob();
      std::vector<node_t> variables(order_.begin() + 1, order_.end());
      PoseGraphOptimizer(options_.global).Optimize(&job.values, job.factors, variables);
      ApplyResult(Result{std::move(job.values), job.last_node, job.generation});
      want_global_ = false;
      updates_since_global_ = 0;
      out.global_scheduled = out.global_applied = true;
    }
  }
  return out;
}

const Rigid3d& OnlinePoseGraph::Estimate(node_t id) const {
  const auto it = values_.find(id);
  SCAL3R_THROW_CHECK(it != values_.end()) << "no estimate for node " << id;
  return it->second;
}

double OnlinePoseGraph::Cost() const {
  double cost = 0.0;
  for (const PoseGraphFactor& f : factors_) cost += FactorCost(f, values_.at(f.a), values_.at(f.b));
  return cost;
}

PoseGraph OnlinePoseGraph::ToPoseGraph() const {
  PoseGraph graph;
  for (const auto& [id, x] : values_) graph.SetNode(id, x);
  for (const PoseGraphFactor& f : factors_) graph.AddFactor(f);
  return graph;
}

PoseGraphOptimizerSummary OnlinePoseGraph::Finalize() {
  if (options_.background) {
    std::unique_lock<std::mutex> lock(mutex_);
    cv_.wait(lock, [this] { return !busy_; });
    if (result_.has_value()) {
      Result result = std::move(*result_);
      result_.reset();
      lock.unlock();
      if (result.generation == generation_) ApplyResult(std::move(result));
    }
  }
  std::vector<const PoseGraphFactor*> all;
  all.reserve(factors_.size());
  for (const PoseGraphFactor& f : factors_) all.push_back(&f);
  const std::vector<node_t> variables(order_.begin() + (order_.empty() ? 0 : 1), order_.end());
  return PoseGraphOptimizer(options_.finalize).Optimize(&values_, all, variables);
}

}  // namespace scal3r
