#include "scal3r/pipeline/reconstruction.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <array>
#include <chrono>
#include <fstream>
#include <set>
#include <thread>

#include <nlohmann/json.hpp>

#include "scal3r/geometry/geometry_archive.h"
#include "scal3r/io/camera_intrinsics.h"
#include "scal3r/io/model_metadata.h"
#include "scal3r/io/npy.h"
#include "scal3r/io/ply_writer.h"
#include "scal3r/io/run_cameras.h"
#include "scal3r/io/trajectory_io.h"
#include "scal3r/nn/cut3r_loader.h"
#include "scal3r/nn/stream3r_loader.h"
#include "scal3r/render/synth.h"
#include "scal3r/report/live_view.h"
#include "scal3r/report/run_report.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/interrupt.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/process_stats.h"
#include "scal3r/util/string_util.h"

namespace scal3r {
namespace {

struct KeyframePoints {
  frame_t view = 0;
  int32_t row = -1;                     // its row of trajectory.tum / cameras.json
  std::vector<Eigen::Vector3f> points;  // camera frame
  std::vector<std::array<uint8_t, 3>> colors;
  std::vector<Eigen::Vector2f> pixels;  // where each was seen, in the original frame (OpenCV pixels)
};

// A spool file in the run folder: written as the run goes, read back once at the end, removed
// with its owner unless kept (a checkpoint of an unfinished run refers to it). Inactive (the data
// is held in memory instead) it touches no file.
class SpoolFile {
 public:
  // resume: an earlier process's spool, which Resume() reopens; kept whatever happens.
  SpoolFile(std::filesystem::path path, std::ios::openmode mode, bool active, bool resume)
      : path_(std::move(path)), mode_(mode), active_(active), keep_(resume) {
    if (resume) return;
    std::filesystem::remove(path_);
    if (!active_) return;
    out_.open(path_, mode_ | std::ios::trunc);
    SCAL3R_THROW_CHECK(out_.good()) << path_.string() << ": cannot write";
  }
  ~SpoolFile() {
    out_.close();
    std::error_code ignored;
    if (!keep_) std::filesystem::remove(path_, ignored);
  }
  bool active() const { return active_; }
  const std::filesystem::path& path() const { return path_; }
  std::ofstream& out() { return out_; }
  void CheckWritten() { SCAL3R_THROW_CHECK(out_.good()) << path_.string() << ": cannot write (disk full?)"; }
  void Keep(bool keep) { keep_ = keep; }
  void Remove() {
    out_.close();
    keep_ = false;
    std::error_code ignored;
    std::filesystem::remove(path_, ignored);
  }
  // Flushed; its length, for a checkpoint.
  uint64_t Flush() {
    SCAL3R_THROW_CHECK(active_) << path_.string() << ": a run checkpoint needs the data spooled, not held";
    out_.flush();
    CheckWritten();
    return static_cast<uint64_t>(out_.tellp());
  }
  // An interrupted run's spool, cut back to the `bytes` its checkpoint counted (what a later, lost
  // part of the run wrote goes) and opened for appending. Throws when it is missing or shorter
  // (the run folder is not the checkpoint's).
  void Resume(uint64_t bytes) {
    std::error_code error;
    const uintmax_t size = std::filesystem::file_size(path_, error);
    SCAL3R_THROW_CHECK(!error && size >= bytes)
        << path_.string() << ": " << (error ? "missing" : std::to_string(size) + " bytes")
        << ", the checkpoint counts " << bytes << " (the run folder was changed after the checkpoint?)";
    std::filesystem::resize_file(path_, bytes, error);
    SCAL3R_THROW_CHECK(!error) << path_.string() << ": cannot cut back to " << bytes << " bytes: " << error.message();
    out_.open(path_, mode_ | std::ios::app | std::ios::ate);  // ate: tellp() counts from the end
    SCAL3R_THROW_CHECK(out_.good()) << path_.string() << ": cannot write";
  }
  // Closes the writer (after the last write) for reading the file back.
  void CloseForReading() { out_.close(); }

 private:
  std::filesystem::path path_;
  std::ios::openmode mode_;
  bool active_;
  bool keep_;
  std::ofstream out_;
};

// The keyframes' points for points.ply, in the order they came: spooled to a file in the run
// folder and read back once at the end, so that memory stays flat over a long run; or held
// (keep_all_state: the earlier behaviour, for comparison).
class KeyframeCloudStore {
 public:
  KeyframeCloudStore(std::filesystem::path spool, bool in_memory, bool resume)
      : spool_(std::move(spool), std::ios::binary, !in_memory, resume) {}
  void Keep(bool keep) { spool_.Keep(keep); }
  void RemoveSpool() {
    in_.close();
    spool_.Remove();
  }
  // The counts and the spool's length into a run checkpoint (spooling only); Load resumes there.
  void Save(BinaryWriter& w) {
    const uint64_t bytes = spool_.Flush();
    w.Put<int64_t>(points_);
    w.Put<uint8_t>(sources_);
    w.Put<uint64_t>(bytes);
  }
  void Load(BinaryReader& r) {
    points_ = r.Get<int64_t>();
    sources_ = r.Get<uint8_t>() != 0;
    resume_bytes_ = r.Get<uint64_t>();
  }
  // After Load, once the resume is checked: the spool cut back to the checkpoint, for appending.
  void Resume() { spool_.Resume(resume_bytes_); }

  // The keyframe as stored, valid until the next Add.
  const KeyframePoints& Add(KeyframePoints kp) {
    points_ += static_cast<int64_t>(kp.points.size());
    if (kp.row >= 0 && !kp.points.empty()) sources_ = true;
    if (!spool_.active()) {
      held_.push_back(std::move(kp));
      return held_.back();
    }
    const int64_t header[3] = {kp.view, kp.row, static_cast<int64_t>(kp.points.size())};
    spool_.out().write(reinterpret_cast<const char*>(header), sizeof(header));
    Write(kp.points);
    Write(kp.colors);
    Write(kp.pixels);
    spool_.CheckWritten();
    last_ = std::move(kp);
    return last_;
  }
  int64_t points() const { return points_; }
  bool sources() const { return sources_; }  // a point knows its frame (ply_writer.h)

  // Every keyframe in order, one at a time: Rewind() after the last Add, then Next() until false.
  void Rewind() {
    next_ = 0;
    if (!spool_.active()) return;
    spool_.CloseForReading();
    in_.open(spool_.path(), std::ios::binary);
    SCAL3R_THROW_CHECK(in_.good()) << spool_.path().string() << ": cannot read the spooled points back";
  }
  bool Next(KeyframePoints* kp) {
    if (!spool_.active()) {
      if (next_ >= held_.size()) return false;
      *kp = held_[next_++];
      return true;
    }
    int64_t header[3];
    if (!in_.read(reinterpret_cast<char*>(header), sizeof(header))) return false;
    kp->view = header[0];
    kp->row = static_cast<int32_t>(header[1]);
    Read(in_, header[2], &kp->points);
    Read(in_, header[2], &kp->colors);
    Read(in_, header[2], &kp->pixels);
    SCAL3R_THROW_CHECK(in_.good()) << spool_.path().string() << ": truncated";
    return true;
  }

 private:
  template <typename T>
  void Write(const std::vector<T>& v) {
    spool_.out().write(reinterpret_cast<const char*>(v.data()), static_cast<std::streamsize>(v.size() * sizeof(T)));
  }
  template <typename T>
  static void Read(std::istream& in, int64_t n, std::vector<T>* v) {
    v->resize(static_cast<size_t>(n));
    in.read(reinterpret_cast<char*>(v->data()), static_cast<std::streamsize>(v->size() * sizeof(T)));
  }

  SpoolFile spool_;
  uint64_t resume_bytes_ = 0;
  std::ifstream in_;
  std::vector<KeyframePoints> held_;
  size_t next_ = 0;
  KeyframePoints last_;
  int64_t points_ = 0;
  bool sources_ = false;
};

// run.json's per-frame records: one JSON line each in a spool file, read back at the end; or held
// (keep_all_state).
class FrameRecordStore {
 public:
  FrameRecordStore(std::filesystem::path spool, bool in_memory, bool resume)
      : spool_(std::move(spool), std::ios::openmode(), !in_memory, resume) {}
  void Keep(bool keep) { spool_.Keep(keep); }
  void RemoveSpool() { spool_.Remove(); }
  // As KeyframeCloudStore's.
  void Save(BinaryWriter& w) {
    const uint64_t bytes = spool_.Flush();
    w.Put<int64_t>(count_);
    w.Put<uint64_t>(bytes);
  }
  void Load(BinaryReader& r) {
    count_ = r.Get<int64_t>();
    resume_bytes_ = r.Get<uint64_t>();
  }
  void Resume() { spool_.Resume(resume_bytes_); }
  void Add(nlohmann::ordered_json record) {
    if (!spool_.active()) {
      held_.push_back(std::move(record));
    } else {
      spool_.out() << record.dump() << "\n";
      spool_.CheckWritten();
    }
    ++count_;
  }
  // All records as a JSON array, one record per line (call once, at the end): streamed from the
  // spool, never held whole.
  void WriteArray(std::ostream& os) {
    os << "[";
    bool first = true;
    const auto line = [&](const std::string& record) {
      os << (first ? "\n    " : ",\n    ") << record;
      first = false;
    };
    int64_t written = 0;
    if (!spool_.active()) {
      for (const nlohmann::ordered_json& r : held_) {
        line(r.dump());
        ++written;
      }
    } else {
      spool_.CloseForReading();
      std::ifstream in(spool_.path());
      SCAL3R_THROW_CHECK(in.good()) << spool_.path().string() << ": cannot read the spooled records back";
      for (std::string record; std::getline(in, record); ++written) line(record);
    }
    SCAL3R_THROW_CHECK(written == count_) << spool_.path().string() << ": " << written << " of " << count_
                                          << " per-frame records read back";
    os << (first ? "]" : "\n  ]");
  }

 private:
  SpoolFile spool_;
  uint64_t resume_bytes_ = 0;
  std::vector<nlohmann::ordered_json> held_;
  int64_t count_ = 0;
};

}  // namespace

std::string ResolveBackbone(const ReconstructionOptions& o) {
  if (o.backbone == "cut3r" || o.backbone == "stream3r") return o.backbone;
  SCAL3R_THROW_CHECK(o.backbone == "auto") << "unknown backbone '" << o.backbone << "' (auto, cut3r, stream3r)";
  SCAL3R_THROW_CHECK(std::filesystem::is_regular_file(o.weights)) << o.weights.string() << ": weights not found";
  return nn::IsStream3rStateDict(nn::StateDictOf(LoadCheckpoint(o.weights))) ? "stream3r" : "cut3r";
}

namespace {

void ApplyStream3rPreset(const std::string& name, ReconstructionOptions* o) {
  auto& b = o->pipeline.buffer;
  auto& p = o->pipeline;
  // Common to every STream3R setting: its factor variant.
  p.loop_robust = false;
  p.loop_gate = false;
  p.loop_contrast_quirk = true;
  p.global_pose_init = false;
  p.global_prior_sigma = 0.0;
  p.gate = OnlinePipelineOptions::Gate::kOff;
  p.noise.sigma_rot_base = 0.1;
  p.noise.sigma_trans_base = 0.3;
  o->reset_interval = 0;
  o->cache_window = 0;
  if (name == "default") {
    b.kf_window = 5;
    b.max_ref_frames = 4;
    b.nkf_buffer_size = 0;
    p.keyframes.num_init_frames = 1;
    p.noise.sigma_rot_base = 0.5;
    p.noise.sigma_trans_base = 0.5;
  } else if (name == "tum" || name == "scannet") {
    b.kf_window = b.max_ref_frames = 12;
    b.nkf_buffer_size = 0;
    p.keyframes.num_init_frames = 1;
    p.gate = OnlinePipelineOptions::Gate::kOn;  // kf_only_cache
    p.global_pose_init = true;
    p.global_prior_sigma = 0.01;
  } else if (name == "sintel") {
    b.kf_window = b.max_ref_frames = 20;
    b.nkf_buffer_size = 24;
    p.keyframes.num_init_frames = 2;
    o->cache_window = 20;
  } else if (name == "vkitti") {
    b.kf_window = b.max_ref_frames = 8;
    b.nkf_buffer_size = 0;
    p.keyframes.num_init_frames = 2;
    o->cache_window = 8;
    o->reset_interval = 20;
  } else if (name == "kitti") {
    b.kf_window = b.max_ref_frames = 12;
    b.nkf_buffer_size = 8;
    p.keyframes.num_init_frames = 2;
    o->cache_window = 12;
    o->reset_interval = 10;
    p.loop.temporal_gap = 200;
    p.loop.similarity_threshold = 0.85;
    p.noise.sigma_rot_base = 0.5;
    p.noise.sigma_trans_base = 0.5;
  } else {
    SCAL3R_THROW() << "unknown preset '" << name << "' (default, tum, scannet, sintel, vkitti, kitti)";
  }
}

}  // namespace

void ApplyReconstructionPreset(const std::string& name, const std::string& backbone, ReconstructionOptions* o) {
  if (backbone == "stream3r") {
    ApplyStream3rPreset(name, o);
    return;
  }
  SCAL3R_THROW_CHECK(backbone == "cut3r") << "unknown backbone '" << backbone << "' (cut3r, stream3r)";
  auto& b = o->pipeline.buffer;
  if (name == "default" || name == "tum" || name == "scannet") {
    b.kf_window = 4;
    b.max_ref_frames = 4;
    b.nkf_buffer_size = 0;
    o->pipeline.keyframes.num_init_frames = 5;
    o->pipeline.gate = OnlinePipelineOptions::Gate::kAuto;
    o->reset_interval = 0;
  } else if (name == "sintel") {
    b.kf_window = 8;
    b.max_ref_frames = 8;
    b.nkf_buffer_size = 8;
    o->pipeline.keyframes.num_init_frames = 5;
    o->pipeline.gate = OnlinePipelineOptions::Gate::kAuto;
    o->reset_interval = 0;
  } else if (name == "vkitti" || name == "kitti") {
    b.kf_window = 12;
    b.max_ref_frames = 12;
    b.nkf_buffer_size = name == "kitti" ? 8 : 12;
    o->pipeline.keyframes.num_init_frames = name == "kitti" ? 2 : 5;
    o->pipeline.gate = OnlinePipelineOptions::Gate::kOff;
    o->reset_interval = 10;
    if (name == "kitti") {
      o->pipeline.loop.temporal_gap = 200;
      o->pipeline.loop.similarity_threshold = 0.85;
    }
  } else {
    SCAL3R_THROW() << "unknown preset '" << name << "' (default, tum, scannet, sintel, vkitti, kitti)";
  }
}

bool ReconstructionOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(reset_interval, 0);
  SCAL3R_CHECK_OPTION_GE(point_subsample, 1);
  SCAL3R_CHECK_OPTION_GE(size, 0);
  SCAL3R_CHECK_OPTION_GE(cache_window, 0);
  SCAL3R_CHECK_OPTION_GE(serve_port, -1);
  SCAL3R_CHECK_OPTION_LE(serve_port, 65535);
  SCAL3R_CHECK_OPTION_GE(checkpoint_every, 0);
  return frames.Check() && pipeline.Check() && state_update.Check();
}

std::unique_ptr<FrameSource> OpenReconstructionInput(const ReconstructionOptions& o) {
  if (!o.input_files.empty()) return FrameSource::FromFiles(o.input_files, o.frames);
  const std::string input = o.input.string();
  if (!render::IsSynthSpec(input)) return FrameSource::Open(o.input, o.frames);
  std::shared_ptr<render::SynthSequence> sequence;
  auto source = render::OpenSynthFrameSource(input, o.frames, &sequence);
  sequence->gl_description();  // the renderer first: without EGL/GL nothing is written
  render::WriteSynthGroundTruth(*sequence, o.out);
  WriteFileAtomically(o.out / "groundtruth.tum", FormatTumTrajectory(sequence->GroundTruth()));
  return source;
}

namespace {

// The backbone of a run, built from the checkpoint alone.
struct RunBackbone {
  std::string name;  // cut3r or stream3r
  std::shared_ptr<nn::Backbone> backbone;
  std::string model_string;
  int size = 0;  // preprocessing size (long side)
  // A model trained at one network size (metadata "scal3r_input" = "WxH", as `scal3r train` writes):
  // every frame is resized and centre-cropped to it unless --size is given.
  int input_width = 0, input_height = 0;
};

// The backbone's name (from the checkpoint's keys) and its checked input size (a trained file's,
// from its `metadata`); cheap, so that bad options fail before the model is loaded.
RunBackbone ResolveRunBackbone(const ReconstructionOptions& o, const ModelMetadata& metadata) {
  RunBackbone b;
  b.name = ResolveBackbone(o);
  b.size = o.size > 0 ? o.size : (b.name == "stream3r" ? 518 : 512);
  if (b.name == "stream3r") {
    SCAL3R_THROW_CHECK(!o.state_update.ttt3r())
        << o.weights.string() << ": the TTT3R state update applies to the CUT3R backbone only (this is a "
        << "STream3R checkpoint, whose KV cache has no recurrent state)";
    SCAL3R_THROW_CHECK(b.size % 14 == 0) << "--size must be a multiple of 14 for STream3R (got " << b.size << ")";
  } else {
    SCAL3R_THROW_CHECK(b.size == 512 || b.size == 224) << "--size must be 512 or 224 for CUT3R (got " << b.size << ")";
    if (o.size == 0) {
      b.input_width = metadata.input_width;
      b.input_height = metadata.input_height;
    }
  }
  return b;
}

void LoadRunBackbone(const ReconstructionOptions& o, const torch::Device& device, RunBackbone* b) {
  if (b->name == "stream3r") {
    nn::Stream3rLoadOptions load;
    load.device = device;
    load.config_json = o.model_config;
    nn::LoadedStream3r model = nn::LoadStream3r(o.weights, load);
    nn::Stream3rStreamOptions stream;
    stream.window = o.cache_window;
    b->backbone = std::make_shared<nn::Stream3rBackbone>(model.model, stream);
    b->model_string = "STream3R(embed_dim=" + std::to_string(model.config.embed_dim) +
                      ", depth=" + std::to_string(model.config.depth) +
                      ", use_rel_pose_prompt=" + (model.config.rel_pose ? "True" : "False") + ")";
  } else {
    nn::Cut3rLoadOptions load;
    load.device = device;
    nn::LoadedCut3r model = nn::LoadCut3r(o.weights, load);
    nn::Cut3rStreamOptions stream;
    stream.state_update = o.state_update;
    b->backbone = std::make_shared<nn::Cut3rBackbone>(model.model, stream);
    b->model_string = model.model_string;
  }
}

// Source frames -> the backbone's input: its preprocessing, one size for every frame, the
// timestamp (TUM-style numeric file names carry it, else the frame index).
class FramePreprocessor {
 public:
  FramePreprocessor(bool stream3r, int size, bool crop, const torch::Device& device, int fixed_width = 0,
                    int fixed_height = 0)
      : stream3r_(stream3r), size_(size), crop_(crop), device_(device), fixed_width_(fixed_width),
        fixed_height_(fixed_height) {}

  struct Input {
    PreprocessedImage pre;
    torch::Tensor image;  // [1, 3, H, W] normalised
    double stamp = 0;
  };
  Input Prepare(const SourceFrame& frame) {
    Input in;
    if (fixed_width_ > 0) {
      in.pre = PreprocessToSize(frame.image, fixed_width_, fixed_height_);
    } else {
      in.pre = stream3r_ ? PreprocessLikeStream3r(frame.image, size_, crop_) : PreprocessLikeCut3r(frame.image, size_);
    }
    if (width_ < 0) {
      width_ = in.pre.image.width;
      height_ = in.pre.image.height;
      first_name_ = frame.name;
    }
    SCAL3R_THROW_CHECK(in.pre.image.width == width_ && in.pre.image.height == height_)
        << frame.name << ": preprocessed to " << in.pre.image.width << "x" << in.pre.image.height << ", but "
        << first_name_ << " gave " << width_ << "x" << height_ << " (frames must share one size)";
    const std::vector<float> planes = NormalizeToPlanes(in.pre.image);
    in.image = torch::from_blob(const_cast<float*>(planes.data()), {1, 3, height_, width_}).clone().to(device_);
    in.stamp = static_cast<double>(frame.index);
    if (frame.timestamp_s) {  // a live input's capture time
      in.stamp = *frame.timestamp_s;
      return in;
    }
    const std::string stem = std::filesystem::path(frame.name).stem().string();
    char* end = nullptr;
    const double parsed = std::strtod(stem.c_str(), &end);
    if (!stem.empty() && end != nullptr && *end == '\0' && std::isfinite(parsed)) {
      in.stamp = parsed;
    } else {
      stamps_from_names_ = false;
    }
    return in;
  }
  bool stamps_from_names() const { return stamps_from_names_; }
  int width() const { return width_; }
  int height() const { return height_; }

  // What the frames so far fixed (the size, numeric names) into a run checkpoint, and back.
  void Save(BinaryWriter& w) const {
    w.Tag("preprocessor");
    w.Put<int32_t>(width_);
    w.Put<int32_t>(height_);
    w.PutString(first_name_);
    w.Put<uint8_t>(stamps_from_names_);
  }
  void Load(BinaryReader& r) {
    r.Expect("preprocessor");
    width_ = r.Get<int32_t>();
    height_ = r.Get<int32_t>();
    first_name_ = r.GetString();
    stamps_from_names_ = r.Get<uint8_t>() != 0;
  }

 private:
  bool stream3r_;
  int size_;
  bool crop_;
  torch::Device device_;
  int fixed_width_, fixed_height_;
  int width_ = -1, height_ = -1;
  std::string first_name_;
  bool stamps_from_names_ = true;
};

// The run folder: trajectory.tum (from its first row) and keyframes.txt grow per view (a crash or
// kill -9 leaves valid partial results), keyframe point clouds and per-frame maps are collected or written, and Finish()
// replaces everything atomically by the final versions and writes run.json.
class RunOutputWriter {
 public:
  // With checkpoints (o.checkpoint_every > 0 or o.resume) the keyframe points and per-frame records
  // are spooled whatever keep_all_state says. o.resume: the folder is an interrupted run's, which
  // Load restores; nothing in it is touched before.
  RunOutputWriter(const ReconstructionOptions& o, const std::string& intrinsics_source)
      : o_(CreateOutputFolder(o)),
        clouds_(o.out / ".points.spool", HoldInMemory(o), o.resume),
        records_(o.out / ".frames.spool", HoldInMemory(o), o.resume) {
    cameras_.source = intrinsics_source;
    if (!o.calib.empty()) {
      cameras_.calibration = ReadCameraCalibration(o.calib);
      cameras_.source = "calibration";
    }
    save_frames_ = !o.exports.empty() && (!o.input_files.empty() || !std::filesystem::is_directory(o.input));
    if (save_frames_) std::filesystem::create_directories(o.out / "frames");
    if (o.resume) return;
    // trajectory.tum appears with its first row (a TUM file without poses does not parse); an
    // earlier run's goes now, so that the folder never mixes two runs' trajectories.
    std::filesystem::remove(o.out / "trajectory.tum");
    partial_keyframes_.open(o.out / "keyframes.txt", std::ios::trunc);
    SCAL3R_THROW_CHECK(partial_keyframes_.good()) << o.out.string() << ": cannot write the outputs";
  }

  // Everything the final outputs need from the views so far into a run checkpoint (the spools
  // by their length), and back (Load reads, Resume then changes the folder).
  void Save(BinaryWriter& w) {
    w.Tag("run_outputs");
    w.Put<uint64_t>(cameras_.frames.size());
    for (const RunFrameCamera& c : cameras_.frames) {
      w.Put(c.index);
      w.PutString(c.name);
      w.Put(c.timestamp);
      w.Put<uint8_t>(c.keyframe);
      w.Put<int32_t>(c.width);
      w.Put<int32_t>(c.height);
      for (const PinholeIntrinsics* k : {&c.network, &c.original}) {
        const double values[4] = {k->fx, k->fy, k->cx, k->cy};
        w.PutArray(values, 4);
      }
    }
    w.Put<int64_t>(degenerate_focals_);
    w.PutBoolVector(is_overlap_);
    w.PutVector(frame_of_view_);
    w.PutVector(stamp_of_view_);
    w.PutString(dropped_.dump());
    clouds_.Save(w);
    records_.Save(w);
  }
  void Load(BinaryReader& r, const std::vector<Rigid3d>& online_poses) {
    r.Expect("run_outputs");
    cameras_.frames.resize(r.GetCount(sizeof(int64_t)));
    for (RunFrameCamera& c : cameras_.frames) {
      c.index = r.Get<int64_t>();
      c.name = r.GetString();
      c.timestamp = r.Get<double>();
      c.keyframe = r.Get<uint8_t>() != 0;
      c.width = r.Get<int32_t>();
      c.height = r.Get<int32_t>();
      for (PinholeIntrinsics* k : {&c.network, &c.original}) {
        double values[4];
        r.GetArray(values, 4);
        *k = {values[0], values[1], values[2], values[3]};
      }
    }
    degenerate_focals_ = r.Get<int64_t>();
    is_overlap_ = r.GetBoolVector();
    frame_of_view_ = r.GetVector<int64_t>();
    stamp_of_view_ = r.GetVector<double>();
    const std::string dropped = r.GetString();
    try {
      dropped_ = nlohmann::ordered_json::parse(dropped);
    } catch (const std::exception& e) {
      SCAL3R_THROW() << r.name() << ": unreadable dropped-view records: " << e.what();
    }
    clouds_.Load(r);
    records_.Load(r);
    SCAL3R_THROW_CHECK(online_poses.size() == is_overlap_.size() && frame_of_view_.size() == is_overlap_.size() &&
                       stamp_of_view_.size() == is_overlap_.size())
        << r.name() << ": " << online_poses.size() << " views in the pipeline, " << is_overlap_.size()
        << " in the outputs";
  }
  // After Load, once the whole resume is checked (the first change to the folder): the spools cut
  // back to the checkpoint, trajectory.tum and keyframes.txt as they were then.
  void Resume(const std::vector<Rigid3d>& online_poses, const std::set<frame_t>& keyframes) {
    clouds_.Resume();
    records_.Resume();
    std::string rows, keyframe_lines;
    for (size_t v = 0; v < online_poses.size(); ++v) {
      if (!is_overlap_[v]) rows += FormatTumLine(stamp_of_view_[v], online_poses[v].ToMatrix());
    }
    for (const frame_t k : keyframes) keyframe_lines += std::to_string(k) + "\n";
    std::filesystem::remove(o_.out / "trajectory.tum");
    if (!rows.empty()) {
      WriteFileAtomically(o_.out / "trajectory.tum", rows);
      partial_trajectory_.open(o_.out / "trajectory.tum", std::ios::app);
    }
    WriteFileAtomically(o_.out / "keyframes.txt", keyframe_lines);
    partial_keyframes_.open(o_.out / "keyframes.txt", std::ios::app);
    SCAL3R_THROW_CHECK(partial_keyframes_.good()) << o_.out.string() << ": cannot write the outputs";
  }
  // Whether the spools stay after the process (a checkpoint of an unfinished run refers to them).
  void KeepSpools(bool keep) {
    clouds_.Keep(keep);
    records_.Keep(keep);
  }
  // The spools go now (after Finish; the run is done).
  void RemoveSpools() {
    clouds_.RemoveSpool();
    records_.RemoveSpool();
  }

  // Returns the view's points (camera frame) when it is a keyframe, else null.
  const KeyframePoints* AddView(const ViewResult& r, const SourceFrame& frame, const FramePreprocessor::Input& in,
                                bool overlap) {
    const KeyframePoints* added = nullptr;
    is_overlap_.push_back(overlap);
    frame_of_view_.push_back(frame.index);
    stamp_of_view_.push_back(in.stamp);
    const int width = in.pre.image.width, height = in.pre.image.height;
    if (r.keyframe.is_keyframe) {
      KeyframePoints kp;
      kp.view = r.view;
      // An overlap view repeats the frame of the row just written.
      kp.row = static_cast<int32_t>(cameras_.frames.size()) - (overlap ? 1 : 0);
      const torch::Tensor pts = r.frame.points_cam[0].to(torch::kFloat32).cpu().contiguous();
      const torch::Tensor conf = r.frame.conf_cam[0].to(torch::kFloat32).cpu().contiguous();
      const float* P = pts.data_ptr<float>();
      const float* C = conf.data_ptr<float>();
      for (int y = 0; y < height; y += o_.point_subsample) {
        for (int x = 0; x < width; x += o_.point_subsample) {
          const size_t i = static_cast<size_t>(y) * width + x;
          if (!(C[i] > o_.point_confidence)) continue;
          kp.points.emplace_back(P[3 * i], P[3 * i + 1], P[3 * i + 2]);
          kp.colors.push_back({in.pre.image.at(x, y, 0), in.pre.image.at(x, y, 1), in.pre.image.at(x, y, 2)});
          kp.pixels.push_back(
              NetworkToOriginalPixel(Eigen::Vector2d(x, y), in.pre, frame.image.width, frame.image.height).cast<float>());
        }
      }
      added = &clouds_.Add(std::move(kp));
      partial_keyframes_ << r.view << "\n" << std::flush;
    }
    if (!r.non_finite.empty()) {
      dropped_.push_back({{"view", r.view}, {"frame", frame.index}, {"name", frame.name}, {"output", r.non_finite}});
    }
    if (!overlap && o_.save_maps && r.non_finite.empty()) {
      // Depth (z of the self point map) and confidence, full resolution.
      std::filesystem::create_directories(o_.out / "maps");
      const torch::Tensor depth = r.frame.points_cam[0].select(-1, 2).to(torch::kFloat32).cpu().contiguous();
      const torch::Tensor conf = r.frame.conf_cam[0].to(torch::kFloat32).cpu().contiguous();
      const std::string stem = std::filesystem::path(frame.name).stem().string();
      const std::vector<int64_t> hw = {height, width};
      WriteNpy(o_.out / "maps" / (stem + "_depth.npy"), hw,
               std::vector<float>(depth.data_ptr<float>(), depth.data_ptr<float>() + depth.numel()));
      WriteNpy(o_.out / "maps" / (stem + "_conf.npy"), hw,
               std::vector<float>(conf.data_ptr<float>(), conf.data_ptr<float>() + conf.numel()));
    }
    if (!overlap) {
      AddCamera(r, frame, in);
      if (!partial_trajectory_.is_open()) {
        partial_trajectory_.open(o_.out / "trajectory.tum", std::ios::trunc);
        SCAL3R_THROW_CHECK(partial_trajectory_.good()) << (o_.out / "trajectory.tum").string() << ": cannot write";
      }
      partial_trajectory_ << FormatTumLine(in.stamp, r.world_from_cam.ToMatrix()) << std::flush;
    }
    nlohmann::ordered_json loops = nlohmann::ordered_json::array();
    for (const LoopCandidate& l : r.loops) loops.push_back({l.query_frame, l.past_frame});
    records_.Add({{"view", r.view}, {"frame", frame.index}, {"forward_s", r.forward_s},
                        {"keyframe_s", r.keyframe_s}, {"pgo_s", r.pgo_s}, {"loop_s", r.loop_s},
                  {"descriptor_s", r.descriptor_s},
                        {"keyframe", r.keyframe.is_keyframe}, {"loops", loops},
                        {"rss_mib", static_cast<double>(CurrentRssBytes()) / (1024.0 * 1024.0)}});
    return added;
  }

  // The frames folder exports read: the input folder, or out/frames/ where the frames were saved.
  std::filesystem::path frames_folder() const { return save_frames_ ? o_.out / "frames" : o_.input; }

  // `poses` has one pose per view; `frame_hw` the preprocessed size. The run's time (`total`) is
  // read once the point cloud is written.
  void Finish(const std::vector<Rigid3d>& poses, const std::set<frame_t>& keyframes, bool stamps_from_names,
              const nlohmann::ordered_json& options, const FrameSourceStats& input,
              std::array<int, 2> frame_hw, const Timer& total, double seconds_before,
              ReconstructionSummary* summary) {
    partial_trajectory_.close();
    partial_keyframes_.close();
    Trajectory trajectory;
    for (size_t v = 0; v < poses.size(); ++v) {
      if (is_overlap_[v]) continue;
      trajectory.timestamps_s.push_back(stamps_from_names ? stamp_of_view_[v] : static_cast<double>(frame_of_view_[v]));
      trajectory.world_from_cam.push_back(poses[v].ToMatrix());
      // cameras.json: one entry per trajectory line, with its timestamp and keyframe flag.
      RunFrameCamera& camera = cameras_.frames[trajectory.size() - 1];
      camera.timestamp = trajectory.timestamps_s.back();
      camera.keyframe = keyframes.count(static_cast<frame_t>(v)) > 0;
    }
    WriteTumTrajectory(o_.out / "trajectory.tum", trajectory);
    if (o_.kitti_trajectory) WriteKittiTrajectory(o_.out / "trajectory.kitti", trajectory);
    std::string keyframe_lines;
    for (const frame_t k : keyframes) keyframe_lines += std::to_string(k) + "\n";
    WriteFileAtomically(o_.out / "keyframes.txt", keyframe_lines);
    // points.ply streamed from the keyframes' points, placed with the final poses.
    clouds_.Rewind();
    KeyframePoints kp;
    size_t i = 0;
    bool have = false;
    WritePly(o_.out / "points.ply", clouds_.points(), clouds_.sources(), [&](ColoredPoint* p) {
      while (!have || i >= kp.points.size()) {
        if (!clouds_.Next(&kp)) return false;
        have = true;
        i = 0;
      }
      const Rigid3d& world_from_cam = poses[static_cast<size_t>(kp.view)];
      p->position = (world_from_cam * kp.points[i].cast<double>()).cast<float>();
      p->r = kp.colors[i][0];
      p->g = kp.colors[i][1];
      p->b = kp.colors[i][2];
      p->frame = kp.row;
      p->u = kp.pixels[i].x();
      p->v = kp.pixels[i].y();
      ++i;
      return true;
    });
    cameras_.network_width = frame_hw[1];
    cameras_.network_height = frame_hw[0];
    ComputeMedianIntrinsics(&cameras_);
    WriteRunCameras(o_.out / "cameras.json", cameras_);
    summary->points = clouds_.points();
    summary->keyframes = static_cast<int64_t>(keyframes.size());
    summary->seconds = seconds_before + total.ElapsedSeconds();
    nlohmann::ordered_json report;
    report["options"] = options;
    report["summary"] = {{"frames", summary->frames}, {"views", summary->views}, {"keyframes", summary->keyframes},
                         {"loops", summary->loops}, {"points", summary->points}, {"seconds", summary->seconds},
                         {"fps", static_cast<double>(summary->frames) / summary->seconds},
                         {"peak_rss_mib", static_cast<double>(PeakRssBytes()) / (1024.0 * 1024.0)},
                         {"interrupted", summary->interrupted},
                         {"dropped_views", summary->dropped_views},
                         {"live_input", input.live},
                         {"captured_frames", input.live ? input.captured : summary->frames},
                         {"dropped_frames", input.dropped},
                         {"pose_graph_views", summary->graph_views},
                         {"pose_graph_factors", summary->graph_factors},
                         {"finalize_rejected_factors", summary->finalize_rejected_factors},
                         {"checkpoints", summary->checkpoints},
                         {"checkpoint_seconds", summary->checkpoint_seconds},
                         {"checkpoint_mb", static_cast<double>(summary->checkpoint_bytes) / 1e6},
                         {"resumes", summary->resumes},
                         {"frame_hw", frame_hw}};
    // Views whose backbone outputs held NaN or Inf: kept out of the pose graph (OnlinePipeline).
    report["dropped_views"] = dropped_;
    // run.json with the per-frame records last, streamed (a long run's are large).
    std::string head = report.dump(2);
    head.erase(head.size() - 2);  // "\n}"
    WriteFileAtomically(o_.out / "run.json", [&](std::ostream& os) {
      os << head << ",\n  \"frames\": ";
      records_.WriteArray(os);
      os << "\n}\n";
    });
  }

 private:
  static const ReconstructionOptions& CreateOutputFolder(const ReconstructionOptions& o) {
    std::filesystem::create_directories(o.out);
    return o;
  }
  static bool HoldInMemory(const ReconstructionOptions& o) {
    return o.pipeline.keep_all_state && o.checkpoint_every == 0 && !o.resume;
  }

  // The frame's intrinsics: predicted (STream3R) or estimated from its self point map, at the
  // network input and mapped back to the original frame.
  void AddCamera(const ViewResult& r, const SourceFrame& frame, const FramePreprocessor::Input& in) {
    const int width = in.pre.image.width, height = in.pre.image.height;
    if (cameras_.calibration && cameras_.frames.empty()) {
      SCAL3R_THROW_CHECK(cameras_.calibration->width == frame.image.width &&
                         cameras_.calibration->height == frame.image.height)
          << o_.calib.string() << ": calibration for " << cameras_.calibration->width << "x"
          << cameras_.calibration->height << ", but " << frame.name << " is " << frame.image.width << "x"
          << frame.image.height;
    }
    RunFrameCamera c;
    c.index = frame.index;
    c.name = frame.name;
    // Saved frames need an image extension (a video's frames are named frame_<n>).
    if (save_frames_ && std::filesystem::path(c.name).extension().empty()) c.name += ".png";
    c.width = frame.image.width;
    c.height = frame.image.height;
    const bool finite_intrinsic = r.frame.intrinsic.defined() && torch::isfinite(r.frame.intrinsic).all().item<bool>();
    if (!r.non_finite.empty() || (r.frame.intrinsic.defined() && !finite_intrinsic)) {
      // A dropped view, or non-finite predicted intrinsics: the previous frame's intrinsics (or the
      // 60-degree default for a first one).
      if (!cameras_.frames.empty()) {
        c.network = cameras_.frames.back().network;
      } else {
        const std::vector<float> none(static_cast<size_t>(width) * height * 3, 0.0f);
        c.network = EstimateIntrinsicsFromPoints(none.data(), width, height);
      }
    } else if (r.frame.intrinsic.defined()) {
      const torch::Tensor K = r.frame.intrinsic[0].to(torch::kFloat64).cpu().contiguous();
      const double* k = K.data_ptr<double>();
      c.network = {k[0], k[4], k[2], k[5]};
    } else {
      const torch::Tensor pts = r.frame.points_cam[0].to(torch::kFloat32).cpu().contiguous();
      bool fallback = false;
      c.network = EstimateIntrinsicsFromPoints(pts.data_ptr<float>(), width, height, &fallback);
      if (fallback && degenerate_focals_++ == 0) {
        spdlog::warn("{}: the point map gives no focal estimate; using a 60-degree field of view (untrained model?)",
                     frame.name);
      }
    }
    c.original = NetworkToOriginalIntrinsics(c.network, in.pre, frame.image.width, frame.image.height);
    cameras_.frames.push_back(c);
    if (save_frames_) WriteImageRgb(o_.out / "frames" / c.name, frame.image);
  }

  const ReconstructionOptions& o_;
  RunCameras cameras_;
  int64_t degenerate_focals_ = 0;
  bool save_frames_ = false;
  std::ofstream partial_trajectory_, partial_keyframes_;
  std::vector<bool> is_overlap_;        // per view
  std::vector<int64_t> frame_of_view_;  // source index per view
  std::vector<double> stamp_of_view_;
  KeyframeCloudStore clouds_;
  FrameRecordStore records_;
  nlohmann::ordered_json dropped_ = nlohmann::ordered_json::array();
};

// `--serve`: the live view's events from the loop. Corrected poses go out after a loop closure
// and every `refresh` views (at least 10, a twentieth of the views so far: the event carries
// every pose, so its cost is kept linear over a run).
class LivePublisher {
 public:
  LivePublisher(const ReconstructionOptions& o, int64_t expected_frames) : linger_s_(o.serve_linger_s) {
    LiveViewOptions lo;
    lo.port = o.serve_port;
    lo.title = "scal3r run: " + o.input.string();
    lo.expected_frames = expected_frames;
    if (o.report) lo.report = o.out / "report.html";
    server_ = std::make_unique<LiveViewServer>(lo);
    spdlog::info("live view: {}", server_->url());
  }

  void AddView(const ViewResult& r, int64_t frame, int64_t frames_done, double seconds, const KeyframePoints* points,
               const OnlinePipeline& pipeline) {
    LiveViewUpdate u;
    u.view = r.view;
    u.frame = frame;
    u.position = r.world_from_cam.translation();
    u.keyframe = r.keyframe.is_keyframe;
    for (const LoopCandidate& l : r.loops) u.loops.emplace_back(l.query_frame, l.past_frame);
    u.frames_done = frames_done;
    u.fps = seconds > 0 ? static_cast<double>(frames_done) / seconds : 0.0;
    server_->PublishView(u);
    if (points != nullptr) {
      LiveKeyframe k;
      k.view = r.view;
      k.world_from_cam = r.world_from_cam.ToMatrix();
      k.points_cam = points->points;
      k.colors = points->colors;
      server_->PublishKeyframe(k);
    }
    const int64_t views = r.view + 1;
    if (!r.loops.empty() || views - last_refresh_ >= std::max<int64_t>(10, views / 20)) {
      Publish(pipeline.CurrentPoses(), pipeline.keyframes());
      last_refresh_ = views;
    }
  }

  // The final poses and the end; then serves on for the linger time.
  void Finish(const std::vector<Rigid3d>& poses, const std::set<frame_t>& keyframes,
              const ReconstructionSummary& summary, bool report_written) {
    Publish(poses, keyframes);
    const nlohmann::json s = {{"frames", summary.frames}, {"views", summary.views}, {"keyframes", summary.keyframes},
                              {"loops", summary.loops}, {"points", summary.points}, {"seconds", summary.seconds},
                              {"interrupted", summary.interrupted}};
    server_->PublishDone(s.dump(), report_written);
    if (linger_s_ != 0) {
      spdlog::info("live view: the run is done; serving {} at {} (Ctrl-C stops)",
                   linger_s_ < 0 ? std::string("until stopped") : FormatNumber("%.0f s more", linger_s_),
                   server_->url());
      const Timer lingering;
      while ((linger_s_ < 0 || lingering.ElapsedSeconds() < linger_s_) && !InterruptRequested()) {
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
      }
    }
    server_->Stop();
  }

 private:
  void Publish(const std::vector<Rigid3d>& poses, const std::set<frame_t>& keyframes) {
    std::vector<Eigen::Matrix4d> m;
    for (const Rigid3d& p : poses) m.push_back(p.ToMatrix());
    server_->PublishPoses(m, std::vector<int64_t>(keyframes.begin(), keyframes.end()));
  }

  std::unique_ptr<LiveViewServer> server_;
  double linger_s_ = 0.0;
  int64_t last_refresh_ = 0;
};

// The size of a file (0 for none): with its path, what tells a checkpoint's weights from others.
int64_t FileBytes(const std::filesystem::path& path) {
  std::error_code error;
  const uintmax_t bytes = path.empty() ? 0 : std::filesystem::file_size(path, error);
  return error ? 0 : static_cast<int64_t>(bytes);
}

nlohmann::ordered_json OptionsReport(const ReconstructionOptions& o, const RunBackbone& b, bool relative_pose,
                                     const OnlinePipelineOptions& pipeline) {
  const bool loop_closure = pipeline.enable_loop_closure;
  const char* gate = o.pipeline.gate == OnlinePipelineOptions::Gate::kOn    ? "on"
                     : o.pipeline.gate == OnlinePipelineOptions::Gate::kOff ? "off"
                                                                            : "auto";
  std::vector<std::string> exports;
  for (const ExportFormat f : o.exports) exports.push_back(ToString(f));
  return {{"input", o.input.string()}, {"weights", o.weights.string()},
          {"loop_weights", o.loop_weights.string()}, {"out", o.out.string()},
          {"backbone", b.name}, {"size", b.size},
          {"network_input", b.input_width > 0 ? std::to_string(b.input_width) + "x" + std::to_string(b.input_height)
                                              : std::string("backbone preprocessing")},
          {"crop", o.crop},
          {"cache_window", o.cache_window}, {"kf_gate", gate}, {"frame_interval", o.frames.frame_interval},
          {"max_frames", o.frames.max_frames}, {"drop_frames", o.frames.drop_frames},
          {"queue_size", o.frames.queue_size}, {"stream_timeout_s", o.frames.stream_timeout_s},
          {"reset_interval", o.reset_interval}, {"keep_all_state", o.pipeline.keep_all_state},
          {"pgo_full_views", o.pipeline.pgo_full_views}, {"checkpoint_every", o.checkpoint_every},
          {"point_subsample", o.point_subsample}, {"keyframe_subsample", pipeline.subsample},
          {"relpose_sigma_rot", pipeline.noise.sigma_rot_base}, {"relpose_sigma_trans", pipeline.noise.sigma_trans_base},
          {"pgo_window", pipeline.pgo.window_size}, {"pgo_loop_gap", pipeline.pgo.loop_gap},
          {"pgo_global_every", pipeline.pgo.global_every}, {"loop_robust", pipeline.loop_robust},
          {"loop_gate", pipeline.loop_gate}, {"global_pose_init", pipeline.global_pose_init},
          {"global_prior_sigma", pipeline.global_prior_sigma}, {"loop_contrast_quirk", pipeline.loop_contrast_quirk},
          {"place_index", pipeline.loop.index.description}, {"model_config", o.model_config.string()},
          {"weights_bytes", FileBytes(o.weights)}, {"loop_weights_bytes", FileBytes(o.loop_weights)},
          {"relative_pose", relative_pose}, {"pgo", o.pipeline.enable_pgo},
          {"loop_closure", loop_closure},
          {"loop_threshold", pipeline.loop.similarity_threshold}, {"loop_gap", pipeline.loop.temporal_gap},
          {"descriptor_size", pipeline.descriptor_size},
          {"background_global_solves", pipeline.pgo.background}, {"relpose_gap_power", pipeline.noise.gap_power},
          {"finalize_reject_above", pipeline.pgo.finalize.reject_above},
          {"kf_window", o.pipeline.buffer.kf_window},
          {"nkf_buffer_size", o.pipeline.buffer.nkf_buffer_size},
          {"max_ref_frames", o.pipeline.buffer.max_ref_frames},
          {"num_init_frames", o.pipeline.keyframes.num_init_frames},
          {"keyframe_overlap_thr", o.pipeline.keyframes.overlap_threshold},
          {"keyframe_min_confidence", o.pipeline.keyframes.min_confidence}, {"point_confidence", o.point_confidence},
          {"device", o.device}, {"precision", o.precision},
          {"state_update", nn::ToString(o.state_update.rule)}, {"ttt3r_mode", nn::ToString(o.state_update.mode)},
          {"ttt3r_bias", o.state_update.bias}, {"ttt3r_scale", o.state_update.scale}, {"save_maps", o.save_maps}, {"calib", o.calib.string()}, {"exports", exports},
          {"report", o.report}, {"serve_port", o.serve_port},
          {"model_string", b.model_string}};
}

// out/checkpoint.bin (ReconstructionOptions::checkpoint_every): one file, replaced atomically, so
// that a kill at any moment leaves the previous one whole.
constexpr char kCheckpointMagic[] = "scal3r run checkpoint 2";

std::filesystem::path CheckpointPath(const std::filesystem::path& out) { return out / "checkpoint.bin"; }

// The loop's own counters, saved with the parts.
struct RunProgress {
  ReconstructionSummary summary;  // frames, views, loops, dropped_views, resumes
  std::vector<Rigid3d> absolute;  // the backbone's own poses per view
  double seconds = 0.0;           // run time of the processes before this one
  FrameSourceStats input;         // live input: what the processes before this one captured and dropped
  int64_t next_index = 0;         // live input: the index the next frame gets
};

// The options that decide the results: everything run.json records except where the outputs go,
// the live view's port, the checkpoint interval and the report (written at the end).
nlohmann::ordered_json CheckpointOptions(nlohmann::ordered_json options) {
  for (const char* key : {"out", "serve_port", "checkpoint_every", "report"}) options.erase(key);
  return options;
}

// Returns the file's size.
size_t WriteRunCheckpoint(const std::filesystem::path& path, const nlohmann::ordered_json& options,
                          const RunProgress& progress, OnlinePipeline& pipeline, const FramePreprocessor& preprocessor,
                          RunOutputWriter& writer) {
  size_t bytes = 0;
  WriteFileAtomically(path, [&](std::ostream& os) {
    BinaryWriter w(&os);
    w.Tag(kCheckpointMagic);
    w.PutString(CheckpointOptions(options).dump());
    w.Put<int32_t>(at::get_num_threads());
    w.Tag("run");
    const ReconstructionSummary& s = progress.summary;
    for (const int64_t v : {s.frames, s.views, s.loops, s.dropped_views, s.resumes, progress.input.captured,
                            progress.input.dropped, progress.next_index}) {
      w.Put(v);
    }
    w.Put(progress.seconds);
    PutRigidVector(w, progress.absolute);
    pipeline.SaveState(w);
    preprocessor.Save(w);
    writer.Save(w);
    w.Tag("end");
    SCAL3R_THROW_CHECK(w.good()) << path.string() << ": cannot write (disk full?)";
    bytes = w.bytes_written();
  });
  return bytes;
}

// Reads out/checkpoint.bin back into the parts of a run made with the same options; changes no
// file (RunOutputWriter::Resume does, once the caller has checked the rest).
void ReadRunCheckpoint(const std::filesystem::path& path, const nlohmann::ordered_json& options,
                       const torch::Device& device, RunProgress* progress, OnlinePipeline* pipeline,
                       FramePreprocessor* preprocessor, RunOutputWriter* writer) {
  SCAL3R_THROW_CHECK(std::filesystem::is_regular_file(path))
      << path.string() << ": no checkpoint to resume from (a run with --checkpoint-every N writes one; a run that "
      << "finished its input removes it)";
  BinaryReader r(ReadFileToString(path), path.string());
  r.Expect(kCheckpointMagic);
  nlohmann::ordered_json saved;
  try {
    saved = nlohmann::ordered_json::parse(r.GetString());
  } catch (const nlohmann::json::exception& e) {
    SCAL3R_THROW() << path.string() << ": unreadable options: " << e.what();
  }
  const nlohmann::ordered_json now = CheckpointOptions(options);
  for (const auto& [key, value] : now.items()) {
    const auto it = saved.find(key);
    SCAL3R_THROW_CHECK(it != saved.end() && *it == value)
        << path.string() << ": the run was checkpointed with " << key << " = "
        << (it == saved.end() ? std::string("(none)") : it->dump()) << ", this command line gives " << value.dump()
        << " (resume with the same options)";
  }
  SCAL3R_THROW_CHECK(saved.size() == now.size()) << path.string() << ": the checkpoint's options have "
                                                 << saved.size() << " entries, these " << now.size();
  const int32_t threads = r.Get<int32_t>();
  if (threads != at::get_num_threads()) {
    spdlog::warn("{}: checkpointed with {} threads, resuming with {}: the results match an uninterrupted run "
                 "within float tolerance, not bit for bit", path.string(), threads, at::get_num_threads());
  }
  r.Expect("run");
  ReconstructionSummary& s = progress->summary;
  for (int64_t* v : {&s.frames, &s.views, &s.loops, &s.dropped_views, &s.resumes, &progress->input.captured,
                     &progress->input.dropped, &progress->next_index}) {
    *v = r.Get<int64_t>();
  }
  progress->seconds = r.Get<double>();
  progress->absolute = GetRigidVector(r);
  pipeline->LoadState(r, device);
  preprocessor->Load(r);
  writer->Load(r, pipeline->online_poses());
  r.Expect("end");
  SCAL3R_THROW_CHECK(r.at_end()) << path.string() << ": bytes after the end of the checkpoint";
  SCAL3R_THROW_CHECK(pipeline->num_views() == s.views && static_cast<int64_t>(progress->absolute.size()) == s.views)
      << path.string() << ": " << s.views << " views in the run, " << pipeline->num_views() << " in the pipeline";
}

}  // namespace

ReconstructionSummary RunReconstruction(const ReconstructionOptions& options,
                                        const std::function<void(int64_t, int64_t)>& on_progress) {
  SCAL3R_THROW_CHECK(options.Check()) << "invalid ReconstructionOptions";
  SCAL3R_THROW_CHECK(std::filesystem::is_regular_file(options.weights))
      << options.weights.string() << ": weights not found";
  // The settings a model trained here carries replace the defaults (ReconstructionOptions says when).
  ReconstructionOptions o = options;
  const ModelMetadata metadata = ReadModelMetadata(o.weights);
  if (metadata.min_confidence && o.confidence_from_model) {
    o.pipeline.keyframes.min_confidence = *metadata.min_confidence;
    o.point_confidence = *metadata.min_confidence;
  }
  RunBackbone b = ResolveRunBackbone(o, metadata);
  SCAL3R_THROW_CHECK(!o.resume || std::filesystem::is_regular_file(CheckpointPath(o.out)))
      << CheckpointPath(o.out).string() << ": no checkpoint to resume from (a run with --checkpoint-every N writes "
      << "one; a run that finished its input removes it)";
  // A new run would replace what an interrupted one can still finish: refused.
  SCAL3R_THROW_CHECK(o.resume || !std::filesystem::exists(CheckpointPath(o.out)))
      << CheckpointPath(o.out).string() << ": an interrupted run can go on here (the same command line and "
      << "--resume); remove the file, or choose another --out, to start a new run";
  const Timer total;
  auto source = OpenReconstructionInput(o);
  // The live view listens before anything is loaded or written: a port in use fails first.
  std::unique_ptr<LivePublisher> live;
  if (o.serve_port >= 0) live = std::make_unique<LivePublisher>(o, source->size_hint());
  const torch::Device device(o.device);
  LoadRunBackbone(o, device, &b);
  b.backbone->set_precision(nn::PrecisionFromString(o.precision));
  if (o.wrap_backbone) b.backbone = o.wrap_backbone(b.backbone);
  bool relative_pose = o.relative_pose;
  if (!b.backbone->has_relative_pose() && relative_pose) {
    spdlog::warn("{}: a {} checkpoint without relative-pose queries; using its absolute poses",
                 o.weights.string(), b.name);
    relative_pose = false;
  }
  SCAL3R_THROW_CHECK(relative_pose || b.backbone->has_absolute_pose())
      << o.weights.string() << ": the model has neither relative-pose queries nor a pose head";
  OnlinePipelineOptions pipeline_options = o.pipeline;
  nn::LoopDescriptorModel loop_model(nullptr);
  if (!o.loop_weights.empty()) {
    nn::LoopDescriptorLoadOptions lo;
    lo.device = device;
    loop_model = nn::LoadLoopDescriptorModel(o.loop_weights, o.loop_backbone, lo);
    pipeline_options.enable_loop_closure = true;
    const nn::SaladOptions& salad = loop_model->aggregator->options;
    pipeline_options.loop.index.dimension = salad.num_clusters * salad.cluster_dim + salad.token_dim;
    // A loop model of `scal3r train-loop` names its input size and calibrated threshold.
    const ModelMetadata m = ReadModelMetadata(o.loop_weights);
    if (m.loop_input > 0) pipeline_options.descriptor_size = m.loop_input;
    if (m.loop_threshold && o.loop_threshold_from_model) pipeline_options.loop.similarity_threshold = *m.loop_threshold;
  }
  const int64_t expected_frames = source->size_hint();
  int64_t expected_views = expected_frames;
  if (o.reset_interval > 0) expected_views += expected_frames / o.reset_interval;
  OnlinePipeline pipeline(b.backbone, pipeline_options, expected_views, loop_model);
  FramePreprocessor preprocessor(b.name == "stream3r", b.size, o.crop, device, b.input_width, b.input_height);
  RunOutputWriter writer(o, b.name == "stream3r" ? "stream3r" : "weiszfeld");
  const nlohmann::ordered_json options_report = OptionsReport(o, b, relative_pose, pipeline_options);
  const bool live_input = IsLiveInput(o.input.string()) && o.input_files.empty();

  RunProgress progress;
  ReconstructionSummary& summary = progress.summary;
  std::vector<Rigid3d>& absolute = progress.absolute;
  const bool checkpointing = o.checkpoint_every > 0 || o.resume;
  int64_t checkpoints = 0;
  double checkpoint_seconds = 0.0;
  const auto checkpoint = [&] {
    RunProgress saved = progress;
    saved.seconds += total.ElapsedSeconds();
    const FrameSourceStats now = source->stats();
    saved.input.captured += now.captured;
    saved.input.dropped += now.dropped;
    writer.KeepSpools(true);  // before the file exists: it refers to them
    const Timer timer;
    summary.checkpoint_bytes =
        static_cast<int64_t>(WriteRunCheckpoint(CheckpointPath(o.out), options_report, saved, pipeline, preprocessor, writer));
    checkpoint_seconds += timer.ElapsedSeconds();
    ++checkpoints;
  };
  if (o.resume) {
    ReadRunCheckpoint(CheckpointPath(o.out), options_report, device, &progress, &pipeline, &preprocessor, &writer);
    ++summary.resumes;
    const int64_t skipped = live_input ? 0 : source->Skip(summary.frames);
    SCAL3R_THROW_CHECK(live_input || skipped == summary.frames)
        << o.input.string() << ": " << skipped << " frames, but the checkpoint has done " << summary.frames;
    writer.Resume(pipeline.online_poses(), pipeline.keyframes());
    // What a checkpoint killed while it was written left (util/file_util.h's temporary names).
    for (const auto& entry : std::filesystem::directory_iterator(o.out)) {
      if (entry.path().filename().string().rfind("checkpoint.bin.tmp.", 0) == 0) std::filesystem::remove(entry.path());
    }
    spdlog::info("resuming {} after frame {} ({} views, {} keyframes)", o.out.string(), summary.frames,
                 summary.views, pipeline.keyframes().size());
  }
  // A resumed live input counts on from the checkpoint's frames; its frame limit is the run's.
  const int64_t live_offset = live_input ? progress.next_index : 0;
  while (!(live_input && o.frames.max_frames > 0 && summary.frames >= o.frames.max_frames)) {
    std::optional<SourceFrame> frame = source->Next();
    if (!frame) break;
    if (live_offset > 0) {
      frame->index += live_offset;
      frame->name = "frame_" + std::to_string(frame->index);
    }
    progress.next_index = frame->index + 1;
    const FramePreprocessor::Input in = preprocessor.Prepare(*frame);
    const bool reset = o.reset_interval > 0 && (summary.frames + 1) % o.reset_interval == 0;
    ++summary.frames;
    // A reset view is followed by an overlap view (the same image, reset off).
    for (int copy = 0; copy < (reset ? 2 : 1); ++copy) {
      const ViewResult r = pipeline.ProcessView(in.image, reset && copy == 0, true);
      const bool dropped = !r.non_finite.empty();
      if (dropped) {
        ++summary.dropped_views;
        absolute.push_back(absolute.empty() ? Rigid3d() : absolute.back());
      } else {
        absolute.push_back(r.frame.world_from_cam.defined() ? RigidFromTensor(r.frame.world_from_cam[0]) : Rigid3d());
      }
      summary.loops += static_cast<int64_t>(r.loops.size());
      const KeyframePoints* points = writer.AddView(r, *frame, in, copy == 1);
      if (o.on_frame_points && copy == 0 && !dropped) {
        const torch::Tensor pts = r.frame.points_cam[0].to(torch::kFloat32).cpu().contiguous();
        const torch::Tensor conf = r.frame.conf_cam[0].to(torch::kFloat32).cpu().contiguous();
        FramePointMap map;
        map.frame = frame->index;
        map.height = static_cast<int>(pts.size(0));
        map.width = static_cast<int>(pts.size(1));
        map.points = pts.data_ptr<float>();
        map.conf = conf.data_ptr<float>();
        map.pre = &in.pre;
        map.original_width = frame->image.width;
        map.original_height = frame->image.height;
        o.on_frame_points(map);
      }
      if (live) live->AddView(r, frame->index, summary.frames, total.ElapsedSeconds(), points, pipeline);
      ++summary.views;
    }
    if (on_progress) on_progress(summary.frames, expected_frames);
    if (o.checkpoint_every > 0 && summary.frames % o.checkpoint_every == 0 && !InterruptRequested()) checkpoint();
    if (InterruptRequested()) {
      summary.interrupted = true;
      spdlog::warn("interrupted: stopping after frame {}, writing the outputs (again to abort)", summary.frames);
      break;
    }
  }
  if (!summary.interrupted && InterruptRequested()) summary.interrupted = true;  // while waiting for a live frame
  SCAL3R_THROW_CHECK(summary.frames > 0) << o.input.string() << ": no frames";
  // An interrupted run, or a live input that ended, can go on later (--resume): the state now.
  const bool resumable = checkpointing && (summary.interrupted || live_input);
  if (resumable) checkpoint();
  FrameSourceStats input_stats = source->stats();
  input_stats.captured += progress.input.captured;
  input_stats.dropped += progress.input.dropped;
  summary.input_dropped_frames = input_stats.dropped;
  if (input_stats.dropped > 0) {
    spdlog::info("{}: {} of {} captured frames dropped (--drop-frames {}, queue of {})", o.input.string(),
                 input_stats.dropped, input_stats.captured, o.frames.drop_frames, o.frames.queue_size);
  }

  // Final poses: the optimised graph, the chain (PGO off) or the backbone's own poses.
  std::vector<Rigid3d> poses = pipeline.Finalize(&summary.finalize_rejected_factors);
  summary.graph_views = static_cast<int64_t>(pipeline.graph_views());
  summary.graph_factors = static_cast<int64_t>(pipeline.graph_factors());
  if (!relative_pose) poses = absolute;
  summary.checkpoints = checkpoints;
  summary.checkpoint_seconds = checkpoint_seconds;
  writer.Finish(poses, pipeline.keyframes(), preprocessor.stamps_from_names(), options_report, input_stats,
                {preprocessor.height(), preprocessor.width()}, total, progress.seconds, &summary);
  for (const ExportFormat format : o.exports) {
    ExportOptions e;
    e.run_dir = o.out;
    e.images = writer.frames_folder();
    e.out = o.out / ToString(format);
    e.format = format;
    e.overwrite = true;  // the run owns its folder
    const ExportSummary s = ExportRun(e);
    spdlog::info("{}: {} images, {} points", e.out.string(), s.images, s.points);
  }
  if (o.report) {
    ReportOptions ro;
    ro.run_dir = o.out;
    if (std::filesystem::is_regular_file(o.out / "groundtruth.tum")) ro.ground_truth = o.out / "groundtruth.tum";
    const ReportSummary s = WriteRunReport(ro);
    spdlog::info("{}: report ({:.1f} MB, {} of {} points in the viewer)", s.path.string(), s.bytes / 1e6,
                 s.viewer_points, s.points);
  }
  if (checkpointing && !resumable) {
    // The whole input is done: the checkpoint and its spools go.
    std::filesystem::remove(CheckpointPath(o.out));
    writer.RemoveSpools();
  } else if (resumable) {
    spdlog::info("{}: the run can go on with the same command line and --resume", CheckpointPath(o.out).string());
  }
  if (live) live->Finish(poses, pipeline.keyframes(), summary, o.report);
  return summary;
}

}  // namespace scal3r
