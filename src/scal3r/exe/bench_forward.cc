// scal3r bench forward: per-frame time of encoder, decoder and heads of the CUT3R / Scal3R model
// with random weights, for the tiny, 224-linear and 512-DPT configurations, next to the sgemm
// GFLOP/s measured in the same process (the yardstick to compare machines and builds).
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "scal3r/exe/bench_forward.h"
#include "scal3r/exe/command.h"
#include "scal3r/nn/backbone.h"
#include "scal3r/nn/cut3r_model.h"
#include "scal3r/nn/cut3r_stream.h"
#include "scal3r/nn/flop_counter.h"
#include "scal3r/nn/precision.h"
#include "scal3r/nn/stream3r_stream.h"
#include "scal3r/nn/torch_util.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/process_stats.h"
#include "scal3r/util/process_tuning.h"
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
       384, 512, 2, false},
  };
  return configs;
}

// GEMM throughput in `dtype` (float32: OpenBLAS on the CPU; bfloat16: oneDNN) on the shape of a
// ViT-L MLP product, [1536, 1024] x [1024, 4096] (12.9 GFLOP): the yardstick of the stage rates.
double GemmGflops(const torch::Device& device, torch::ScalarType dtype = torch::kFloat32) {
  const int64_t m = 1536, k = 1024, n = 4096;
  const auto opts = torch::TensorOptions().device(device);
  const torch::Tensor a = torch::randn({m, k}, opts).to(dtype), b = torch::randn({k, n}, opts).to(dtype);
  torch::Tensor c = torch::mm(a, b);  // warm-up
  (void)c.sum().item<float>();
  const int reps = 5;
  Timer timer;
  for (int r = 0; r < reps; ++r) c = torch::mm(a, b);
  (void)c.sum().item<float>();
  return 2.0 * m * k * n * reps / timer.ElapsedSeconds() / 1e9;
}

// The process's tuning (util/process_tuning.h) as the table header shows it.
std::string TuningLine() {
  const ProcessTuning t = GetProcessTuning();
  const auto or_unset = [](const std::string& v) { return v.empty() ? std::string("unset") : v; };
  return std::string("tuning ") + (t.enabled ? "on" : "off") + ": OMP_WAIT_POLICY " + or_unset(t.omp_wait_policy) +
         ", OpenBLAS core " + or_unset(t.openblas_core) + " (OPENBLAS_CORETYPE " + or_unset(t.openblas_coretype) +
         "), heap " + (t.heap_keeps_memory ? "kept" : "glibc default");
}

// STream3R / Scal3R-STream3R: "tiny" (the parity fixture's configuration at 56x84) and "518"
// (the released model, 1.22 B parameters, at 518x392), with up to 4 references per frame.
int BenchForwardStream3r(const BenchForwardOptions& options, const torch::Device& device, double gflops) {
  std::printf("%-6s %9s %8s %7s %9s %9s %9s %9s %9s %9s %9s %9s\n", "config", "frame", "params", "build_s",
              "aggr_ms", "camera_ms", "dpt_ms", "total_ms", "frames/s", "GFLOP/s*s", "cache_MiB", "peak_MiB");
  nlohmann::ordered_json json;
  json["backbone"] = "stream3r";
  json["device"] = options.device;
  json["threads"] = torch::get_num_threads();
  json["tuning"] = ProcessTuningJson();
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
    const int64_t params = nn::CountParameters(*model);
    nn::Stream3rStream stream(model);
    const torch::Tensor image = torch::rand({1, 3, height, width}, torch::TensorOptions().device(device));
    std::vector<torch::Tensor> tokens;
    nn::Stream3rTimings sum;
    double total_s = 0.0;
    int timed = 0;
    for (int f = 0; f < options.warmup + frames; ++f) {
      std::vector<torch::Tensor> refs;
      for (size_t k = 0; k < tokens.size() && k < 4; ++k) refs.push_back(tokens[tokens.size() - 1 - k]);
      nn::Stream3rTimings t;
      Timer frame_timer;
      const nn::Stream3rFrameOutput out = stream.Step(image, refs, &t);
      (void)out.depth.sum().item<float>();  // wait for the device
      stream.Commit();
      tokens.push_back(out.camera_token);
      const double frame_s = frame_timer.ElapsedSeconds();
      if (f >= options.warmup) {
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
  std::printf("(frames after the warm-up are timed; the KV cache grows by one frame per frame in causal mode; "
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

namespace {

struct StageFigures {
  double seconds = 0, gflop = 0;
  double gflops() const { return seconds > 0 ? gflop / seconds : 0.0; }  // the achieved rate
};

// One configuration in one precision on the current thread count.
struct Cut3rBenchRun {
  int timed = 0;
  std::vector<int> references;  // per timed frame
  double frame_s = 0;
  StageFigures encoder, decoder, heads;
  double peak_mib = 0;
  torch::Tensor first_points;
};

// `warmup` + `frames` frames through nn::Cut3rBackbone as a run drives it (up to 4 references, the
// most recent first; state written back), then one more untimed frame with the FLOP counter on.
Cut3rBenchRun RunCut3rFrames(const nn::Cut3rModel& model, nn::Precision precision, const torch::Tensor& image,
                             int warmup, int frames) {
  nn::Cut3rTimings t;
  nn::Cut3rStreamOptions stream_options;
  stream_options.timings = &t;
  nn::Cut3rBackbone backbone(model, stream_options);
  backbone.set_precision(precision);
  std::vector<torch::Tensor> tokens;
  Cut3rBenchRun run;
  const auto references = [&] {
    std::vector<torch::Tensor> refs;
    if (model->config.relative_pose) {
      for (size_t k = 0; k < tokens.size() && k < 4; ++k) refs.push_back(tokens[tokens.size() - 1 - k]);
    }
    return refs;
  };
  double total_s = 0;
  for (int f = 0; f < warmup + frames; ++f) {
    const std::vector<torch::Tensor> refs = references();
    Timer frame_timer;
    const nn::BackboneFrame out = backbone.Step(image, refs, false);
    (void)out.points_cam.sum().item<float>();  // wait for the device
    backbone.Commit();
    const double frame_s = frame_timer.ElapsedSeconds();
    tokens.push_back(out.camera_token);
    if (f == 0) run.first_points = out.points_cam;
    if (f < warmup) continue;
    run.encoder.seconds += t.encoder_s;
    run.decoder.seconds += t.decoder_s;
    run.heads.seconds += t.head_s;
    total_s += frame_s;
    run.references.push_back(static_cast<int>(refs.size()));
    ++run.timed;
  }
  const double n = std::max(1, run.timed);
  run.frame_s = total_s / n;
  run.encoder.seconds /= n;
  run.decoder.seconds /= n;
  run.heads.seconds /= n;
  run.peak_mib = static_cast<double>(PeakRssBytes()) / (1024.0 * 1024.0);
  {
    // The FLOPs of one more frame with as many references as the last timed one.
    if (!tokens.empty()) tokens.pop_back();
    const std::vector<torch::Tensor> refs = references();
    nn::FlopCounter counter;
    const nn::BackboneFrame out = backbone.Step(image, refs, false);
    (void)out.points_cam.sum().item<float>();
    backbone.Discard();
    run.encoder.gflop = counter.stage("encoder") / 1e9;
    run.decoder.gflop = counter.stage("decoder") / 1e9;
    run.heads.gflop = counter.stage("heads") / 1e9;
  }
  return run;
}

nlohmann::ordered_json StageJson(const StageFigures& s, double gemm_gflops) {
  nlohmann::ordered_json j;
  j["ms"] = 1e3 * s.seconds;
  j["gflop"] = s.gflop;
  j["gflops"] = s.gflops();
  j["share_of_gemm_rate"] = gemm_gflops > 0 ? s.gflops() / gemm_gflops : 0.0;
  return j;
}

// One full pass over configurations and precisions at the current thread count.
nlohmann::ordered_json BenchCut3rPass(const BenchForwardOptions& options, const torch::Device& device,
                                      const std::vector<nn::Precision>& precisions, int threads) {
  const double gflops = GemmGflops(device);
  const bool lower = std::any_of(precisions.begin(), precisions.end(), [](nn::Precision p) { return p != nn::Precision::kFp32; });
  const double bf16_gflops = lower && !device.is_cuda() ? GemmGflops(device, torch::kBFloat16) : 0.0;
  std::printf("\n%d thread%s: sgemm [1536x1024]x[1024x4096] %.1f GFLOP/s", threads, threads == 1 ? "" : "s", gflops);
  if (bf16_gflops > 0) std::printf(", bf16 GEMM %.1f GFLOP/s", bf16_gflops);
  std::printf("\n%-16s %9s %8s %7s %10s %10s %10s %10s %9s %9s %9s\n", "config", "frame", "params", "build_s",
              "encoder_ms", "decoder_ms", "heads_ms", "total_ms", "frames/s", "GFLOP/s*s", "peak_MiB");
  nlohmann::ordered_json pass;
  pass["threads"] = threads;
  pass["sgemm_gflops"] = gflops;
  if (bf16_gflops > 0) pass["bf16_gemm_gflops"] = bf16_gflops;
  std::vector<std::string> rate_lines;
  const std::vector<std::string> wanted =
      SplitString(options.configs.empty() ? "tiny,224-linear,512-dpt" : options.configs, ',');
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
    const int64_t params = nn::CountParameters(*model);

    const torch::Tensor image = torch::rand({1, 3, height, width}, torch::TensorOptions().device(device)) * 2 - 1;
    nlohmann::ordered_json entry;
    entry["frame_hw"] = {height, width};
    entry["params"] = params;
    entry["build_s"] = build_s;
    torch::Tensor fp32_points;
    for (const nn::Precision precision : precisions) {
      const Cut3rBenchRun run = RunCut3rFrames(model, precision, image, options.warmup, frames);
      // The first frame's self point map against float32's (same image, fresh state).
      double rel_median = 0, rel_max = 0;
      const bool compared = precision != nn::Precision::kFp32 && fp32_points.defined();
      if (precision == nn::Precision::kFp32) {
        fp32_points = run.first_points;
      } else if (compared) {
        const torch::Tensor rel =
            ((run.first_points - fp32_points).norm(2, -1) / fp32_points.norm(2, -1).clamp_min(1e-12)).flatten();
        rel_median = rel.median().item<double>();
        rel_max = rel.max().item<double>();
      }
      char frame[32];
      std::snprintf(frame, sizeof(frame), "%lldx%lld", static_cast<long long>(height), static_cast<long long>(width));
      const std::string label = name + (precisions.size() > 1 ? std::string("/") + nn::ToString(precision) : "");
      std::printf("%-16s %9s %7.1fM %7.1f %10.1f %10.1f %10.1f %10.1f %9.3f %9.1f %9.0f", label.c_str(), frame,
                  static_cast<double>(params) / 1e6, build_s, 1e3 * run.encoder.seconds, 1e3 * run.decoder.seconds,
                  1e3 * run.heads.seconds, 1e3 * run.frame_s, 1.0 / run.frame_s, gflops * run.frame_s, run.peak_mib);
      if (compared) std::printf("  pts vs fp32: median %.2e max %.2e", rel_median, rel_max);
      std::printf("\n");
      const double gemm = precision == nn::Precision::kFp32 || device.is_cuda() ? gflops : bf16_gflops;
      char line[512];
      std::snprintf(line, sizeof(line),
                    "%-16s %8.3g %8.3g %8.3g   %7.1f %5.0f%%  %7.1f %5.0f%%  %7.1f %5.0f%%", label.c_str(),
                    run.encoder.gflop, run.decoder.gflop, run.heads.gflop, run.encoder.gflops(),
                    100 * run.encoder.gflops() / gemm, run.decoder.gflops(), 100 * run.decoder.gflops() / gemm,
                    run.heads.gflops(), 100 * run.heads.gflops() / gemm);
      rate_lines.push_back(line);
      nlohmann::ordered_json e;
      e["frames_timed"] = run.timed;
      e["warmup_frames"] = options.warmup;
      e["references"] = run.references;
      e["encoder_ms"] = 1e3 * run.encoder.seconds;
      e["decoder_ms"] = 1e3 * run.decoder.seconds;
      e["heads_ms"] = 1e3 * run.heads.seconds;
      e["frame_ms"] = 1e3 * run.frame_s;
      e["frame_s"] = run.frame_s;
      e["frames_per_s"] = 1.0 / run.frame_s;
      e["frame_cost_in_sgemm_gflop"] = gflops * run.frame_s;
      e["gemm_gflops"] = gemm;
      e["stages"]["encoder"] = StageJson(run.encoder, gemm);
      e["stages"]["decoder"] = StageJson(run.decoder, gemm);
      e["stages"]["heads"] = StageJson(run.heads, gemm);
      e["peak_rss_mib"] = run.peak_mib;
      if (compared) e["points_rel_diff_vs_fp32"] = {{"median", rel_median}, {"max", rel_max}};
      if (precisions.size() == 1) {
        for (const auto& item : e.items()) entry[item.key()] = item.value();
      }
      entry["precision"][nn::ToString(precision)] = e;
    }
    pass["configs"][name] = entry;
  }
  std::printf("%-16s %8s %8s %8s   %14s  %14s  %14s\n", "GFLOP per frame", "encoder", "decoder", "heads",
              "enc GFLOP/s", "dec GFLOP/s", "heads GFLOP/s");
  for (const std::string& line : rate_lines) std::printf("%s\n", line.c_str());
  std::printf("(%% of the GEMM rate of this precision in this process; FLOPs of products and convolutions, "
              "counted on one extra frame)\n");
  return pass;
}

// The same benchmark in a child process with SCAL3R_TUNING=off; its JSON.
nlohmann::ordered_json RunUntunedBaseline(const BenchForwardOptions& options) {
  const std::filesystem::path json = std::filesystem::temp_directory_path() /
                                     ("scal3r_bench_forward_untuned_" + std::to_string(::getpid()) + ".json");
  std::vector<std::string> args = {"scal3r", "bench", "forward", "--backbone", options.backbone, "--frames",
                                   std::to_string(options.frames), "--warmup", std::to_string(options.warmup),
                                   "--threads", options.threads, "--precision", options.precisions,
                                   "--device", options.device, "--json", json.string()};
  if (!options.configs.empty()) args.insert(args.end(), {"--configs", options.configs});
  if (options.height > 0) args.insert(args.end(), {"--height", std::to_string(options.height)});
  if (options.width > 0) args.insert(args.end(), {"--width", std::to_string(options.width)});
  std::printf("\n== baseline: the same benchmark with SCAL3R_TUNING=off (child process)\n");
  std::fflush(stdout);
  const int code =
      WaitForChild(SpawnSelf(args, {"SCAL3R_TUNING=off"}, "the untuned baseline", VariablesAddedByTuning()));
  SCAL3R_THROW_CHECK(code == 0) << "the untuned baseline (scal3r bench forward with SCAL3R_TUNING=off) exited with " << code;
  nlohmann::ordered_json j = nlohmann::ordered_json::parse(ReadFileToString(json));
  std::filesystem::remove(json);
  return j;
}

}  // namespace

int BenchForward(const BenchForwardOptions& options) {
  const torch::Device device(options.device);
  std::vector<int> thread_counts;
  for (const std::string& t : SplitString(options.threads, ',')) {
    int n = 0;
    SCAL3R_THROW_CHECK(ParseInt(t, &n) && n >= 1) << "--threads: '" << t << "' is not a thread count >= 1";
    thread_counts.push_back(n);
  }
  SCAL3R_THROW_CHECK(!thread_counts.empty()) << "--threads: none given";
  SCAL3R_THROW_CHECK(options.warmup >= 0) << "--warmup " << options.warmup << ": expected >= 0";
  nn::SetComputeThreads(thread_counts.front());
  if (options.backbone == "stream3r") {
    SCAL3R_THROW_CHECK(options.precisions == "fp32")
        << "--precision " << options.precisions << ": the STream3R backbone runs in fp32 only so far";
    SCAL3R_THROW_CHECK(options.baseline.empty()) << "--baseline: CUT3R only";
    SCAL3R_THROW_CHECK(thread_counts.size() == 1) << "--threads " << options.threads << ": one count for STream3R";
    const double gflops = GemmGflops(device);
    std::printf("scal3r bench forward --backbone stream3r: device %s, %d threads, sgemm %.1f GFLOP/s\n%s\n",
                options.device.c_str(), thread_counts.front(), gflops, TuningLine().c_str());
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
  std::printf("scal3r bench forward: device %s, %d warm-up frame%s\n%s\n", options.device.c_str(), options.warmup,
              options.warmup == 1 ? "" : "s", TuningLine().c_str());
  nlohmann::ordered_json json;
  json["device"] = options.device;
  json["tuning"] = ProcessTuningJson();
  for (size_t i = 0; i < thread_counts.size(); ++i) {
    const int threads = thread_counts[i];
    nn::SetComputeThreads(threads);
    nlohmann::ordered_json pass = BenchCut3rPass(options, device, precisions, threads);
    if (i == 0) {
      // The first pass at the top level (the layout before thread lists existed).
      json["threads"] = threads;
      for (const auto& item : pass.items()) {
        if (item.key() != "threads") json[item.key()] = item.value();
      }
    }
    if (thread_counts.size() > 1) json["by_threads"][std::to_string(threads)] = pass;
  }
  std::printf("(GFLOP/s*s: one frame's time expressed as sgemm work, comparable across machines; "
              "peak_MiB is the process peak so far)\n");
  if (thread_counts.size() > 1) {
    std::printf("\nthread scaling (frame time at %d threads / at each count):\n", thread_counts.front());
    for (const auto& [name, entry] : json["configs"].items()) {
      for (const auto& [precision, e] : entry["precision"].items()) {
        std::printf("  %-12s %-5s", name.c_str(), precision.c_str());
        const double base = e["frame_s"].get<double>();
        for (const int threads : thread_counts) {
          const double s = json["by_threads"][std::to_string(threads)]["configs"][name]["precision"][precision]["frame_s"];
          std::printf("  %d: %.3f s (x%.2f)", threads, s, base / s);
        }
        std::printf("\n");
      }
    }
  }
  if (options.baseline == "untuned") {
    const nlohmann::ordered_json untuned = RunUntunedBaseline(options);
    std::printf("\ntuned vs untuned (SCAL3R_TUNING=off), same binary, same machine, one run:\n");
    std::printf("  %-12s %-5s %7s %12s %12s %8s\n", "config", "prec", "threads", "untuned_s", "tuned_s", "speed-up");
    nlohmann::ordered_json baseline;  // filled apart: `mine` may be `json` itself, walked meanwhile
    for (const int threads : thread_counts) {
      const std::string key = std::to_string(threads);
      const nlohmann::ordered_json& mine = thread_counts.size() > 1 ? json["by_threads"][key] : json;
      const nlohmann::ordered_json& theirs = thread_counts.size() > 1 ? untuned["by_threads"][key] : untuned;
      for (const auto& [name, entry] : mine["configs"].items()) {
        for (const auto& [precision, e] : entry["precision"].items()) {
          const double tuned_s = e["frame_s"].get<double>();
          const double untuned_s = theirs.at("configs").at(name).at("precision").at(precision).at("frame_s").get<double>();
          std::printf("  %-12s %-5s %7d %12.3f %12.3f %7.2fx\n", name.c_str(), precision.c_str(), threads, untuned_s,
                      tuned_s, untuned_s / tuned_s);
          baseline[key][name][precision] = {
              {"untuned_frame_s", untuned_s}, {"tuned_frame_s", tuned_s}, {"speedup", untuned_s / tuned_s}};
        }
      }
    }
    json["untuned_baseline"] = baseline;
    json["untuned_baseline_tuning"] = untuned.at("tuning");
  }
  if (!options.json.empty()) WriteFileAtomically(options.json, json.dump(2) + "\n");
  return 0;
}

}  // namespace scal3r
