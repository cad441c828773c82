// scal3r bench forward (see bench_forward.cc).
#pragma once

#include <string>

namespace scal3r {

struct BenchForwardOptions {
  std::string backbone = "cut3r";  // or "stream3r"
  // Comma-separated; empty: cut3r "tiny,224-linear,512-dpt", stream3r "tiny,518".
  std::string configs;
  // Timed frames after `warmup` untimed ones; 0: per-config default (tiny 20, 224-linear 2, 512-dpt 2;
  // stream3r tiny 20, 518 2). Each frame queries up to 4 references (the most recent first) and writes
  // its state back, as a run does.
  int frames = 0;
  int warmup = 1;
  int64_t height = 0;  // 0: per-config default
  int64_t width = 0;
  // Comma-separated thread counts, each a full pass (libtorch's pool and OpenBLAS's threads).
  std::string threads = "1";
  // "untuned": the same benchmark in a child process with SCAL3R_TUNING=off (util/process_tuning.h),
  // reported side by side with this one.
  std::string baseline;
  std::string device = "cpu";
  // Comma-separated fp32, bf16, fp16 (CUDA): each configuration runs in each, float32 first, and
  // the others' first point map is compared with float32's (CUT3R).
  std::string precisions = "fp32";
  std::string json;
};

int BenchForward(const BenchForwardOptions& options);

// The CUT3R benchmark configurations ("tiny", "224-linear", "512-dpt"): model config and frame
// size. Throws scal3r::Error for other names.
void Cut3rBenchModel(const std::string& name, std::string* model_string, int64_t* height, int64_t* width,
                     bool* tiny_dpt);

struct BenchTrainOptions {
  std::string configs = "tiny,224-linear,512-dpt";
  int steps = 0;       // 0: per-config default (tiny 6, 224-linear 3, 512-dpt 2)
  int batch = 0;       // 0: per-config default (tiny 8, 224-linear 2, 512-dpt 1)
  int views = 4;
  int threads = 1;
  std::string device = "cpu";
  std::string json;
  // > 1: the same steps by groups of 1 and of world_size processes (threads each, data-parallel
  // over c10d on 127.0.0.1, batch per process), reported side by side with the all-reduce time.
  int world_size = 1;
  bool dist_worker = false;  // internal: this process is one rank of such a group (torchrun's env)
};

// Samples/s and peak RSS of training steps (forward, loss, backward, AdamW) with random weights,
// next to the inference forward of the same batch (the baseline) measured in the same run.
int BenchTrain(const BenchTrainOptions& options);

}  // namespace scal3r
