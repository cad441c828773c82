// scal3r bench forward: per-frame time of encoder, decoder and heads of the CUT3R / Scal3R model
// with random weights, for the tiny, 224-linear and 512-DPT configurations, next to the sgemm
// GFLOP/s measured in the same process (the yardstick to compare machines and builds).
#include <algorithm>
#include <cstdio>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "scal3r/exe/bench_forward.h"
#include "scal3r/nn/cut3r_model.h"
#include "scal3r/nn/cut3r_stream.h"
#include "scal3r/nn/precision.h"
#include "scal3r/nn/stream3r_stream.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/process_stats.h"
#include "scal3r/util/string_util.h"

namespace scal3r {
namespace {

struct BenchConfig {
  std::string name;
  std::string model_string;
  int64_t height, width;
  int default_frames;
  bool tiny_dpt;  // reduced DPT widths (as the parity fixture)
};

const std::vector<BenchConfig>& Configs() {
  static const std::vector<BenchConfig> configs = {
      {"tiny",
       "ARCroco3DStereo(ARCroco3DStereoConfig(state_size=32, state_pe='2d', pos_embed='RoPE100', "
       "rgb_head=True, pose_head=True, head_type='dpt', output_mode='pts3d+pose+relative_pose', "
       "enc_embed_dim=32, enc_depth=2, enc_num_heads=2, dec_embed_dim=24, dec_depth=4, "
       "dec_num_heads=3, num_prompt_tokens=1, use_mask_attention=True, state_dec_num_heads=2, "
       "local_mem_size=16))",
       64, 96, 20, true},
      {"224-linear",
       "ARCroco3DStereo(ARCroco3DStereoConfig(state_size=768, state_pe='2d', pos_embed='RoPE100', "
       "rgb_head=True, pose_head=True, img_size=(224, 224), head_type='linear', "
       "output_mode='pts3d+pose', depth_mode=('exp', -inf, inf), conf_mode=('exp', 1, inf), "
       "pose_mode=('exp', -inf, inf), enc_embed_dim=1024, enc_depth=24, enc_num_heads=16, "
       "dec_embed_dim=768, dec_depth=12, dec_num_heads=12, landscape_only=False))",
       224, 224, 2, false},
      {"512-dpt",
       "ARCroco3DStereo(ARCroco3DStereoConfig(freeze='encoder_and_decoder_and_head', "
       "state_size=768, state_pe='2d', pos_embed='RoPE100', rgb_head=True, pose_head=True, "
       "img_size=(512, 512), head_type='dpt', output_mode='pts3d+pose+relative_pose', "
       "depth_mode=('exp', -inf, inf), conf_mode=('exp', 1, inf), pose_mode=('exp', -inf, inf), "
       "enc_embed_dim=1024, enc_depth=24, enc_num_heads=16, dec_embed_dim=768, dec_depth=12, "
       "dec_num_heads=12, landscape_only=False, num_prompt_tokens=1, use_mask_attention=True))",
       384, 512, 1, false},
  };
  return configs;
}

// GEMM 1024^3 throughput in `dtype` (float32: OpenBLAS on the CPU; bfloat16: oneDNN).
double GemmGflops(const torch::Device& device, torch::ScalarType dtype = torch::kFloat32) {
  const int64_t n = 1024;
  const torch::Tensor a = torch::randn({n, n}, torch::TensorOptions().device(device)).to(dtype);
  const torch::Tensor b = torch::randn({n, n}, torch::TensorOptions().device(device)).to(dtype);
  torch::Tensor c = torch::mm(a, b);  // warm-up
  const int reps = 10;
  Timer timer;
  for (int k = 0; k < reps; ++k) c = torch::mm(a, b);
  (void)c.sum().item<float>();
  return 2.0 * n * n * n * reps / timer.ElapsedSeconds() / 1e9;
}

// STream3R / Scal3R-STream3R: "tiny" (the parity fixture's configuration at 56x84) and "518"
// (the released model, 1.22 B parameters, at 518x392), with up to 4 references per frame.
int BenchForwardStream3r(const BenchForwardOptions& options, const torch::Device& device, double gflops) {
  std::printf("%-6s %9s %8s %7s %9s %9s %9s %9s %9s %9s %9s %9s\n", "config", "frame", "params", "build_s",
              "aggr_ms", "camera_ms", "dpt_ms", "total_ms", "frames/s", "GFLOP/s*s", "cache_MiB", "peak_MiB");
  nlohmann::ordered_json json;
  json["backbone"] = "stream3r";
  json["device"] = options.device;
  json["threads"] = options.threads;
  json["sgemm_gflops"] = gflops;
  for (const std::string& name : SplitString(options.configs.empty() ? "tiny,518" : options.configs, ',')) {
    nn::Stream3rConfig c;  // full size
    int64_t height = 392, width = 518;
    int frames = 2;
    if (name == "tiny") {
      c.embed_dim = 48;
      c.dino_depth = 2;
      c.dino_heads = 4;
      c.dino_mlp_hidden = 192;
      c.depth = 5;
      c.num_heads = 4;
      c.mlp_hidden = 192;
      c.cam_trunk_depth = 2;
      c.cam_heads = 4;
      c.cam_mlp_hidden = 384;
      c.pose_branch_hidden = 48;
      c.dpt_layers = {1, 2, 3, 4};
      c.dpt_features = 16;
      c.dpt_out_channels = {16, 32, 64, 64};
      c.prev_pose_proj_hidden = 192;
      c.rel_pose_decoder_hidden = 384;
      height = 56;
      width = 84;
      frames = 20;
    } else {
      SCAL3R_THROW_CHECK(name == "518") << "unknown STream3R benchmark config '" << name << "' (expected tiny, 518)";
    }
    c.rel_pose = true;
    if (options.frames > 0) frames = options.frames;
    if (options.height > 0) height = options.height;
    if (options.width > 0) width = options.width;
    torch::manual_seed(0);
    Timer build_timer;
    nn::Stream3rModel model(c);
    model->eval();
    model->to(device);
    const double build_s = build_timer.ElapsedSeconds();
    int64_t params = 0;
    for (const auto& p : model->parameters()) params += p.numel();
    nn::Stream3rStream stream(model);
    const torch::Tensor image = torch::rand({1, 3, height, width}, torch::TensorOptions().device(device));
    std::vector<torch::Tensor> tokens;
    nn::Stream3rTimings sum;
    double total_s = 0.0;
    int timed = 0;
    for (int f = 0; f < frames; ++f) {
      std::vector<torch::Tensor> refs;
      for (size_t k = 0; k < tokens.size() && k < 4; ++k) refs.push_back(tokens[tokens.size() - 1 - k]);
      nn::Stream3rTimings t;
      Timer frame_timer;
      const nn::Stream3rFrameOutput out = stream.Step(image, refs, &t);
      (void)out.depth.sum().item<float>();  // wait for the device
      stream.Commit();
      tokens.push_back(out.camera_token);
      const double frame_s = frame_timer.ElapsedSeconds();
      if (frames == 1 || f > 0) {
        sum.aggregator_s += t.aggregator_s;
        sum.camera_head_s += t.camera_head_s;
        sum.dpt_s += t.dpt_s;
        total_s += frame_s;
        ++timed;
      }
    }
    const double n = static_cast<double>(timed);
    const double per_frame_s = total_s / n;
    const double peak_mib = static_cast<double>(PeakRssBytes()) / (1024.0 * 1024.0);
    const double cache_mib = static_cast<double>(stream.cache().Bytes()) / (1024.0 * 1024.0);
    char frame[32];
    std::snprintf(frame, sizeof(frame), "%lldx%lld", static_cast<long long>(height), static_cast<long long>(width));
    std::printf("%-6s %9s %7.1fM %7.1f %9.1f %9.1f %9.1f %9.1f %9.3f %9.1f %9.1f %9.0f\n", name.c_str(), frame,
                static_cast<double>(params) / 1e6, build_s, 1e3 * sum.aggregator_s / n, 1e3 * sum.camera_head_s / n,
                1e3 * sum.dpt_s / n, 1e3 * per_frame_s, 1.0 / per_frame_s, gflops * per_frame_s, cache_mib, peak_mib);
    nlohmann::ordered_json entry;
    entry["frame_hw"] = {height, width};
    entry["params"] = params;
    entry["frames"] = frames;
    entry["frames_timed"] = timed;
    entry["build_s"] = build_s;
    entry["aggregator_ms"] = 1e3 * sum.aggregator_s / n;
    entry["camera_head_ms"] = 1e3 * sum.camera_head_s / n;
    entry["dpt_ms"] = 1e3 * sum.dpt_s / n;
    entry["frame_ms"] = 1e3 * per_frame_s;
    entry["frames_per_s"] = 1.0 / per_frame_s;
    entry["frame_cost_in_sgemm_gflop"] = gflops * per_frame_s;
    entry["kv_cache_mib_after_last_frame"] = cache_mib;
    entry["peak_rss_mib"] = peak_mib;
    json["configs"][name] = entry;
  }
  std::printf("(frames after the first are timed; the KV cache grows by one frame per frame in causal mode; "
              "GFLOP/s*s: one frame's time as sgemm work)\n");
  if (!options.json.empty()) WriteFileAtomically(options.json, json.dump(2) + "\n");
  return 0;
}

}  // namespace

void Cut3rBenchModel(const std::string& name, std::string* model_string, int64_t* height, int64_t* width,
                     bool* tiny_dpt) {
  for (const BenchConfig& c : Configs()) {
    if (c.name != name) continue;
    *model_string = c.model_string;
    *height = c.height;
    *width = c.width;
    *tiny_dpt = c.tiny_dpt;
    return;
  }
  SCAL3R_THROW() << "unknown benchmark config '" << name << "' (expected tiny, 224-linear, 512-dpt)";
}

int BenchForward(const BenchForwardOptions& options) {
  const torch::Device device(options.device);
  torch::set_num_threads(options.threads);
  const double gflops = GemmGflops(device);
  if (options.backbone == "stream3r") {
    SCAL3R_THROW_CHECK(options.precisions == "fp32")
        << "--precision " << options.precisions << ": the STream3R backbone runs in fp32 only so far";
    std::printf("scal3r bench forward --backbone stream3r: device %s, %d threads, sgemm 1024^3 %.1f GFLOP/s\n",
                options.device.c_str(), options.threads, gflops);
    return BenchForwardStream3r(options, device, gflops);
  }
  SCAL3R_THROW_CHECK(options.backbone == "cut3r") << "unknown backbone '" << options.backbone << "'";
  std::vector<nn::Precision> precisions;
  for (const std::string& p : SplitString(options.precisions, ',')) {
    precisions.push_back(nn::PrecisionFromString(p));
    nn::CheckPrecision(precisions.back(), device);
  }
  SCAL3R_THROW_CHECK(!precisions.empty()) << "--precision: none given";
  // float32 first, so that the others are compared with it.
  std::stable_sort(precisions.begin(), precisions.end(),
                   [](nn::Precision a, nn::Precision b) { return a == nn::Precision::kFp32 && b != a; });
  const bool lower = std::any_of(precisions.begin(), precisions.end(), [](nn::Precision p) { return p != nn::Precision::kFp32; });
  const double bf16_gflops = lower && !device.is_cuda() ? GemmGflops(device, torch::kBFloat16) : 0.0;
  std::printf("scal3r bench forward: device %s, %d threads, sgemm 1024^3 %.1f GFLOP/s", options.device.c_str(),
              options.threads, gflops);
  if (bf16_gflops > 0) std::printf(", bf16 gemm 1024^3 %.1f GFLOP/s", bf16_gflops);
  std::printf("\n");
  std::printf("%-16s %9s %8s %7s %10s %10s %10s %10s %9s %9s %9s\n", "config", "frame", "params",
              "build_s", "encoder_ms", "decoder_ms", "heads_ms", "total_ms", "frames/s",
              "GFLOP/s*s", "peak_MiB");
  nlohmann::ordered_json json;
  json["device"] = options.device;
  json["threads"] = options.threads;
  json["sgemm_gflops"] = gflops;
  if (bf16_gflops > 0) json["bf16_gemm_gflops"] = bf16_gflops;
  const std::vector<std::string> wanted = SplitString(options.configs.empty() ? "tiny,224-linear,512-dpt" : options.configs, ',');
  for (const std::string& name : wanted) {
    const BenchConfig* config = nullptr;
    for (const BenchConfig& c : Configs()) {
      if (c.name == name) config = &c;
    }
    SCAL3R_THROW_CHECK(config != nullptr)
        << "unknown benchmark config '" << name << "' (expected tiny, 224-linear, 512-dpt)";
    const int frames = options.frames > 0 ? options.frames : config->default_frames;
    const int64_t height = options.height > 0 ? options.height : config->height;
    const int64_t width = options.width > 0 ? options.width : config->width;

    torch::manual_seed(0);
    Timer build_timer;
    nn::Cut3rConfig model_config = nn::Cut3rConfig::FromModelString(config->model_string);
    if (config->tiny_dpt) {
      model_config.dpt_layer_dims = {8, 16, 24, 32};
      model_config.dpt_feature_dim = 16;
      model_config.dpt_head_dim = 8;
      model_config.dpt_last_dim = 8;
    }
    nn::Cut3rModel model(model_config);
    model->eval();
    model->to(device);
    const double build_s = build_timer.ElapsedSeconds();
    int64_t params = 0;
    for (const auto& p : model->parameters()) params += p.numel();

    const torch::Tensor image =
        torch::rand({1, 3, height, width}, torch::TensorOptions().device(device)) * 2 - 1;
    nlohmann::ordered_json entry;
    entry["frame_hw"] = {height, width};
    entry["params"] = params;
    entry["build_s"] = build_s;
    torch::Tensor fp32_points;
    for (const nn::Precision precision : precisions) {
      // The same work per precision: a fresh state, up to 4 references, the most recent first,
      // as Scal3R queries them; the first frame is a warm-up when there are several.
      nn::Cut3rStream stream(model);
      std::vector<torch::Tensor> tokens;
      nn::Cut3rTimings sum;
      int timed = 0;
      double total_s = 0.0;
      torch::Tensor first_points;
      for (int f = 0; f < frames; ++f) {
        std::vector<torch::Tensor> refs;
        if (model_config.relative_pose) {
          for (size_t k = 0; k < tokens.size() && k < 4; ++k) refs.push_back(tokens[tokens.size() - 1 - k]);
        }
        nn::Cut3rTimings t;
        Timer frame_timer;
        {
          c10::InferenceMode guard;
          const nn::AutocastScope autocast(precision, device);
          nn::Cut3rForwardOptions forward;
          forward.timings = &t;
          const nn::Cut3rFrameOutput out =
              model->ForwardFrame(image, stream.state(), stream.memory(), f == 0, refs, forward);
          tokens.push_back(out.camera_token);
          const torch::Tensor points = out.head.pts3d_in_self_view.to(torch::kFloat32);
          (void)points.sum().item<float>();  // wait for the device
          if (f == 0) first_points = points;
        }
        const double frame_s = frame_timer.ElapsedSeconds();
        if (frames == 1 || f > 0) {
          sum.encoder_s += t.encoder_s;
          sum.decoder_s += t.decoder_s;
          sum.head_s += t.head_s;
          total_s += frame_s;
          ++timed;
        }
      }
      const double n = static_cast<double>(timed);
      const double per_frame_s = total_s / n;
      const double peak_mib = static_cast<double>(PeakRssBytes()) / (1024.0 * 1024.0);
      // The first frame's self point map against float32's (same image, fresh state).
      double rel_median = 0, rel_max = 0;
      if (precision == nn::Precision::kFp32) {
        fp32_points = first_points;
      } else if (fp32_points.defined()) {
        const torch::Tensor rel = ((first_points - fp32_points).norm(2, -1) / fp32_points.norm(2, -1).clamp_min(1e-12))
                                      .flatten();
        rel_median = rel.median().item<double>();
        rel_max = rel.max().item<double>();
      }
      char frame[32];
      std::snprintf(frame, sizeof(frame), "%lldx%lld", static_cast<long long>(height),
                    static_cast<long long>(width));
      const std::string label = name + (precisions.size() > 1 ? std::string("/") + nn::ToString(precision) : "");
      std::printf("%-16s %9s %7.1fM %7.1f %10.1f %10.1f %10.1f %10.1f %9.3f %9.1f %9.0f", label.c_str(), frame,
                  static_cast<double>(params) / 1e6, build_s, 1e3 * sum.encoder_s / n, 1e3 * sum.decoder_s / n,
                  1e3 * sum.head_s / n, 1e3 * per_frame_s, 1.0 / per_frame_s, gflops * per_frame_s, peak_mib);
      if (precision != nn::Precision::kFp32 && fp32_points.defined()) {
        std::printf("  pts vs fp32: median %.2e max %.2e", rel_median, rel_max);
      }
      std::printf("\n");
      nlohmann::ordered_json e;
      e["frames_timed"] = timed;
      e["encoder_ms"] = 1e3 * sum.encoder_s / n;
      e["decoder_ms"] = 1e3 * sum.decoder_s / n;
      e["heads_ms"] = 1e3 * sum.head_s / n;
      e["frame_ms"] = 1e3 * per_frame_s;
      e["frame_s"] = per_frame_s;
      e["frames_per_s"] = 1.0 / per_frame_s;
      e["frame_cost_in_sgemm_gflop"] = gflops * per_frame_s;
      e["peak_rss_mib"] = peak_mib;
      if (precision != nn::Precision::kFp32 && fp32_points.defined()) {
        e["points_rel_diff_vs_fp32"] = {{"median", rel_median}, {"max", rel_max}};
      }
      if (precisions.size() == 1) {
        for (const auto& item : e.items()) entry[item.key()] = item.value();
      }
      entry["precision"][nn::ToString(precision)] = e;
    }
    json["configs"][name] = entry;
  }
  std::printf("(GFLOP/s*s: one frame's time expressed as sgemm work, comparable across machines; "
              "peak_MiB is the process peak so far)\n");
  if (!options.json.empty()) WriteFileAtomically(options.json, json.dump(2) + "\n");
  return 0;
}

}  // namespace scal3r
