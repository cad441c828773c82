// Timestamps: the file stems when every one is a number (TUM-style names), else frame indices.
// `scal3r run`: frames from a folder or video -> the reference's preprocessing -> the online
// pipeline -> trajectory, keyframes, point cloud and a run report in an output folder. Files are
// written as the run goes (trajectory.tum and keyframes.txt grow per view), so a crash leaves
// valid partial results; at the end they are replaced atomically by the final versions.
#pragma once

#include <filesystem>
#include <functional>
#include <string>

#include "scal3r/io/frame_source.h"
#include "scal3r/pipeline/online_pipeline.h"

namespace scal3r {

struct ReconstructionOptions {
  std::filesystem::path input;    // image folder or video file
  std::filesystem::path weights;  // Scal3R-CUT3R / CUT3R checkpoint (.pth or .safetensors)
  std::filesystem::path loop_weights;   // dino_salad.ckpt (enables loop closure)
  std::filesystem::path loop_backbone;  // dinov2_vitb14_pretrain.pth, when dino_salad lacks it
  std::filesystem::path out = "scal3r_out";
  FrameSourceOptions frames;
  int size = 512;            // 512 or 224 (the reference's preprocessing)
  int reset_interval = 0;    // reset the state every N frames (0: never); adds overlap views
  bool relative_pose = true;  // false: CUT3R's own absolute poses (the global-anchor baseline)
  OnlinePipelineOptions pipeline;
  std::string device = "cpu";
  bool kitti_trajectory = false;  // also write trajectory.kitti
  double point_confidence = 1.2;  // fused cloud: self points with confidence above this
  int point_subsample = 2;        // ... every n-th pixel per axis of each keyframe
  bool save_maps = false;         // maps/<frame>_depth.npy and _conf.npy (H x W float32) per frame

  bool Check() const;
};

struct ReconstructionSummary {
  int64_t frames = 0;  // input frames
  int64_t views = 0;   // including overlap views
  int64_t keyframes = 0;
  int64_t loops = 0;
  int64_t points = 0;
  double seconds = 0.0;
};

// The reference's per-benchmark settings (scal3r-cut3r.md section 6.1): "default" (kf_window 4,
// nkf 0, 5 init frames; keyframe gating on above 60 views), "tum", "scannet" (as default),
// "sintel" (K = 8, nkf 8), "vkitti" (K = 12, nkf 12, no gate, reset every 10), "kitti"
// (K = 12, nkf 8, no gate, reset every 10, 2 init frames, loop gap 200). Throws for other names.
void ApplyReconstructionPreset(const std::string& name, ReconstructionOptions* options);

// Throws scal3r::Error for bad input (missing weights or input, empty folder, unreadable or
// differently sized frames), leaving what was written valid.
ReconstructionSummary RunReconstruction(const ReconstructionOptions& options,
                                        const std::function<void(int64_t done, int64_t total)>& progress = nullptr);

}  // namespace scal3r
