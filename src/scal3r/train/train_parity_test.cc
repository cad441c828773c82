// Parity with the reference's training on ../shared/fixtures/train_tiny ($SCAL3R_TRAIN_FIXTURE):
// the TartanAir preprocessing of the raw and processed sequence, the training forward, every
// loss term, the gradients of the trainable tensors and two AdamW steps. Sizes, frames,
// optimiser settings and the model fixture (summary.json "model_fixture", a sibling folder) are
// read from the files; tolerances are the README's suggested bounds.
#include <algorithm>
#include <cstdlib>
#include <fstream>
#include <map>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "scal3r/io/checkpoint.h"
#include "scal3r/io/image_preprocess.h"
#include "scal3r/io/tartanair.h"
#include "scal3r/nn/cut3r_loader.h"
#include "scal3r/nn/torch_util.h"
#include "scal3r/train/trainer.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace train {
namespace {

double MaxAbs(const torch::Tensor& a) { return a.numel() ? a.to(torch::kFloat64).abs().max().item<double>() : 0.0; }

void ExpectNear(const torch::Tensor& ours, const torch::Tensor& ref, double atol, const std::string& what) {
  ASSERT_TRUE(ours.defined()) << what;
  ASSERT_EQ(ours.sizes(), ref.sizes()) << what;
  EXPECT_LE(MaxAbs(ours.to(torch::kFloat64) - ref.to(torch::kFloat64)), atol) << what;
}

void ExpectRel(const torch::Tensor& ours, const torch::Tensor& ref, double rtol, const std::string& what) {
  ASSERT_EQ(ours.sizes(), ref.sizes()) << what;
  const torch::Tensor d = (ours.to(torch::kFloat64) - ref.to(torch::kFloat64)).abs() / ref.to(torch::kFloat64).abs().clamp_min(1e-12);
  EXPECT_LE(MaxAbs(d), rtol) << what << ": ours " << ours << " reference " << ref;
}

class TrainParity : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = testing::DataDir("SCAL3R_TRAIN_FIXTURE", "fixtures/train_tiny");
    SCAL3R_SKIP_IF_MISSING(dir_ / "forward.pth");
    torch::set_num_threads(2);
    summary_ = nlohmann::json::parse(ReadFileToString(dir_ / "summary.json"));
    batch_ = nn::LoadTensorMap(dir_ / "batch.pth");
    forward_ = nn::LoadTensorMap(dir_ / "forward.pth");
    const auto model_path = dir_.parent_path() / summary_.at("model_fixture").get<std::string>() / "model.pth";
    SCAL3R_SKIP_IF_MISSING(model_path);
    loaded_ = nn::LoadCut3r(model_path);
    num_views_ = batch_.at("frame_indices").size(1);
  }
  std::vector<torch::Tensor> Images() const {
    std::vector<torch::Tensor> images;
    for (int64_t i = 0; i < num_views_; ++i) images.push_back(batch_.at("v" + std::to_string(i) + ".img"));
    return images;
  }
  std::vector<ViewTarget> Targets() const {
    std::vector<ViewTarget> targets;
    for (int64_t i = 0; i < num_views_; ++i) {
      const std::string v = "v" + std::to_string(i) + ".";
      targets.push_back({batch_.at(v + "pts3d"), batch_.at(v + "valid_mask"), batch_.at(v + "camera_pose")});
    }
    return targets;
  }
  OptimizerOptions Optimizer() const {
    const auto& o = summary_.at("optimizer");
    OptimizerOptions opt;
    opt.lr = o.at("lr");
    opt.min_lr = o.at("min_lr");
    opt.warmup_epochs = o.at("warmup_epochs");
    opt.epochs = o.at("epochs");
    opt.weight_decay = o.at("weight_decay");
    opt.beta1 = o.at("betas")[0];
    opt.beta2 = o.at("betas")[1];
    opt.eps = o.at("eps");
    opt.clip_grad_norm = o.at("clip_grad");
    return opt;
  }
  std::filesystem::path dir_;
  nlohmann::json summary_;
  std::map<std::string, torch::Tensor> batch_, forward_;
  nn::LoadedCut3r loaded_;
  int64_t num_views_ = 0;
};

TEST_F(TrainParity, PreprocessesRawAndProcessedSequences) {
  const auto tmp = testing::MakeTempDir("train_parity");
  const std::string cmd = "tar -xJf '" + (dir_ / "tartanair_tiny.tar.xz").string() + "' -C '" + tmp.string() + "'";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  const std::string seq = summary_.at("preprocess").at("sequence");
  const int W = summary_.at("resolution_wh")[0], H = summary_.at("resolution_wh")[1];
  for (const char* layout : {"raw", "processed"}) {
    SCOPED_TRACE(layout);
    const TartanAirSequence s = TartanAirSequence::Open(tmp / layout / seq);
    EXPECT_EQ(s.layout(), std::string(layout) == "raw" ? TartanAirLayout::kRaw : TartanAirLayout::kProcessed);
    EXPECT_EQ(s.size(), summary_.at("preprocess").at("num_frames").get<int64_t>());
    const torch::Tensor frames = batch_.at("frame_indices");
    for (int64_t b = 0; b < frames.size(0); ++b) {
      for (int64_t i = 0; i < frames.size(1); ++i) {
        const std::string v = "v" + std::to_string(i) + ".";
        const int64_t f = frames[b][i].item<int64_t>();
        SCOPED_TRACE("sample " + std::to_string(b) + " view " + std::to_string(i) + " frame " + std::to_string(f));
        TartanAirFrame frame = s.Load(f);
        const double threshold = MaskTartanAirDepth(&frame.depth);
        const auto& rec = summary_.at("preprocess").at("frames")[static_cast<size_t>(f)].at("dataset_masking_at_640x480");
        EXPECT_NEAR(threshold, rec.at("percentile98_threshold_over_positive_depths").get<double>(), 1e-9);
        const TrainView view = PrepareTrainView(frame, W, H);
        RgbImage img{W, H, view.rgb};
        const std::vector<float> planes = NormalizeToPlanes(img);
        ExpectNear(torch::from_blob(const_cast<float*>(planes.data()), {3, H, W}), batch_.at(v + "img")[b], 1e-6, "img");
        ExpectNear(torch::from_blob(const_cast<float*>(view.depth.data()), {H, W}), batch_.at(v + "depthmap")[b], 0.0, "depthmap");
        const Eigen::Matrix<float, 3, 3, Eigen::RowMajor> K = view.intrinsics;
        ExpectNear(torch::from_blob(const_cast<float*>(K.data()), {3, 3}), batch_.at(v + "camera_intrinsics")[b], 2e-6, "intrinsics");
        const Eigen::Matrix<float, 4, 4, Eigen::RowMajor> T = view.world_from_cam;
        ExpectNear(torch::from_blob(const_cast<float*>(T.data()), {4, 4}), batch_.at(v + "camera_pose")[b], 1e-6, "camera_pose");
        ExpectNear(torch::from_blob(const_cast<float*>(view.pts3d.data()), {H, W, 3}), batch_.at(v + "pts3d")[b], 1e-4, "pts3d");
        const torch::Tensor valid = torch::from_blob(const_cast<uint8_t*>(view.valid.data()), {H, W}, torch::kUInt8).to(torch::kBool);
        const torch::Tensor sky = torch::from_blob(const_cast<uint8_t*>(view.sky.data()), {H, W}, torch::kUInt8).to(torch::kBool);
        EXPECT_TRUE(torch::equal(valid, batch_.at(v + "valid_mask")[b])) << "valid_mask";
        EXPECT_TRUE(torch::equal(sky, batch_.at(v + "sky_mask")[b])) << "sky_mask";
      }
    }
  }
  std::filesystem::remove_all(tmp);
}

TEST_F(TrainParity, ForwardLossAndGradients) {
  Trainer trainer(loaded_.model, Optimizer());
  const std::vector<ViewPrediction> pred = TrainingForward(trainer.model(), Images());
  ASSERT_EQ(static_cast<int64_t>(pred.size()), num_views_);
  for (int64_t i = 0; i < num_views_; ++i) {
    const std::string v = "pred.v" + std::to_string(i) + ".";
    ExpectNear(pred[i].pts3d_self, forward_.at(v + "pts3d_in_self_view"), 2e-5, v + "pts3d_in_self_view");
    ExpectNear(pred[i].conf_self, forward_.at(v + "conf_self"), 2e-5, v + "conf_self");
    ExpectNear(pred[i].pts3d_other, forward_.at(v + "pts3d_in_other_view"), 2e-5, v + "pts3d_in_other_view");
    ExpectNear(pred[i].conf_other, forward_.at(v + "conf"), 2e-5, v + "conf");
    if (i > 0) {
      ExpectNear(pred[i].relative_poses, forward_.at(v + "relative_poses"), 2e-5, v + "relative_poses");
      const torch::Tensor refs = forward_.at(v + "ref_frame_indices");
      ASSERT_EQ(refs.numel(), static_cast<int64_t>(pred[i].references.size()));
      for (int64_t k = 0; k < refs.numel(); ++k) EXPECT_EQ(refs[k].item<int64_t>(), pred[i].references[k]);
    }
  }
  const RelativePoseLoss loss = ComputeRelativePoseLoss(Targets(), pred);
  ExpectRel(loss.nf_gt, forward_.at("loss.nf_gt"), 1e-6, "nf_gt");
  ExpectRel(loss.nf_pred, forward_.at("loss.nf_pred"), 1e-6, "nf_pred");
  ExpectRel(loss.scale_raw, forward_.at("loss.S_raw"), 1e-6, "S_raw");
  ExpectRel(loss.scale, forward_.at("loss.S"), 1e-6, "S");
  ExpectNear(loss.align_weight, forward_.at("loss.roe_weight"), 1e-4, "roe_weight");
  ExpectNear(loss.align_gt, forward_.at("loss.roe_gt_self"), 1e-5, "roe_gt_self");
  // Per pair, in the fixture's (view, k, sample) order.
  const torch::Tensor pairs = forward_.at("loss.pairs_ivk_b");
  ASSERT_EQ(static_cast<int64_t>(loss.pairs.size()), pairs.size(0));
  for (int64_t p = 0; p < pairs.size(0); ++p) {
    const int64_t i = pairs[p][0].item<int64_t>(), k = pairs[p][1].item<int64_t>(), b = pairs[p][2].item<int64_t>();
    EXPECT_EQ(loss.pairs[p][0], i);
    EXPECT_EQ(loss.pairs[p][1], k);
    EXPECT_EQ(loss.pairs[p][2], b);
    ExpectNear(loss.gt_rel_trans[p], forward_.at("loss.gt_rel_trans")[i][k][b], 2e-5, "gt_rel_trans");
    ExpectNear(loss.gt_rel_rot[p], forward_.at("loss.gt_rel_rot")[i][k][b], 2e-5, "gt_rel_rot");
    ExpectNear(loss.pred_rel_trans_scaled[p], forward_.at("loss.pr_rel_trans_scaled")[i][k][b], 2e-5, "pr_rel_trans_scaled");
  }
  ExpectNear(loss.pair_trans.detach(), forward_.at("loss.pair_trans_term"), 1e-5, "pair_trans_term");
  ExpectNear(loss.pair_rot.detach(), forward_.at("loss.pair_rot_term"), 1e-5, "pair_rot_term");
  ExpectNear(loss.trans.detach(), forward_.at("loss.trans_loss"), 1e-5, "trans_loss");
  ExpectNear(loss.rot.detach(), forward_.at("loss.rot_loss"), 1e-5, "rot_loss");
  ExpectNear(loss.total.detach(), forward_.at("loss.total"), 1e-5, "total");
  // Gradients of every trainable tensor; every frozen parameter stays without one.
  loss.total.backward();
  int64_t checked = 0;
  for (const auto& [name, p] : trainer.trainable()) {
    const torch::Tensor ref = forward_.at("grad." + name);
    ASSERT_TRUE(p.grad().defined()) << name;
    EXPECT_LE(MaxAbs(p.grad() - ref), 2e-4 * MaxAbs(ref)) << "grad." << name;
    checked += p.numel();
  }
  EXPECT_EQ(checked, summary_.at("num_trainable").get<int64_t>());
  for (const auto& item : trainer.model()->named_parameters()) {
    if (!item.value().requires_grad()) {
      EXPECT_FALSE(item.value().grad().defined()) << item.key();
    }
  }
  // The trainer's memory bound (a graph over the query rows only) changes no value: the plain
  // forward gives the same relative poses and gradients.
  ASSERT_TRUE(trainer.model()->query_rows_only_graph);
  std::map<std::string, torch::Tensor> split_grads;
  for (const auto& [name, p] : trainer.trainable()) {
    split_grads[name] = p.grad().clone();
    p.mutable_grad() = torch::Tensor();
  }
  trainer.model()->query_rows_only_graph = false;
  const std::vector<ViewPrediction> plain = TrainingForward(trainer.model(), Images());
  for (int64_t i = 1; i < num_views_; ++i) ExpectNear(plain[i].relative_poses, pred[i].relative_poses, 1e-5, "plain forward");
  ComputeRelativePoseLoss(Targets(), plain).total.backward();
  for (const auto& [name, p] : trainer.trainable()) {
    EXPECT_LE(MaxAbs(p.grad() - split_grads.at(name)), 2e-4 * MaxAbs(split_grads.at(name))) << "plain grad " << name;
  }
}

TEST_F(TrainParity, TwoAdamWSteps) {
  const auto step_file = dir_ / "step.pth";
  const auto step = nn::LoadTensorMap(step_file);
  const Checkpoint values = LoadCheckpoint(step_file);
  Trainer trainer(loaded_.model, Optimizer());
  // The reference's parameter groups.
  // The reference's parameter groups (as sets: the order of tensors in a group changes nothing).
  auto [decay, no_decay] = ParameterGroups(trainer.trainable());
  const auto& groups = summary_.at("optimizer").at("groups");
  auto ref_decay = groups[0].at("params").get<std::vector<std::string>>();
  auto ref_no_decay = groups[1].at("params").get<std::vector<std::string>>();
  for (auto* list : {&decay, &no_decay, &ref_decay, &ref_no_decay}) std::sort(list->begin(), list->end());
  EXPECT_EQ(decay, ref_decay);
  EXPECT_EQ(no_decay, ref_no_decay);
  EXPECT_EQ(groups[0].at("weight_decay").get<double>(), Optimizer().weight_decay);
  EXPECT_EQ(groups[1].at("weight_decay").get<double>(), 0.0);
  for (const auto& [name, p] : trainer.trainable()) ExpectNear(p, step.at("params_before/" + name), 0.0, "params_before " + name);
  for (int s = 1; s <= 2; ++s) {
    const std::string k = "step" + std::to_string(s) + ".";
    const double epoch_f = values.FindValue(k + "epoch_f")->get<double>();
    const StepStats stats = trainer.Step(Images(), Targets(), epoch_f);
    EXPECT_NEAR(stats.lr, values.FindValue(k + "lr/0")->get<double>(), 1e-12);
    EXPECT_NEAR(stats.loss, values.FindValue(k + "loss")->get<double>(), 1e-5);
    const double ref_norm = values.FindValue(k + "total_grad_norm_preclip")->get<double>();
    EXPECT_NEAR(stats.grad_norm, ref_norm, 2e-4 * ref_norm);  // gradients agree to 2e-4 relative
    const double ref_coef = values.FindValue(k + "clip_coef")->get<double>();
    EXPECT_NEAR(stats.clip_coef, ref_coef, 2e-4 * ref_coef);
    for (const auto& [name, p] : trainer.trainable()) {
      ExpectNear(p, step.at(k + "params_after/" + name), 1e-6, k + "params_after/" + name);
      const auto& state = static_cast<const torch::optim::AdamWParamState&>(
          *trainer.optimizer().state().at(c10::guts::to_string(p.unsafeGetTensorImpl())));
      const torch::Tensor m = step.at(k + "exp_avg/" + name), v = step.at(k + "exp_avg_sq/" + name);
      EXPECT_LE(MaxAbs(state.exp_avg() - m), 2e-4 * MaxAbs(m)) << k << "exp_avg/" << name;
      EXPECT_LE(MaxAbs(state.exp_avg_sq() - v), 2e-4 * MaxAbs(v) + 1e-20) << k << "exp_avg_sq/" << name;
    }
  }
  EXPECT_EQ(trainer.step(), 2);
}

}  // namespace
}  // namespace train
}  // namespace scal3r
