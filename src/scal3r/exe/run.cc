// scal3r run: online reconstruction of an image folder or a video (see pipeline/reconstruction.h).
#include <unistd.h>

#include <cstdio>
#include <string>
#include <thread>

#include <CLI/CLI.hpp>
#include <torch/torch.h>

#include "scal3r/exe/command.h"
#include "scal3r/nn/torch_util.h"
#include "scal3r/pipeline/reconstruction.h"
#include "scal3r/util/interrupt.h"
#include "scal3r/util/logging.h"

namespace scal3r {

int RunRun(int argc, char** argv) {
  CLI::App app("Online 3D reconstruction (Scal3R) of an image folder, a video, a camera or a stream.", "scal3r run");
  ReconstructionOptions o;
  int threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  std::string gate = "auto";
  bool skip_pgo = false, no_relative_pose = false;
  std::string preset = "default";
  app.add_option("--preset", preset, "Per-dataset settings: default, tum, scannet, sintel, vkitti, kitti "
                 "(explicit flags override them)")
      ->check(CLI::IsMember({"default", "tum", "scannet", "sintel", "vkitti", "kitti"}))
      ->capture_default_str();
  app.add_option("--input", o.input, "Image folder (sorted by name), video file, a camera (cam:N or /dev/videoN), a "
                 "stream URL (rtsp://..., http://... MJPEG; frames taken as they come), or "
                 "synth:indoor|outdoor?seed=S&frames=N&... (rendered on the fly)")->required();
  app.add_option("--drop-frames", o.frames.drop_frames, "Camera or stream slower to process than it delivers: drop "
                 "the oldest queued frame (follow the camera with the least delay), the newest (arriving) one, "
                 "or never (the capture waits; the camera's driver or the network then drops or buffers)")
      ->check(CLI::IsMember({"oldest", "newest", "never"}))->capture_default_str();
  app.add_option("--queue-size", o.frames.queue_size, "Camera or stream: frames waiting for the model at most")
      ->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--stream-timeout", o.frames.stream_timeout_s, "Camera or stream: seconds without a frame after "
                 "which it has ended (also the time allowed to open it)")
      ->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--weights", o.weights, "Scal3R-CUT3R / Scal3R-STream3R (or plain CUT3R / STream3R) checkpoint: "
                 ".pth, .pt or .safetensors (default: the embedded demonstration model, models/" +
                 std::string(kEmbeddedModelFile) + ": trained on synthetic worlds only, not for real video)");
  app.add_option("--backbone", o.backbone, "cut3r, stream3r, or auto (from the checkpoint's keys)")
      ->check(CLI::IsMember({"auto", "cut3r", "stream3r"}))->capture_default_str();
  app.add_option("--model-config", o.model_config, "STream3R: config.json with what the weights' shapes cannot tell "
                 "(default: config.json next to the weights, else the full-size model)");
  app.add_flag("--crop", o.crop, "STream3R: centre-crop frames to multiples of 14 instead of resizing them");
  app.add_option("--cache-window", o.cache_window, "STream3R: KV cache of the anchor + the last n frames (0: causal)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--loop-weights", o.loop_weights, "dino_salad.ckpt, or a model of scal3r train-loop: enables loop "
                 "closure (default with the embedded model: its loop model, models/" +
                 std::string(kEmbeddedLoopModelFile) + ")");
  bool no_loop_closure = false;
  app.add_flag("--no-loop-closure", no_loop_closure, "No loop closure (also not the embedded loop model)");
  app.add_option("--loop-backbone", o.loop_backbone, "dinov2_vitb14_pretrain.pth, if dino_salad.ckpt lacks the backbone");
  app.add_option("--out", o.out, "Output folder")->capture_default_str();
  app.add_option("--device", o.device, "cpu or cuda")->check(CLI::IsMember({"cpu", "cuda"}))->capture_default_str();
  app.add_option("--threads", threads, "Intra-op threads (default: all cores)")->check(CLI::PositiveNumber);
  app.add_option("--size", o.size, "Preprocessing long side: CUT3R 512 (default) or 224; STream3R a multiple of 14 "
                 "(default 518)")->check(CLI::NonNegativeNumber);
  app.add_option("--frame-interval", o.frames.frame_interval, "Use every n-th frame")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--max-frames", o.frames.max_frames, "Stop after n frames (0: all)")->check(CLI::NonNegativeNumber);
  app.add_option("--reset-interval", o.reset_interval, "Reset the backbone state every n frames (0: never)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--kf-window", o.pipeline.buffer.kf_window, "Keyframes kept as references")->capture_default_str();
  app.add_option("--max-ref-frames", o.pipeline.buffer.max_ref_frames, "References per frame")->capture_default_str();
  app.add_option("--nkf-buffer-size", o.pipeline.buffer.nkf_buffer_size, "Non-keyframes kept as references")
      ->capture_default_str();
  app.add_option("--num-init-frames", o.pipeline.keyframes.num_init_frames, "Leading frames that are keyframes")
      ->capture_default_str();
  app.add_option("--keyframe-overlap-thr", o.pipeline.keyframes.overlap_threshold, "Keyframe overlap threshold")
      ->capture_default_str();
  app.add_option("--kf-gate", gate, "Keyframe-gated state writes: auto (more than 60 views), on, off")
      ->check(CLI::IsMember({"auto", "on", "off"}))
      ->capture_default_str();
  app.add_option("--loop-threshold", o.pipeline.loop.similarity_threshold, "Loop similarity threshold (default: the "
                 "loop model's calibrated one when it has one)")->capture_default_str();
  app.add_option("--loop-gap", o.pipeline.loop.temporal_gap, "Minimum loop gap in frames")->capture_default_str();
  app.add_option("--relpose-gap-power", o.pipeline.noise.gap_power, "Pose graph: a relative pose to a reference g "
                 "frames back gets sigma = base * g^power (the reference's 0.5; larger trusts far references less)")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  app.add_flag("--skip-pgo", skip_pgo, "Pure chaining of relative poses (no pose graph)");
  app.add_flag("--no-relative-pose", no_relative_pose, "CUT3R's own absolute poses (global-anchor baseline)");
  app.add_flag("--kitti", o.kitti_trajectory, "Also write trajectory.kitti");
  app.add_flag("--save-maps", o.save_maps, "Write per-frame depth and confidence maps (maps/*.npy)");
  app.add_option("--point-confidence", o.point_confidence, "Fused cloud: confidence threshold")->capture_default_str();
  app.add_option("--point-subsample", o.point_subsample, "Fused cloud: pixel step")->check(CLI::PositiveNumber)
      ->capture_default_str();
  app.add_option("--calib", o.calib, "Known intrinsics (YAML: width, height, calibration: [fx, fy, cx, cy(, k1, k2, "
                 "p1, p2)]) for cameras.json and the exports instead of the estimate");
  std::vector<std::string> exports;
  app.add_option("--export", exports, "Also export the run: colmap, nerfstudio (comma-separated; into OUT/<format>/)")
      ->delimiter(',')
      ->check(CLI::IsMember({"colmap", "nerfstudio"}));
  app.add_flag("--keep-all-state", o.pipeline.keep_all_state, "Hold every view's camera token and histories, and the "
               "keyframes' points and per-frame records in memory (the default drops what no later view reads and "
               "spools the rest to OUT; same outputs, flat memory on long runs)");
  app.add_option("--pgo-full-views", o.pipeline.pgo_full_views, "The pose graph keeps every view of the last N; older "
                 "non-keyframes leave it as fixed offsets to their keyframe (0: keep every view)")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  app.add_option("--reject-above", o.pipeline.pgo.finalize.reject_above,
                 "Final pose-graph solve: after convergence, leave out the factors whose whitened residual is above "
                 "this (e.g. 1.345, Huber's threshold) and solve again, twice at most; 0: keep every factor (the "
                 "reference's behaviour). Helps against gross relative-pose outliers, not against false loops")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  bool sync_global = false;
  app.add_flag("--sync-global-solves", sync_global, "Run the pose graph's global solves inside the update instead of "
               "in the background: slower, but the result no longer depends on timing (reproducible runs)");
  app.add_option("--checkpoint-every", o.checkpoint_every, "Write the complete run state to OUT/checkpoint.bin every N "
                 "input frames (atomically; also on Ctrl-C / SIGTERM and when a live input ends; removed when the "
                 "input is done). 0: never")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  app.add_flag("--resume", o.resume, "Continue the run in OUT from OUT/checkpoint.bin (the same command line plus "
               "--resume): the same outputs as an uninterrupted run, bit for bit on CPU with the same --threads and "
               "--sync-global-solves");
  app.add_flag("--report", o.report, "Also write OUT/report.html (plots and a 3-D viewer; scored against the ground "
               "truth of a synth: input)");
  app.add_option("--precision", o.precision, "Backbone compute precision: fp32, bf16 (CPU with AVX-512 bf16: about 4x "
                 "faster; outputs stay float32), fp16 (CUDA)")
      ->check(CLI::IsMember({"fp32", "bf16", "fp16"}))
      ->capture_default_str();
  std::string state_update = "cut3r", ttt3r_mode = "attn";
  app.add_option("--state-update", state_update, "CUT3R: how the state is written after a frame: cut3r (replaced) "
                 "or ttt3r (TTT3R's training-free per-token weighted update, as the official research revision)")
      ->check(CLI::IsMember({"cut3r", "ttt3r"}))
      ->capture_default_str();
  app.add_option("--ttt3r-mode", ttt3r_mode, "With --state-update ttt3r: the weight from the state's cross-attention "
                 "to the image (attn) or from how far each state token moved (delta)")
      ->check(CLI::IsMember({"attn", "delta"}))
      ->capture_default_str();
  app.add_option("--ttt3r-bias", o.state_update.bias, "With --state-update ttt3r: added before the sigmoid (larger: "
                 "closer to cut3r's full update)")->capture_default_str();
  app.add_option("--ttt3r-scale", o.state_update.scale, "With --ttt3r-mode delta: multiplies 1 - cos")
      ->capture_default_str();
  app.add_option("--serve", o.serve_port, "Live view on http://127.0.0.1:PORT/ while the run goes (poses and points "
                 "pushed as frames arrive; 0: any free port, printed)")
      ->check(CLI::Range(0, 65535));
  app.add_option("--serve-linger", o.serve_linger_s, "With --serve: keep serving this many seconds after the run "
                 "(-1: until Ctrl-C)")
      ->capture_default_str();
  if (const auto code = ParseCommandLine(app, argc, argv)) return *code;
  return RunGuarded([&] {
    o.exports.clear();
    for (const std::string& e : exports) o.exports.push_back(ExportFormatFromString(e));
    const bool embedded = o.weights.empty();
    if (embedded) {
      o.weights = FindModelFile(kEmbeddedModelFile);
      spdlog::info("weights: the embedded demonstration model {} (trained on synthetic worlds only; not for real video)",
                   o.weights.string());
    }
    const std::filesystem::path weights = o.weights;
    // The preset of the backbone first, then the flags given on the command line over it.
    o.backbone = ResolveBackbone(o);
    ApplyReconstructionPreset(preset, o.backbone, &o);
    gate = o.pipeline.gate == OnlinePipelineOptions::Gate::kOff ? "off"
           : o.pipeline.gate == OnlinePipelineOptions::Gate::kOn ? "on" : "auto";
    app.clear();
    if (const auto code = ParseCommandLine(app, argc, argv)) return *code;
    if (embedded) o.weights = weights;
    o.state_update.rule = nn::StateUpdateRuleFromString(state_update);
    o.state_update.mode = nn::Ttt3rModeFromString(ttt3r_mode);
    if (!o.state_update.ttt3r()) {
      for (const char* flag : {"--ttt3r-mode", "--ttt3r-bias", "--ttt3r-scale"}) {
        SCAL3R_THROW_CHECK(app.get_option(flag)->count() == 0) << flag << " applies with --state-update ttt3r only";
      }
    }
    o.loop_threshold_from_model = app.get_option("--loop-threshold")->count() == 0;
    o.confidence_from_model = app.get_option("--point-confidence")->count() == 0;
    if (no_loop_closure) {
      o.loop_weights.clear();
    } else if (embedded && o.loop_weights.empty()) {
      std::string why;
      if (const auto loop = TryFindModelFile(kEmbeddedLoopModelFile, &why)) {
        o.loop_weights = *loop;
        spdlog::info("loop closure: the embedded loop model {}", o.loop_weights.string());
      } else {
        spdlog::warn("no embedded loop model, loop closure off ({})", why);
      }
    }
    o.backbone = ResolveBackbone(o);
    o.pipeline.enable_pgo = !skip_pgo;
    o.pipeline.pgo.background = !sync_global;
    o.relative_pose = !no_relative_pose;
    o.pipeline.gate = gate == "on" ? OnlinePipelineOptions::Gate::kOn
                                   : gate == "off" ? OnlinePipelineOptions::Gate::kOff : OnlinePipelineOptions::Gate::kAuto;
    nn::SetComputeThreads(threads);
    // Ctrl-C / SIGTERM: finish the frame and write the outputs (a second one aborts).
    InstallInterruptHandler();
    ProgressLine progress("scal3r run");
    const ReconstructionSummary s =
        RunReconstruction(o, [&](int64_t done, int64_t total) { progress.Update(done, total); });
    std::printf("scal3r run: %lld frames (%lld views), %lld keyframes, %lld loops, %lld points, %.1f s (%.2f fps)\n"
                "  outputs in %s: trajectory.tum, keyframes.txt, points.ply, cameras.json, run.json\n",
                static_cast<long long>(s.frames), static_cast<long long>(s.views), static_cast<long long>(s.keyframes),
                static_cast<long long>(s.loops), static_cast<long long>(s.points), s.seconds,
                static_cast<double>(s.frames) / s.seconds, o.out.string().c_str());
    if (s.input_dropped_frames > 0) {
      std::printf("  %lld captured frames dropped (--drop-frames %s)\n", static_cast<long long>(s.input_dropped_frames),
                  o.frames.drop_frames.c_str());
    }
    if (s.interrupted) std::printf("  interrupted: the outputs cover the %lld frames done\n", static_cast<long long>(s.frames));
    if (s.checkpoints > 0 && (s.interrupted || std::filesystem::exists(o.out / "checkpoint.bin"))) {
      std::printf("  checkpoint: %s (go on with the same command line and --resume)\n",
                  (o.out / "checkpoint.bin").string().c_str());
    }
    return kExitSuccess;
  });
}

}  // namespace scal3r
