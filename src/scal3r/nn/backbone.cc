#include "scal3r/nn/backbone.h"

#include "scal3r/util/logging.h"

namespace scal3r {
namespace nn {

Cut3rBackbone::Cut3rBackbone(Cut3rModel model, const Cut3rStreamOptions& options)
    : model_(model), stream_(model, options) {}

void Backbone::SaveState(BinaryWriter&) const {
  SCAL3R_THROW() << "the " << name() << " backbone cannot be saved into a run checkpoint";
}

void Backbone::LoadState(BinaryReader&) {
  SCAL3R_THROW() << "the " << name() << " backbone cannot be restored from a run checkpoint";
}

void Cut3rBackbone::SaveState(BinaryWriter& w) const { stream_.Save(w); }
void Cut3rBackbone::LoadState(BinaryReader& r) { stream_.Load(r); }
void Stream3rBackbone::SaveState(BinaryWriter& w) const { stream_.Save(w); }
void Stream3rBackbone::LoadState(BinaryReader& r) { stream_.Load(r); }

void Cut3rBackbone::set_precision(Precision precision) {
  CheckPrecision(precision, model_->pose_token.device());
  precision_ = precision;
}

BackboneFrame Cut3rBackbone::Step(const torch::Tensor& image, const std::vector<torch::Tensor>& refs, bool reset_flag) {
  {
    const AutocastScope autocast(precision_, image.device());
    last_ = stream_.Step(image, refs, reset_flag);
  }
  BackboneFrame f;
  // float32 whatever the compute precision (nn/precision.h).
  f.camera_token = last_.camera_token.to(torch::kFloat32);
  f.relative_poses = last_.relative_poses.to(torch::kFloat32);
  f.points_cam = last_.head.pts3d_in_self_view.to(torch::kFloat32);
  f.conf_cam = last_.head.conf_self.to(torch::kFloat32);
  f.keyframe_points = f.points_cam;
  f.keyframe_conf = f.conf_cam;
  if (last_.head.camera_pose.defined()) {
    // [B, 7] t, qw qx qy qz (camera-to-world) -> [B, 4, 4].
    const torch::Tensor p = last_.head.camera_pose.to(torch::kFloat64);
    torch::Tensor q = p.narrow(1, 3, 4);
    q = q / q.norm(2, 1, true);
    const torch::Tensor w = q.select(1, 0), x = q.select(1, 1), y = q.select(1, 2), z = q.select(1, 3);
    const torch::Tensor R = torch::stack({1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
                                          2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                                          2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)},
                                         1)
                                .reshape({-1, 3, 3});
    torch::Tensor T = torch::eye(4, p.options()).repeat({p.size(0), 1, 1});
    T.narrow(1, 0, 3).narrow(2, 0, 3).copy_(R);
    T.narrow(1, 0, 3).select(2, 3).copy_(p.narrow(1, 0, 3));
    f.world_from_cam = T;
  }
  return f;
}

Stream3rBackbone::Stream3rBackbone(Stream3rModel model, const Stream3rStreamOptions& options)
    : model_(model), stream_(model, options) {}

torch::Tensor UnprojectDepth(const torch::Tensor& depth, const torch::Tensor& K) {
  const int64_t H = depth.size(1), W = depth.size(2);
  const auto opts = depth.options();
  const torch::Tensor u = torch::arange(W, opts).reshape({1, 1, W}).expand({depth.size(0), H, W});
  const torch::Tensor v = torch::arange(H, opts).reshape({1, H, 1}).expand({depth.size(0), H, W});
  const torch::Tensor d = depth.select(-1, 0);
  const auto k = [&](int r, int c) { return K.select(1, r).select(1, c).reshape({-1, 1, 1}); };
  return torch::stack({(u - k(0, 2)) * d / k(0, 0), (v - k(1, 2)) * d / k(1, 1), d}, -1);
}

void Stream3rBackbone::set_precision(Precision precision) {
  SCAL3R_THROW_CHECK(precision == Precision::kFp32)
      << "precision " << ToString(precision) << ": the STream3R backbone runs in fp32 only so far";
}

BackboneFrame Stream3rBackbone::Step(const torch::Tensor& image, const std::vector<torch::Tensor>& refs, bool) {
  {
    c10::InferenceMode guard;
    last_ = stream_.Step((image + 1.0) * 0.5, refs);
  }
  BackboneFrame f;
  f.camera_token = last_.camera_token;
  f.relative_poses = last_.relative_poses;
  SCAL3R_THROW_CHECK(last_.depth.defined() && last_.world_points.defined())
      << "the STream3R checkpoint needs both the point and the depth head";
  f.points_cam = UnprojectDepth(last_.depth, last_.intrinsic);
  f.intrinsic = last_.intrinsic;
  f.conf_cam = last_.depth_conf;
  f.keyframe_points = last_.world_points;
  f.keyframe_conf = last_.world_points_conf;
  // c2w = inverse of [R | t] (camera-from-world).
  const torch::Tensor E = last_.extrinsic.to(torch::kFloat64);
  const torch::Tensor Rt = E.narrow(2, 0, 3).transpose(1, 2);
  torch::Tensor T = torch::eye(4, E.options()).repeat({E.size(0), 1, 1});
  T.narrow(1, 0, 3).narrow(2, 0, 3).copy_(Rt);
  T.narrow(1, 0, 3).select(2, 3).copy_(-torch::matmul(Rt, E.narrow(2, 3, 1)).squeeze(-1));
  f.world_from_cam = T;
  return f;
}

}  // namespace nn
}  // namespace scal3r
