#include "scal3r/pipeline/online_pipeline.h"

#include <algorithm>
#include <limits>

#include "scal3r/geometry/geometry_archive.h"
#include "scal3r/geometry/rotation.h"
#include "scal3r/nn/torch_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/process_stats.h"

namespace scal3r {

Rigid3d RigidFromTensor(const torch::Tensor& T) {  // [4, 4]
  const torch::Tensor t = T.to(torch::kFloat64).contiguous().cpu();
  Eigen::Matrix4d m;
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) m(r, c) = t[r][c].item<double>();
  }
  return Rigid3d::FromMatrix(m);
}

bool OnlinePipelineOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(subsample, 1);
  SCAL3R_CHECK_OPTION_GE(descriptor_size, 14);
  SCAL3R_CHECK_OPTION_GE(global_prior_sigma, 0.0);
  SCAL3R_CHECK_OPTION_GE(pgo_full_views, 0);
  return buffer.Check() && keyframes.Check() && pgo.Check() && loop.Check();
}

OnlinePipeline::OnlinePipeline(nn::Cut3rModel model, const OnlinePipelineOptions& options,
                               int64_t expected_views, nn::LoopDescriptorModel loop_model)
    : OnlinePipeline(std::make_shared<nn::Cut3rBackbone>(model), options, expected_views, std::move(loop_model)) {}

std::string FirstNonFiniteOutput(const nn::BackboneFrame& f) {
  const std::pair<const char*, const torch::Tensor*> outputs[] = {
      {"relative_poses", &f.relative_poses}, {"camera_token", &f.camera_token},       {"points_cam", &f.points_cam},
      {"conf_cam", &f.conf_cam},             {"keyframe_points", &f.keyframe_points}, {"keyframe_conf", &f.keyframe_conf},
      {"world_from_cam", &f.world_from_cam}};
  for (const auto& [name, t] : outputs) {
    if (t->defined() && t->numel() > 0 && !torch::isfinite(*t).all().item<bool>()) return name;
  }
  return "";
}

OnlinePipeline::OnlinePipeline(std::shared_ptr<nn::Backbone> backbone, const OnlinePipelineOptions& options,
                               int64_t expected_views, nn::LoopDescriptorModel loop_model)
    : options_(options),
      backbone_(std::move(backbone)),
      loop_model_(std::move(loop_model)),
      buffer_(options.buffer),
      selector_(options.keyframes) {
  SCAL3R_THROW_CHECK(options_.Check()) << "invalid OnlinePipelineOptions";
  SCAL3R_THROW_CHECK(backbone_ != nullptr) << "OnlinePipeline needs a backbone";
  SCAL3R_THROW_CHECK(!options_.global_pose_init || backbone_->has_absolute_pose())
      << "global pose initialisation needs a backbone with its own poses";
  SCAL3R_THROW_CHECK(!options_.enable_loop_closure || !loop_model_.is_empty())
      << "loop closure needs the loop descriptor model (--loop-weights)";
  gate_ = options_.gate == OnlinePipelineOptions::Gate::kOn ||
          (options_.gate == OnlinePipelineOptions::Gate::kAuto && backbone_->has_relative_pose() &&
           expected_views > 60);
  if (options_.enable_loop_closure) {
    LoopDetectorOptions loop = options_.loop;
    loop.num_init_frames = options_.keyframes.num_init_frames;
    loop_detector_ = std::make_unique<LoopDetector>(loop);
  }
  if (options_.enable_pgo) graph_ = std::make_unique<OnlinePoseGraph>(options_.pgo);
}

ViewResult OnlinePipeline::ProcessView(const torch::Tensor& image, bool reset, bool update) {
  ViewResult r;
  const frame_t t = next_view_++;
  r.view = t;
  // 3. References (loop keyframes come from the archive through the token store).
  r.references = buffer_.Select(t);
  if (!backbone_->has_relative_pose()) {
    // Plain CUT3R weights have no relative-pose queries: the frame runs without references.
    r.references.model_order.clear();
    r.references.loop_references.clear();
  }
  std::vector<torch::Tensor> refs;
  for (const frame_t ref : r.references.model_order) refs.push_back(tokens_.at(ref));
  // 4. Backbone.
  Timer timer;
  r.frame = backbone_->Step(image, refs, reset);
  r.forward_s = timer.ElapsedSeconds();
  r.non_finite = FirstNonFiniteOutput(r.frame);
  if (!r.non_finite.empty()) {
    DropView(t, reset, &r);
    return r;
  }
  // 5. The view joins the buffer.
  buffer_.Append(t);
  // A copy: the backbone's token is a view of its whole decoder output ([1, 1 + N + K, D]), which
  // the view would keep alive for as long as the token is held (for ever for a keyframe).
  tokens_[t] = r.frame.camera_token.clone();

  // 6a. Chaining from the first non-loop reference with a pose (most recent first).
  const std::set<frame_t> loops(r.references.loop_references.begin(), r.references.loop_references.end());
  std::vector<Rigid3d> cur_from_ref;
  for (size_t k = 0; k < r.references.model_order.size(); ++k) {
    cur_from_ref.push_back(RigidFromTensor(r.frame.relative_poses[0][static_cast<int64_t>(k)]));
  }
  std::optional<size_t> chained;
  for (size_t k = 0; k < cur_from_ref.size(); ++k) {
    const frame_t ref = r.references.model_order[k];
    if (loops.count(ref) == 0 && chain_.count(ref) > 0) {
      chained = k;
      break;
    }
  }
  // The same rule for both histories: from the chained reference, else a copy of view t-1.
  const auto chain_from = [&](const std::map<frame_t, Rigid3d>& history) {
    if (t == 0) return Rigid3d();
    if (chained) return history.at(r.references.model_order[*chained]) * cur_from_ref[*chained].Inverse();
    return history.count(t - 1) ? history.at(t - 1) : Rigid3d();
  };
  r.chain_world_from_cam = chain_from(chain_);
  chain_[t] = r.chain_world_from_cam;

  // 6b. Online pose graph.
  timer.Restart();
  if (graph_) {
    Rigid3d initial = chain_from(pgo_history_);
    std::vector<PoseGraphFactor> factors;
    if (options_.global_pose_init) {
      initial = RigidFromTensor(r.frame.world_from_cam[0]);
      if (t > 0 && options_.global_prior_sigma > 0.0) {
        factors.push_back(PosePrior(t, initial, options_.global_prior_sigma, options_.global_prior_sigma));
      }
    }
    if (t == 0) factors.push_back(AnchorPrior(0, initial));
    for (size_t k = 0; k < cur_from_ref.size(); ++k) {
      const frame_t ref = r.references.model_order[k];
      if (loops.count(ref) > 0) {
        const double inf = std::numeric_limits<double>::infinity();
        auto loop = options_.loop_gate ? LoopFactor(ref, t, cur_from_ref[k], 45.0, 20.0, options_.noise)
                                       : LoopFactor(ref, t, cur_from_ref[k], inf, inf, options_.noise);
        if (loop) {
          if (!options_.loop_robust) loop->robust = RobustKernel::None();
          factors.push_back(*loop);
        }
      } else {
        factors.push_back(RelativePoseFactor(ref, t, cur_from_ref[k], 1.0, options_.noise));
      }
    }
    if (t > 0 && cur_from_ref.empty()) {
      factors.push_back(IdentityFactor(t - 1, t, options_.noise));
      if (!options_.loop_robust) factors.back().robust = RobustKernel::None();
    }
    graph_->Update(t, initial, factors);
    // Read back the buffer of the previous pruning and the new view.
    std::vector<frame_t> read = last_pruned_;
    read.push_back(t);
    for (const frame_t v : read) {
      if (graph_->estimates().count(v)) {
        pgo_history_[v] = graph_->Estimate(v);
        maybe_held_.push_back(v);
      }
    }
    r.world_from_cam = pgo_history_.at(t);
  } else {
    pgo_history_[t] = r.chain_world_from_cam;
    r.world_from_cam = r.chain_world_from_cam;
  }
  online_.push_back(r.world_from_cam);
  r.pgo_s = timer.ElapsedSeconds();

  // 6c. Keyframe decision on the subsampled self point map.
  timer.Restart();
  {
    const int64_t s = options_.subsample;
    const torch::Tensor pts = r.frame.keyframe_points[0]
                                  .slice(0, 0, torch::indexing::None, s)
                                  .slice(1, 0, torch::indexing::None, s)
                                  .reshape({-1, 3}).to(torch::kFloat32).contiguous().cpu();
    const torch::Tensor conf_full = r.frame.keyframe_conf[0].to(torch::kFloat32).contiguous().cpu();
    const torch::Tensor conf = conf_full.slice(0, 0, torch::indexing::None, s)
                                   .slice(1, 0, torch::indexing::None, s).reshape({-1}).contiguous();
    std::vector<Eigen::Vector3f> points;
    points.reserve(static_cast<size_t>(pts.size(0)));
    const float* xyz = pts.data_ptr<float>();
    for (int64_t k = 0; k < pts.size(0); ++k) points.emplace_back(xyz[3 * k], xyz[3 * k + 1], xyz[3 * k + 2]);
    std::vector<float> confidence(conf.data_ptr<float>(), conf.data_ptr<float>() + conf.numel());
    std::vector<float> all(conf_full.data_ptr<float>(), conf_full.data_ptr<float>() + conf_full.numel());
    r.keyframe = selector_.Process(t, points, confidence, r.world_from_cam, LowerMedian(all),
                                   last_pruned_);
    if (r.keyframe.is_keyframe) keyframes_.insert(t);
  }
  r.keyframe_s = timer.ElapsedSeconds();

  // 6d. Loop query on keyframes.
  timer.Restart();
  if (loop_detector_ && r.keyframe.is_keyframe) {
    c10::InferenceMode guard;
    const torch::Tensor d = loop_model_(options_.loop_contrast_quirk ? (image + 1.0) * 0.5 : image, options_.descriptor_size).descriptor[0].to(torch::kFloat32).contiguous().cpu();
    const Eigen::VectorXf descriptor = Eigen::Map<const Eigen::VectorXf>(d.data_ptr<float>(), d.numel());
    r.descriptor_s = timer.ElapsedSeconds();
    r.loops = loop_detector_->ProcessKeyframe(t, descriptor, [&](frame_t past) { return buffer_.InArchive(past); });
    for (const LoopCandidate& c : r.loops) buffer_.AddLoopCandidate(c.past_frame);
  }
  r.loop_s = timer.ElapsedSeconds();

  // 7-9. Pruning, gated state commit, reset.
  buffer_.Prune(keyframes_);
  last_pruned_ = buffer_.indices();
  r.state_committed = update && (!gate_ || r.keyframe.is_keyframe);
  EndView(t, r.state_committed, reset);
  return r;
}

void OnlinePipeline::EndView(frame_t t, bool commit, bool reset) {
  if (commit) {
    backbone_->Commit();
  } else {
    backbone_->Discard();
  }
  if (reset) {
    backbone_->Reset();
    buffer_.Reset();
  }
  ForgetUnreachable(t);
}

void OnlinePipeline::ForgetUnreachable(frame_t t) {
  if (options_.keep_all_state) return;
  maybe_held_.push_back(t);
  std::sort(maybe_held_.begin(), maybe_held_.end());
  maybe_held_.erase(std::unique(maybe_held_.begin(), maybe_held_.end()), maybe_held_.end());
  const std::vector<frame_t>& buffer = buffer_.indices();
  std::vector<frame_t> still;
  for (const frame_t v : maybe_held_) {
    if (keyframes_.count(v) > 0) continue;  // archived: a loop reference one day; kept
    if (v == t || std::find(buffer.begin(), buffer.end(), v) != buffer.end()) {
      still.push_back(v);
      continue;
    }
    tokens_.erase(v);
    chain_.erase(v);
    pgo_history_.erase(v);
    if (graph_ && options_.pgo_full_views > 0 && v > 0) to_retire_.insert(v);
  }
  maybe_held_ = std::move(still);
  // Non-keyframes older than pgo_full_views leave the pose graph, fixed to their keyframe.
  while (!to_retire_.empty() && *to_retire_.begin() + options_.pgo_full_views < t) {
    const frame_t v = *to_retire_.begin();
    to_retire_.erase(to_retire_.begin());
    const auto after = keyframes_.lower_bound(v);
    const frame_t anchor = after == keyframes_.begin() ? 0 : *std::prev(after);
    graph_->Retire(v, anchor);
  }
}

void OnlinePipeline::DropView(frame_t t, bool reset, ViewResult* r) {
  spdlog::warn("view {}: the backbone's {} holds NaN or Inf: the view is dropped (its pose is the previous view's)", t,
               r->non_finite);
  r->chain_world_from_cam = t > 0 ? chain_.at(t - 1) : Rigid3d();
  chain_[t] = r->chain_world_from_cam;
  if (graph_) {
    const Rigid3d initial = t > 0 ? pgo_history_.at(t - 1) : Rigid3d();
    std::vector<PoseGraphFactor> factors;
    if (t == 0) {
      factors.push_back(AnchorPrior(0, initial));
    } else {
      factors.push_back(IdentityFactor(t - 1, t, options_.noise));
    }
    graph_->Update(t, initial, factors);
    pgo_history_[t] = graph_->Estimate(t);
  } else {
    pgo_history_[t] = r->chain_world_from_cam;
  }
  r->world_from_cam = pgo_history_.at(t);
  online_.push_back(r->world_from_cam);
  EndView(t, /*commit=*/false, reset);
}

size_t OnlinePipeline::held_token_bytes() const {
  size_t bytes = 0;
  for (const auto& [v, token] : tokens_) {
    (void)v;
    bytes += token.storage().nbytes();
  }
  return bytes;
}

void OnlinePipeline::SaveState(BinaryWriter& w) const {
  w.Tag("online_pipeline");
  w.Put<uint8_t>(gate_);
  w.Put<int64_t>(next_view_);
  w.Put<uint8_t>(loop_detector_ != nullptr);
  w.Put<uint8_t>(graph_ != nullptr);
  backbone_->SaveState(w);
  buffer_.Save(w);
  selector_.Save(w);
  if (loop_detector_) loop_detector_->Save(w);
  if (graph_) graph_->Save(w);
  w.Tag("online_pipeline_views");
  w.Put<uint64_t>(tokens_.size());
  for (const auto& [v, token] : tokens_) {
    w.Put(v);
    nn::PutTensor(w, token);
  }
  PutRigidMap(w, chain_);
  PutRigidMap(w, pgo_history_);
  PutRigidVector(w, online_);
  w.PutSet(keyframes_);
  w.PutVector(last_pruned_);
  w.PutVector(maybe_held_);
  w.PutSet(to_retire_);
}

void OnlinePipeline::LoadState(BinaryReader& r, const torch::Device& device) {
  SCAL3R_THROW_CHECK(next_view_ == 0) << "OnlinePipeline::LoadState after " << next_view_ << " views";
  r.Expect("online_pipeline");
  const bool gate = r.Get<uint8_t>() != 0;
  next_view_ = r.Get<int64_t>();
  const bool loops = r.Get<uint8_t>() != 0, pgo = r.Get<uint8_t>() != 0;
  SCAL3R_THROW_CHECK(gate == gate_ && loops == (loop_detector_ != nullptr) && pgo == (graph_ != nullptr))
      << r.name() << ": the checkpoint's pipeline ran with keyframe gate " << gate << ", loop closure " << loops
      << ", pose graph " << pgo << "; these options give " << gate_ << ", " << (loop_detector_ != nullptr) << ", "
      << (graph_ != nullptr);
  backbone_->LoadState(r);
  buffer_.Load(r);
  selector_.Load(r);
  if (loop_detector_) loop_detector_->Load(r);
  if (graph_) graph_->Load(r);
  r.Expect("online_pipeline_views");
  tokens_.clear();
  const uint64_t tokens = r.GetCount(sizeof(frame_t) + 1);
  for (uint64_t i = 0; i < tokens; ++i) {
    const frame_t v = r.Get<frame_t>();
    tokens_[v] = nn::GetTensor(r, device);
  }
  chain_ = GetRigidMap<frame_t>(r);
  pgo_history_ = GetRigidMap<frame_t>(r);
  online_ = GetRigidVector(r);
  keyframes_ = r.GetSet<frame_t>();
  last_pruned_ = r.GetVector<frame_t>();
  maybe_held_ = r.GetVector<frame_t>();
  to_retire_ = r.GetSet<frame_t>();
  SCAL3R_THROW_CHECK(static_cast<int64_t>(online_.size()) == next_view_)
      << r.name() << ": " << online_.size() << " online poses for " << next_view_ << " views";
}

std::vector<Rigid3d> OnlinePipeline::Finalize(int* rejected_factors) {
  const int rejected = graph_ ? graph_->Finalize().rejected_factors : 0;
  if (rejected_factors != nullptr) *rejected_factors = rejected;
  return CurrentPoses();
}

std::vector<Rigid3d> OnlinePipeline::CurrentPoses() const {
  if (!graph_) return online_;
  std::vector<Rigid3d> poses;
  for (frame_t v = 0; v < next_view_; ++v) poses.push_back(graph_->Estimate(v));
  return poses;
}

}  // namespace scal3r
