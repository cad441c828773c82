// Timestamps: the file stems when every one is a number (TUM-style names), else frame indices.
// `scal3r run`: frames from a folder or video -> the reference's preprocessing -> the online
// pipeline -> trajectory, keyframes, point cloud, per-frame intrinsics (cameras.json) and a run
// report in an output folder, optionally exported for COLMAP / nerfstudio. Files are
// written as the run goes (trajectory.tum and keyframes.txt grow per view), so a crash leaves
// valid partial results; at the end they are replaced atomically by the final versions.
#pragma once

#include <filesystem>
#include <functional>
#include <string>

#include "scal3r/export/run_export.h"
#include "scal3r/io/frame_source.h"
#include "scal3r/nn/state_update.h"
#include "scal3r/pipeline/online_pipeline.h"

namespace scal3r {

// A frame's point map as `ReconstructionOptions::on_frame_points` receives it (benchmarks that
// score the reconstruction against depth, pipeline/benchmark.h). Valid during the call only.
struct FramePointMap {
  int64_t frame = 0;              // position in the input (SourceFrame::index)
  int width = 0, height = 0;      // network resolution
  const float* points = nullptr;  // [height, width, 3] camera-frame points
  const float* conf = nullptr;    // [height, width]
  // The preprocessing and the frame as read: NetworkToOriginalPixel (io/camera_intrinsics.h) maps a
  // network pixel to the original frame.
  const PreprocessedImage* pre = nullptr;
  int original_width = 0, original_height = 0;
};

struct ReconstructionOptions {
  // Image folder, video file, a live input (io/live_source.h: cam:N, /dev/videoN, or a stream URL
  // such as rtsp:// or http:// MJPEG; trajectory timestamps are then capture times in Unix
  // seconds), or a `synth:` spec (render/synth.h: frames rendered on the fly, the ground truth
  // written into `out` as groundtruth.tum, intrinsics.txt, revisits.txt, world.json).
  std::filesystem::path input;
  // When not empty, the frames in this order instead of the listing of `input` (which then only
  // names the run); benchmarks pass a dataset's frames this way.
  std::vector<std::filesystem::path> input_files;
  std::filesystem::path weights;  // Scal3R-CUT3R / CUT3R / Scal3R-STream3R / STream3R checkpoint
  std::string backbone = "auto";  // auto (from the checkpoint), cut3r, stream3r
  std::filesystem::path model_config;  // STream3R: config.json (default: next to the weights)
  std::filesystem::path loop_weights;   // dino_salad.ckpt (enables loop closure)
  std::filesystem::path loop_backbone;  // dinov2_vitb14_pretrain.pth, when dino_salad lacks it
  // A loop model trained by `scal3r train-loop` carries its input size (always used) and a
  // calibrated similarity threshold, used instead of pipeline.loop.similarity_threshold unless false.
  bool loop_threshold_from_model = true;
  // A backbone file with "scal3r_min_confidence" sets pipeline.keyframes.min_confidence and
  // point_confidence to it unless false (the CLI: unless --point-confidence is given).
  bool confidence_from_model = true;
  std::filesystem::path out = "scal3r_out";
  FrameSourceOptions frames;
  int size = 0;              // 0: the backbone's (CUT3R 512, or 224; STream3R 518, a multiple of 14)
  bool crop = false;         // STream3R: centre-crop to multiples of 14 instead of resizing
  int cache_window = 0;      // STream3R: 0 causal KV cache, else anchor + last n frames
  int reset_interval = 0;    // reset the state every N frames (0: never); adds overlap views
  bool relative_pose = true;  // false: CUT3R's own absolute poses (the global-anchor baseline)
  // pipeline.keep_all_state false (default) also keeps the run's memory flat over long inputs: the
  // keyframes' points (for points.ply) and run.json's per-frame records go to spool files in
  // `out` and are read back at the end; true holds them (the earlier behaviour). Same outputs.
  OnlinePipelineOptions pipeline;
  std::string device = "cpu";
  // The backbone's compute precision: fp32, bf16 (CPU: oneDNN, ~4x faster on AVX-512 bf16
  // hardware), fp16 (CUDA); outputs and everything downstream stay float32 (nn/precision.h).
  std::string precision = "fp32";
  // CUT3R: how the recurrent state is written after a frame (nn/state_update.h): CUT3R's own
  // replacement (default) or TTT3R's per-token weighted update. STream3R has no such state.
  nn::StateUpdateOptions state_update;
  bool kitti_trajectory = false;  // also write trajectory.kitti
  double point_confidence = 1.2;  // fused cloud: self points with confidence above this
  int point_subsample = 2;        // ... every n-th pixel per axis of each keyframe
  bool save_maps = false;         // maps/<frame>_depth.npy and _conf.npy (H x W float32) per frame
  // Known intrinsics (io/camera_intrinsics.h YAML) recorded in cameras.json and used by every
  // export instead of the estimate; its width and height must be the frames'.
  std::filesystem::path calib;
  // Exports written into out/<format>/ at the end (export/run_export.h). The frames come from the
  // input folder; a video or synth: input has its frames saved to out/frames/ for them.
  std::vector<ExportFormat> exports;
  // Also write out/report.html (report/run_report.h), scored against out/groundtruth.tum when the
  // input wrote one (synth:).
  bool report = false;
  // The live view (report/live_view.h) on 127.0.0.1:serve_port (0: any free port; -1: off): poses
  // and keyframe points pushed as views arrive, corrected poses after loop closures. After the
  // run it keeps serving for serve_linger_s seconds (< 0: until the process is stopped).
  int serve_port = -1;
  double serve_linger_s = 0.0;
  // Every this many input frames (0: never) the complete state of the run (the backbone's memory,
  // the reference buffer and archive, keyframe points, the loop index, the pose graph, the outputs
  // so far) goes atomically into out/checkpoint.bin, and also when the run is interrupted
  // (SIGINT / SIGTERM) or a live input ends. A run that reads its whole input removes it at the end.
  int checkpoint_every = 0;
  // Continue the interrupted (or killed) run in `out` from out/checkpoint.bin: the same options
  // (checked: the first that differs is named), the frames after the checkpoint's; it ends with
  // the outputs an uninterrupted run writes, bit for bit on CPU with the same thread count and
  // synchronous global solves (pipeline.pgo.background false), else within float tolerance.
  // Throws scal3r::Error when there is no checkpoint or it belongs to other options.
  bool resume = false;
  // Called after the backbone for every input frame (not for overlap views, nor for a frame whose
  // outputs were not finite: ViewResult::non_finite), before the next one.
  std::function<void(const FramePointMap&)> on_frame_points;
  // Instrumentation: replaces the loaded backbone by what this returns (e.g. a wrapper that
  // measures Step, or one that injects a fault in a test).
  std::function<std::shared_ptr<nn::Backbone>(std::shared_ptr<nn::Backbone>)> wrap_backbone;

  bool Check() const;
};

struct ReconstructionSummary {
  int64_t frames = 0;  // input frames
  int64_t views = 0;   // including overlap views
  int64_t keyframes = 0;
  int64_t loops = 0;
  int64_t points = 0;
  double seconds = 0.0;
  // The run stopped early on SIGINT / SIGTERM (util/interrupt.h): the outputs cover the frames
  // done.
  bool interrupted = false;
  // Views dropped because a backbone output held NaN or Inf (run.json "dropped_views" lists them).
  int64_t dropped_views = 0;
  // Live input: captured frames the queue dropped (FrameSourceOptions::drop_frames); run.json
  // "captured_frames" and "dropped_frames".
  int64_t input_dropped_frames = 0;
  // The pose graph at the end (OnlinePipelineOptions::pgo_full_views): views and factors kept.
  int64_t graph_views = 0, graph_factors = 0;
  int finalize_rejected_factors = 0;  // left out by the final solve's outlier rejection (--reject-above)
  // Checkpoints written by this process (their time, the last one's size), and how often the run
  // was resumed (0: never).
  int64_t checkpoints = 0, resumes = 0;
  double checkpoint_seconds = 0.0;
  int64_t checkpoint_bytes = 0;
};

// The reference's per-benchmark settings for the backbone ("cut3r" or "stream3r").
// CUT3R (scal3r-cut3r.md section 6.1): "default" (kf_window 4, nkf 0, 5 init frames; keyframe
// gating on above 60 views), "tum", "scannet" (as default), "sintel" (K = 8, nkf 8), "vkitti"
// (K = 12, nkf 12, no gate, reset every 10), "kitti" (K = 12, nkf 8, no gate, reset every 10,
// 2 init frames, loop gap 200).
// STream3R (stream3r.md section 5.1): "tum", "scannet" (causal, K = kf_window = 12, nkf 0,
// keyframe-only cache, 1 init frame, sigmas 0.1/0.3, global pose init, global prior 0.01),
// "sintel" (window 20, K 20, nkf 24, 2 init, sigmas 0.1/0.3), "vkitti" (window 8, K 8, nkf 0,
// 2 init, sigmas 0.1/0.3, reset every 20), "kitti" (window 12, K 12, nkf 8, 2 init, reset every
// 10, loop gap 200, sigmas 0.5/0.5), "default" (the session's defaults: causal, kf_window 5,
// K = the checkpoint's max_ref_frames (4), 1 init frame). Throws for other names.
void ApplyReconstructionPreset(const std::string& name, const std::string& backbone, ReconstructionOptions* options);

// "cut3r" or "stream3r": options.backbone, or (auto) what the checkpoint holds. Throws for a
// missing or unreadable file.
std::string ResolveBackbone(const ReconstructionOptions& options);

// The frames of options.input (folder, video or synth: spec; see ReconstructionOptions::input).
std::unique_ptr<FrameSource> OpenReconstructionInput(const ReconstructionOptions& options);

// Stops after the current frame when util/interrupt.h's InterruptRequested() turns true (the
// CLI installs the handler), writing every output for the frames done; so does the live view's
// linger. Throws scal3r::Error for bad input (missing weights or input, empty folder, unreadable or
// differently sized frames), leaving what was written valid. With serve_port >= 0 the live view's
// address is logged ("live view: http://127.0.0.1:PORT/") once it listens.
ReconstructionSummary RunReconstruction(const ReconstructionOptions& options,
                                        const std::function<void(int64_t done, int64_t total)>& progress = nullptr);

}  // namespace scal3r
