#include "scal3r/backend/online_pose_graph.h"

#include <algorithm>
#include <cstdlib>
#include <unordered_set>

#include "scal3r/backend/scal3r_factors.h"
#include "scal3r/geometry/geometry_archive.h"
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
  // In the background, beside the forward pass: one thread (Finalize, when the frames are done,
  // takes two).
  o.num_threads = 1;
  return o;
}

PoseGraphOptimizerOptions OnlinePoseGraphOptions::FinalizeDefaults() {
  PoseGraphOptimizerOptions o;
  o.function_tolerance = 1e-8;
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

void OnlinePoseGraph::AddFactor(const PoseGraphFactor& factor, bool moved) {
  factors_.push_back(factor);
  const FactorList::iterator it = std::prev(factors_.end());
  const PoseGraphFactor* f = &*it;
  factors_of_node_[f->a].push_back(it);
  if (f->b != f->a) factors_of_node_[f->b].push_back(it);
  if (moved) return;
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
  for (size_t i = FirstAfter(pr); i < order_.size(); ++i) {
    const size_t k = position_.at(order_[i]);
    const double alpha = k >= pt ? 1.0 : static_cast<double>(k - pr) / static_cast<double>(pt - pr);
    Rigid3d& x = values_.at(order_[i]);
    x = Rigid3d::Exp(alpha * xi) * x;
  }
}

size_t OnlinePoseGraph::FirstAfter(size_t position) const {
  return static_cast<size_t>(
      std::upper_bound(order_.begin(), order_.end(), position,
                       [this](size_t p, node_t n) { return p < position_.at(n); }) - order_.begin());
}

void OnlinePoseGraph::Retire(node_t id, node_t anchor) {
  SCAL3R_THROW_CHECK(values_.count(id) > 0) << "Retire: node " << id << " is not in the graph";
  SCAL3R_THROW_CHECK(values_.count(anchor) > 0) << "Retire: anchor " << anchor << " is not in the graph";
  SCAL3R_THROW_CHECK(id != anchor && id != order_.front()) << "Retire: node " << id << " cannot leave";
  to_retire_.emplace_back(id, anchor);
}

void OnlinePoseGraph::ApplyRetirements() {
  if (to_retire_.empty() || order_.empty()) return;
  // Nodes of the window stay until they are out of it.
  const size_t newest = position_.at(order_.back());
  std::vector<std::pair<node_t, node_t>> later;
  for (const auto& [id, anchor] : to_retire_) {
    if (values_.count(id) == 0) continue;
    if (newest - position_.at(id) < static_cast<size_t>(options_.window_size) || values_.count(anchor) == 0) {
      later.emplace_back(id, anchor);
      continue;
    }
    RetireNow(id, anchor);
  }
  to_retire_.swap(later);
}

void OnlinePoseGraph::RetireNow(node_t id, node_t anchor) {
  const Rigid3d anchor_from_id = values_.at(anchor).Between(values_.at(id));
  // x_id = x_anchor O (O = anchor_from_id). With e = Log(m^-1 x_a^-1 x_b) (priors: Log(m^-1 x_a)):
  //   id = b:  Log(m^-1 x_a^-1 x_anchor O) = Ad(O^-1) Log((m O^-1)^-1 x_a^-1 x_anchor)
  //   id = a:  Log(m^-1 O^-1 x_anchor^-1 x_b) = Log((O m)^-1 x_anchor^-1 x_b)
  //   prior:   Log(m^-1 x_anchor O) = Ad(O^-1) Log((m O^-1)^-1 x_anchor)
  // and |W Ad(O^-1) e'| = |W e|: the same cost, robust kernel included.
  const Rigid3d O_inv = anchor_from_id.Inverse();
  const Matrix6d ad_O_inv = O_inv.Adjoint();
  const auto linked = [&](node_t a, node_t b) {
    for (const FactorList::iterator& it : factors_of_node_[a]) {
      if ((it->a == a && it->b == b) || (it->a == b && it->b == a)) return true;
    }
    return false;
  };
  std::vector<PoseGraphFactor> moved;
  std::vector<FactorList::iterator> gone = std::move(factors_of_node_[id]);
  factors_of_node_.erase(id);
  for (const FactorList::iterator& it : gone) {
    const PoseGraphFactor& f = *it;
    const node_t other = f.a == id ? f.b : f.a;
    if (other != id) {
      std::vector<FactorList::iterator>& of_other = factors_of_node_[other];
      of_other.erase(std::remove(of_other.begin(), of_other.end(), it), of_other.end());
    }
    // A factor to the anchor is constant now; a quaternion residual has no exact form; priors and
    // factors to nodes already linked to the anchor are dropped.
    if (other != anchor && other != id && f.residual == ResidualType::kLog && !linked(anchor, other)) {
      PoseGraphFactor g = f;
      if (f.b == id) {
        g.b = anchor;
        g.measured = f.measured * O_inv;
        g.sqrt_information = f.sqrt_information * ad_O_inv;
      } else {
        g.a = anchor;
        g.measured = anchor_from_id * f.measured;
      }
      moved.push_back(g);
    }
  }
  // A background solve may hold pointers to them: they wait in the graveyard (splice keeps the
  // addresses) until no solve runs.
  for (const FactorList::iterator& it : gone) graveyard_.splice(graveyard_.end(), factors_, it);
  const size_t position = position_.at(id);
  order_.erase(order_.begin() + static_cast<long>(FirstAfter(position)) - 1);
  position_.erase(id);
  values_.erase(id);
  retired_[id] = Retired{anchor, anchor_from_id};
  for (const PoseGraphFactor& g : moved) {
    if (!linked(g.a, g.b)) AddFactor(g, /*moved=*/true);
  }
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
  // Correction of the newest node the solve saw, for the nodes added since (that node may have
  // left the graph meanwhile: its estimate then follows its anchor, and the nodes after the anchor
  // are moved, a few of which the solve saw too: harmless, they are set from the result below).
  const Rigid3d correction = result.values.at(result.last_node) * Estimate(result.last_node).Inverse();
  const auto kept = position_.find(result.last_node);
  const size_t last_position =
      kept != position_.end() ? kept->second : position_.at(retired_.at(result.last_node).anchor);
  for (size_t k = FirstAfter(last_position); k < order_.size(); ++k) {
    Rigid3d& x = values_.at(order_[k]);
    x = correction * x;
  }
  for (auto& [id, x] : result.values) {
    const auto v = values_.find(id);
    if (v != values_.end()) v->second = x;  // (a node retired since follows its anchor)
  }
  // Loops corrected after the solve took its snapshot: the solve did not see them, so their
  // correction is spread again over the solved values (a loop whose end has left is skipped).
  // Entries up to this solve's generation are never needed again: a later result comes from a
  // snapshot taken no earlier than this one's.
  while (!loop_log_.empty() && loop_log_.front().first <= result.generation) loop_log_.pop_front();
  if (options_.distribute_loop_corrections) {
    for (const auto& [generation, loop] : loop_log_) {
      if (values_.count(loop.a) && values_.count(loop.b)) DistributeLoopCorrection(loop);
    }
  }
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
    // A solve that started before the latest loop correction lands too (ApplyResult spreads
    // the loops it did not see again over its values) unless land_outdated_solves is off; either
    // way a newer solve is scheduled below.
    if (result.has_value()) {
      if (result->generation != generation_) want_global_ = true;
      if (Lands(*result)) {
        ApplyResult(std::move(*result));
        out.global_applied = true;
      }
    }
  }
  // Nodes leave (Retire) while no solve reads the factors.
  ApplyRetirements();
  bool idle = true;
  if (options_.background) {
    std::lock_guard<std::mutex> lock(mutex_);
    idle = !busy_;
  }
  if (idle) graveyard_.clear();
  values_[id] = initial;
  position_[id] = next_position_++;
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
    SCAL3R_THROW_CHECK(retired_.count(f.a) == 0 && retired_.count(f.b) == 0)
        << "factor " << f.a << " -> " << f.b << " names a node that left the graph (Retire)";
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
  for (const PoseGraphFactor* loop : new_loops_) {
    if (options_.distribute_loop_corrections) DistributeLoopCorrection(*loop);
    ++generation_;
    if (options_.background && options_.land_outdated_solves) loop_log_.emplace_back(generation_, *loop);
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
    for (const FactorList::iterator& fi : it->second) {
      const PoseGraphFactor* f = &*fi;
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

Rigid3d OnlinePoseGraph::Estimate(node_t id) const {
  const auto it = values_.find(id);
  if (it != values_.end()) return it->second;
  const auto r = retired_.find(id);
  SCAL3R_THROW_CHECK(r != retired_.end()) << "no estimate for node " << id;
  return values_.at(r->second.anchor) * r->second.anchor_from_node;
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
      if (Lands(result)) ApplyResult(std::move(result));
    }
  }
  ApplyRetirements();
  graveyard_.clear();
  std::vector<const PoseGraphFactor*> all;
  all.reserve(factors_.size());
  for (const PoseGraphFactor& f : factors_) all.push_back(&f);
  const std::vector<node_t> variables(order_.begin() + (order_.empty() ? 0 : 1), order_.end());
  return PoseGraphOptimizer(options_.finalize).Optimize(&values_, all, variables);
}

namespace {

void PutFactor(BinaryWriter& w, const PoseGraphFactor& f) {
  w.Put(f.kind);
  w.Put(f.a);
  w.Put(f.b);
  PutRigid(w, f.measured);
  PutEigen(w, f.sqrt_information);
  w.Put(f.residual);
  w.Put(f.robust.type);
  w.Put(f.robust.k);
}

PoseGraphFactor GetFactor(BinaryReader& r) {
  PoseGraphFactor f;
  f.kind = r.GetEnum<PoseGraphFactor::Kind>(2);
  f.a = r.Get<node_t>();
  f.b = r.Get<node_t>();
  f.measured = GetRigid(r);
  f.sqrt_information = GetEigen<Matrix6d>(r);
  f.residual = r.GetEnum<ResidualType>(2);
  f.robust.type = r.GetEnum<RobustKernel::Type>(2);
  f.robust.k = r.Get<double>();
  return f;
}

template <typename Factors>
void PutFactors(BinaryWriter& w, const Factors& factors) {
  w.Put<uint64_t>(factors.size());
  for (const PoseGraphFactor& f : factors) PutFactor(w, f);
}

template <typename Factors>
void GetFactors(BinaryReader& r, Factors* factors) {
  const uint64_t n = r.GetCount(sizeof(node_t) * 2 + 43 * sizeof(double));
  for (uint64_t i = 0; i < n; ++i) factors->push_back(GetFactor(r));
}

}  // namespace

void OnlinePoseGraph::Save(BinaryWriter& w) {
  std::optional<Result> pending;
  if (options_.background) {
    std::unique_lock<std::mutex> lock(mutex_);
    cv_.wait(lock, [this] { return !busy_; });
    pending = result_;
  }
  SCAL3R_THROW_CHECK(new_loops_.empty()) << "OnlinePoseGraph::Save inside an update";
  w.Tag("pose_graph");
  PutFactors(w, factors_);
  w.Put<uint64_t>(next_position_);
  w.PutVector(order_);
  for (const node_t id : order_) w.Put<uint64_t>(position_.at(id));
  PutRigidMap(w, values_);
  std::map<node_t, Retired> retired(retired_.begin(), retired_.end());  // a fixed order in the file
  w.Put<uint64_t>(retired.size());
  for (const auto& [id, x] : retired) {
    w.Put(id);
    w.Put(x.anchor);
    PutRigid(w, x.anchor_from_node);
  }
  w.Put<uint64_t>(to_retire_.size());
  for (const auto& [id, anchor] : to_retire_) {
    w.Put(id);
    w.Put(anchor);
  }
  PutFactors(w, queued_);
  w.Put<uint8_t>(want_global_);
  w.Put<int32_t>(updates_since_global_);
  w.Put<int32_t>(globals_applied_);
  w.Put<int32_t>(generation_);
  w.Put<uint8_t>(pending.has_value());
  if (pending) {
    PutRigidMap(w, pending->values);
    w.Put(pending->last_node);
    w.Put<int32_t>(pending->generation);
  }
  w.Put<uint64_t>(loop_log_.size());
  for (const auto& [generation, loop] : loop_log_) {
    w.Put<int32_t>(generation);
    PutFactor(w, loop);
  }
}

void OnlinePoseGraph::Load(BinaryReader& r) {
  SCAL3R_THROW_CHECK(values_.empty() && retired_.empty() && factors_.empty())
      << "OnlinePoseGraph::Load into a graph that is in use";
  r.Expect("pose_graph");
  GetFactors(r, &factors_);
  for (FactorList::iterator it = factors_.begin(); it != factors_.end(); ++it) {
    factors_of_node_[it->a].push_back(it);
    if (it->b != it->a) factors_of_node_[it->b].push_back(it);
  }
  next_position_ = r.Get<uint64_t>();
  order_ = r.GetVector<node_t>();
  for (const node_t id : order_) position_[id] = r.Get<uint64_t>();
  values_ = GetRigidMap<node_t>(r);
  const uint64_t retired = r.GetCount(2 * sizeof(node_t) + 7 * sizeof(double));
  for (uint64_t i = 0; i < retired; ++i) {
    const node_t id = r.Get<node_t>();
    const node_t anchor = r.Get<node_t>();
    retired_[id] = Retired{anchor, GetRigid(r)};
  }
  const uint64_t to_retire = r.GetCount(2 * sizeof(node_t));
  for (uint64_t i = 0; i < to_retire; ++i) {
    const node_t id = r.Get<node_t>();
    to_retire_.emplace_back(id, r.Get<node_t>());
  }
  GetFactors(r, &queued_);
  want_global_ = r.Get<uint8_t>() != 0;
  updates_since_global_ = r.Get<int32_t>();
  globals_applied_ = r.Get<int32_t>();
  generation_ = r.Get<int32_t>();
  SCAL3R_THROW_CHECK(order_.size() == values_.size()) << r.name() << ": pose graph with " << order_.size()
                                                      << " nodes in order but " << values_.size() << " values";
  for (const PoseGraphFactor& f : factors_) {
    SCAL3R_THROW_CHECK(values_.count(f.a) && values_.count(f.b))
        << r.name() << ": pose graph factor " << f.a << " -> " << f.b << " names a node it does not hold";
  }
  if (r.Get<uint8_t>() != 0) {
    Result pending;
    pending.values = GetRigidMap<node_t>(r);
    pending.last_node = r.Get<node_t>();
    pending.generation = r.Get<int32_t>();
    if (options_.background) {
      std::lock_guard<std::mutex> lock(mutex_);
      result_ = std::move(pending);
    }
  }
  const uint64_t logged = r.GetCount(sizeof(int32_t));
  for (uint64_t i = 0; i < logged; ++i) {
    const int32_t generation = r.Get<int32_t>();
    loop_log_.emplace_back(generation, GetFactor(r));
  }
}

}  // namespace scal3r
