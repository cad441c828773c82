#include "scal3r/pipeline/benchmark.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <optional>
#include <set>

#include <nlohmann/json.hpp>

#include "scal3r/dist/process_group.h"
#include "scal3r/eval/reconstruction_metrics.h"
#include "scal3r/eval/trajectory_evaluation.h"
#include "scal3r/io/camera_intrinsics.h"
#include "scal3r/io/trajectory_io.h"
#include "scal3r/pipeline/reconstruction.h"
#include "scal3r/report/run_report.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/process_stats.h"
#include "scal3r/util/sha256.h"
#include "scal3r/util/string_util.h"

namespace scal3r {
namespace {

namespace fs = std::filesystem;
using Json = nlohmann::ordered_json;

// The per-variant figures of results.json, in column order (no timing: they must not differ
// between runs of the same protocol).
const std::vector<std::string> kPoseMetrics = {"ate", "rpe_trans", "rpe_rot_deg"};
const std::vector<std::string> kCloudMetrics = {"accuracy_mean",     "accuracy_median", "completeness_mean",
                                                "completeness_median", "nc_mean",         "nc_median"};

std::string PresetOf(BenchmarkDataset d) {
  switch (d) {
    case BenchmarkDataset::kKitti: return "kitti";
    case BenchmarkDataset::kVkitti: return "vkitti";
    case BenchmarkDataset::kSintel: return "sintel";
    case BenchmarkDataset::kTum: return "tum";
    case BenchmarkDataset::kScannet: return "scannet";
    case BenchmarkDataset::kSevenScenes: return "default";
  }
  return "default";
}

fs::path SequenceDir(const fs::path& out, const std::string& sequence, BenchmarkVariant v) {
  return out / "sequences" / sequence / ToString(v);
}

// metrics.json is written last and atomically: it exists and parses => the run is done, and these
// are its metrics; nullopt otherwise.
std::optional<Json> FinishedMetrics(const fs::path& metrics) {
  if (!fs::is_regular_file(metrics)) return std::nullopt;
  try {
    Json j = Json::parse(ReadFileToString(metrics));
    if (j.contains("ate")) return j;
  } catch (const std::exception&) {
  }
  return std::nullopt;
}

Json ReadJson(const fs::path& path) {
  SCAL3R_THROW_CHECK(fs::is_regular_file(path)) << path.string() << ": not found";
  try {
    return Json::parse(ReadFileToString(path));
  } catch (const nlohmann::json::exception& e) {
    SCAL3R_THROW() << path.string() << ": not valid JSON (" << e.what() << ")";
  }
}

std::string FileSha256(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  SCAL3R_THROW_CHECK(in.good()) << path.string() << ": cannot read";
  Sha256 sha;
  std::vector<char> chunk(1 << 20);
  while (in) {
    in.read(chunk.data(), static_cast<std::streamsize>(chunk.size()));
    sha.Update(chunk.data(), static_cast<size_t>(in.gcount()));
  }
  return sha.HexDigest();
}

// What two runs of one benchmark must share (paths may differ between machines: model files are
// named by their file name and the SHA-256 of their bytes).
Json Protocol(const BenchmarkOptions& o, const std::vector<std::string>& selection, int max_frames) {
  Json variants = Json::array();
  for (const BenchmarkVariant v : o.variants) variants.push_back(ToString(v));
  auto file = [](const fs::path& p) -> Json {
    if (p.empty()) return nullptr;
    return {{"name", p.filename().string()}, {"sha256", FileSha256(p)}};
  };
  return {{"dataset", ToString(o.dataset)},
          {"selection", selection},
          {"variants", variants},
          {"stride", o.stride},
          {"max_frames", max_frames},
          {"size", o.size},
          {"precision", o.precision},
          {"device", o.device},
          {"weights", file(o.weights)},
          {"loop_weights", o.dataset == BenchmarkDataset::kKitti ? file(o.loop_weights) : Json(nullptr)},
          {"loop_backbone", o.dataset == BenchmarkDataset::kKitti ? file(o.loop_backbone) : Json(nullptr)},
          {"loop_threshold_from_model", o.loop_threshold_from_model}};
}

// The first key whose value differs, for the error message.
std::string FirstDifference(const Json& a, const Json& b) {
  for (auto it = a.begin(); it != a.end(); ++it) {
    if (!b.contains(it.key()) || b[it.key()] != it.value()) return it.key();
  }
  for (auto it = b.begin(); it != b.end(); ++it) {
    if (!a.contains(it.key())) return it.key();
  }
  return "";
}

// Poses of the estimate with the reference's timestamps, scored as evo_utils.py does.
Json ScoreTrajectory(const BenchmarkSequence& s, Trajectory estimate, const fs::path& trajectory_file) {
  SCAL3R_THROW_CHECK(estimate.size() == s.frames.size())
      << trajectory_file.string() << ": " << estimate.size() << " poses for " << s.frames.size() << " frames";
  estimate.timestamps_s = s.frame_stamps;
  if (estimate.size() == s.ground_truth.size()) estimate.timestamps_s = s.ground_truth.timestamps_s;
  TrajectoryEvaluationOptions e;
  e.format = TrajectoryFormat::kTum;
  e.metric = TrajectoryMetric::kApe;
  e.ape.alignment = AlignmentMode::kSim3;
  const TrajectoryEvaluation ape = EvaluateTrajectories(s.ground_truth, estimate, e);
  e.metric = TrajectoryMetric::kRpe;
  e.rpe.alignment = AlignmentMode::kSim3;
  e.rpe.delta = 1.0;
  e.rpe.all_pairs = true;
  e.rpe.relation = PoseRelation::kTranslation;
  const TrajectoryEvaluation rpe_t = EvaluateTrajectories(s.ground_truth, estimate, e);
  e.rpe.relation = PoseRelation::kRotationAngleDeg;
  const TrajectoryEvaluation rpe_r = EvaluateTrajectories(s.ground_truth, estimate, e);
  return {{"poses_evaluated", ape.result.stats.count},
          {"ate", ape.result.stats.rmse},
          {"rpe_trans", rpe_t.result.stats.rmse},
          {"rpe_rot_deg", rpe_r.result.stats.rmse},
          {"sim3_scale", ape.result.alignment.ref_from_est.scale()}};
}

std::string Cell(const Json& variant, const std::string& key, const char* format) {
  if (!variant.is_object() || !variant.contains(key) || !variant[key].is_number()) return "-";
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), format, variant[key].get<double>());
  return buffer;
}

}  // namespace

BenchmarkVariant BenchmarkVariantFromString(const std::string& name) {
  if (name == "scal3r") return BenchmarkVariant::kScal3r;
  if (name == "chain") return BenchmarkVariant::kChain;
  if (name == "global-anchor") return BenchmarkVariant::kGlobalAnchor;
  SCAL3R_THROW() << "unknown variant '" << name << "' (scal3r, chain, global-anchor)";
}

std::string ToString(BenchmarkVariant variant) {
  switch (variant) {
    case BenchmarkVariant::kScal3r: return "scal3r";
    case BenchmarkVariant::kChain: return "chain";
    case BenchmarkVariant::kGlobalAnchor: return "global-anchor";
  }
  return "?";
}

bool KittiLoopSettings(const std::string& sequence, double* threshold, int* gap) {
  static const std::map<std::string, double> kThresholds = {{"00", 0.85}, {"02", 0.50}, {"05", 0.75}, {"06", 0.85},
                                                            {"07", 0.60}, {"08", 0.45}, {"09", 0.70}};
  const auto it = kThresholds.find(sequence);
  if (it == kThresholds.end()) return false;
  *threshold = it->second;
  *gap = sequence == "08" ? 500 : 200;
  return true;
}

SevenScenesCloudScorer::SevenScenesCloudScorer(const BenchmarkSequence& sequence)
    : s_(sequence), frames_(sequence.frames.size()) {
  SCAL3R_THROW_CHECK(s_.depths.size() == s_.frames.size()) << s_.name << ": no depth map per frame";
}

void SevenScenesCloudScorer::Add(const FramePointMap& m) {
  SCAL3R_THROW_CHECK(m.frame >= 0 && static_cast<size_t>(m.frame) < frames_.size())
      << s_.name << ": frame " << m.frame << " of " << frames_.size();
  int dw = 0, dh = 0;
  const fs::path& depth_file = s_.depths[static_cast<size_t>(m.frame)];
  const std::vector<float> depth = ReadSevenScenesDepth(depth_file, &dw, &dh);
  SCAL3R_THROW_CHECK(dw == m.original_width && dh == m.original_height)
      << depth_file.string() << ": depth " << dw << "x" << dh << ", colour frame " << m.original_width << "x"
      << m.original_height << " (the registered depth has the colour camera's size)";
  const Eigen::Matrix3d& k = s_.depth_intrinsics;
  // CUT3R scores the centre 224 x 224 of its 512 x 384 input.
  const double half_w = 0.5 * dw * 224.0 / 512.0, half_h = 0.5 * dh * 224.0 / 384.0;
  Frame& f = frames_[static_cast<size_t>(m.frame)];
  f = Frame();
  for (int y = 0; y < m.height; ++y) {
    for (int x = 0; x < m.width; ++x) {
      // The depth as CUT3R resizes it (cv2 INTER_NEAREST: source pixel floor(x * W / w) of the
      // resized image, before the crop), back-projected at the pixel's own position with the
      // intrinsics carried through the resize and crop (their +0.5 convention).
      const int u = static_cast<int>(std::floor((x + m.pre->crop_left) * static_cast<double>(dw) / m.pre->resized_width));
      const int v = static_cast<int>(std::floor((y + m.pre->crop_top) * static_cast<double>(dh) / m.pre->resized_height));
      if (u < 0 || v < 0 || u >= dw || v >= dh) continue;
      const float z = depth[static_cast<size_t>(v) * dw + u];
      if (!(z > 0.0f)) continue;
      const float* p = m.points + 3 * (static_cast<size_t>(y) * m.width + x);
      if (!std::isfinite(p[0]) || !std::isfinite(p[1]) || !std::isfinite(p[2])) continue;
      const Eigen::Vector2d o = NetworkToOriginalPixel(Eigen::Vector2d(x, y), *m.pre, dw, dh);
      f.gt_cam.emplace_back(static_cast<float>((o.x() - k(0, 2)) * z / k(0, 0)),
                            static_cast<float>((o.y() - k(1, 2)) * z / k(1, 1)), z);
      f.pred_cam.emplace_back(p[0], p[1], p[2]);
      f.centre.push_back(std::abs(o.x() + 0.5 - 0.5 * dw) < half_w && std::abs(o.y() + 0.5 - 0.5 * dh) < half_h);
    }
  }
}

SevenScenesScore SevenScenesCloudScorer::Score(const Trajectory& estimate) const {
  SCAL3R_THROW_CHECK(estimate.size() == frames_.size())
      << s_.name << ": " << estimate.size() << " poses for " << frames_.size() << " frames";
  // Both clouds in the first camera's frame: the ground truth through its poses, the prediction
  // through the run's (the reference works in the first camera's frame too; the metrics do not
  // depend on the frame).
  const Eigen::Matrix4d gt0_inv = s_.ground_truth.world_from_cam[0].inverse();
  const Eigen::Matrix4d est0_inv = estimate.world_from_cam[0].inverse();
  PointCloud3f gt, pred;
  std::vector<uint8_t> centre;
  for (size_t i = 0; i < frames_.size(); ++i) {
    const Eigen::Matrix4d g = gt0_inv * s_.ground_truth.world_from_cam[i];
    const Eigen::Matrix4d e = est0_inv * estimate.world_from_cam[i];
    const Eigen::Matrix3f gr = g.topLeftCorner<3, 3>().cast<float>(), er = e.topLeftCorner<3, 3>().cast<float>();
    const Eigen::Vector3f gt_t = g.topRightCorner<3, 1>().cast<float>(), et = e.topRightCorner<3, 1>().cast<float>();
    const Frame& f = frames_[i];
    for (size_t k = 0; k < f.gt_cam.size(); ++k) {
      gt.push_back(gr * f.gt_cam[k] + gt_t);
      pred.push_back(er * f.pred_cam[k] + et);
      centre.push_back(f.centre[k]);
    }
  }
  SCAL3R_THROW_CHECK(!gt.empty()) << s_.name << ": no pixel with valid ground-truth depth";
  SevenScenesScore score;
  score.alignment_scale = AlignScaleShiftInvariant(gt, &pred);
  PointCloud3f gt_centre, pred_centre;
  for (size_t k = 0; k < gt.size(); ++k) {
    if (!centre[k]) continue;
    gt_centre.push_back(gt[k]);
    pred_centre.push_back(pred[k]);
  }
  SCAL3R_THROW_CHECK(!gt_centre.empty()) << s_.name << ": no valid ground-truth depth in the frames' centre";
  score.icp = AlignIcpPointToPoint(pred_centre, gt_centre);
  const Eigen::Matrix3f r = score.icp.target_from_source.topLeftCorner<3, 3>().cast<float>();
  const Eigen::Vector3f t = score.icp.target_from_source.topRightCorner<3, 1>().cast<float>();
  for (Eigen::Vector3f& p : pred_centre) p = r * p + t;
  score.metrics = ComputeReconstructionMetrics(pred_centre, gt_centre);
  return score;
}

bool BenchmarkOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(shard_count, 1);
  SCAL3R_CHECK_OPTION_GE(shard_index, 0);
  SCAL3R_CHECK_OPTION_LT(shard_index, shard_count);
  SCAL3R_CHECK_OPTION_GE(stride, 1);
  SCAL3R_CHECK_OPTION_GE(max_frames, -1);
  SCAL3R_CHECK_OPTION_GE(size, 0);
  SCAL3R_CHECK_OPTION_GE(variants.size(), size_t{1});
  return true;
}

namespace {

BenchmarkSummary RunBenchmarkIn(const BenchmarkOptions& options, dist::ProcessGroup* group,
                                const std::function<void(int64_t, int64_t, const std::string&)>& progress) {
  SCAL3R_THROW_CHECK(fs::is_regular_file(options.weights)) << options.weights.string() << ": weights not found";
  const BenchmarkOptions& o = options;
  std::set<BenchmarkVariant> seen;
  for (const BenchmarkVariant v : o.variants) {
    SCAL3R_THROW_CHECK(seen.insert(v).second) << "variant '" << ToString(v) << "' given twice";
  }
  const bool loops = o.dataset == BenchmarkDataset::kKitti && !o.loop_weights.empty();
  SCAL3R_THROW_CHECK(o.loop_weights.empty() || fs::is_regular_file(o.loop_weights))
      << o.loop_weights.string() << ": loop weights not found";
  if (!o.loop_weights.empty() && !loops) {
    spdlog::warn("{}: the reference runs loop closure on KITTI only; the loop weights are not used",
                 ToString(o.dataset));
  }

  // The selection, this shard's part of it, and every sequence read and checked up front.
  const std::vector<std::string> available = ListBenchmarkSequences(o.dataset, o.root);
  std::vector<std::string> selection = o.sequences.empty() ? available : o.sequences;
  std::set<std::string> unique;
  for (const std::string& name : selection) {
    SCAL3R_THROW_CHECK(unique.insert(name).second) << "sequence '" << name << "' given twice";
  }
  for (const std::string& name : selection) {
    SCAL3R_THROW_CHECK(std::find(available.begin(), available.end(), name) != available.end())
        << o.root.string() << ": no " << ToString(o.dataset) << " sequence '" << name << "' (found: "
        << JoinStrings(available, ", ") << ")";
  }
  const int max_frames = o.max_frames >= 0 ? o.max_frames : (o.dataset == BenchmarkDataset::kSevenScenes ? 300 : 0);
  BenchmarkSequenceOptions frames;
  frames.stride = o.stride;
  frames.max_frames = max_frames;
  std::vector<BenchmarkSequence> mine;
  for (size_t i = static_cast<size_t>(o.shard_index); i < selection.size(); i += static_cast<size_t>(o.shard_count)) {
    mine.push_back(LoadBenchmarkSequence(o.dataset, o.root, selection[i], frames));
  }
  const bool lead = group == nullptr || group->rank() == 0;  // owns the output folder and the results

  // The output folder: a new benchmark, or the same one resumed.
  const Json protocol = Protocol(o, selection, max_frames);
  const std::string shard = std::to_string(o.shard_index) + "/" + std::to_string(o.shard_count);
  const fs::path settings = o.out / "benchmark.json";
  if (lead && fs::exists(settings)) {
    SCAL3R_THROW_CHECK(o.resume) << o.out.string() << ": already holds a benchmark (benchmark.json); --resume continues "
                                 << "it, or choose another --out";
    const Json old = ReadJson(settings);
    SCAL3R_THROW_CHECK(old.contains("protocol") && old["protocol"] == protocol)
        << settings.string() << ": was written with other settings ("
        << (old.contains("protocol") ? FirstDifference(old["protocol"], protocol) : std::string("protocol"))
        << " differs); resume with the same command line";
    SCAL3R_THROW_CHECK(old.value("shard", "") == shard)
        << settings.string() << ": holds shard " << old.value("shard", "?") << ", not " << shard;
  }
  Json mine_names = Json::array();
  for (const BenchmarkSequence& s : mine) mine_names.push_back(s.name);
  fs::create_directories(o.out);
  if (lead) {
    WriteFileAtomically(settings, Json{{"protocol", protocol},
                                       {"shard", shard},
                                       {"sequences", mine_names},
                                       {"root", fs::absolute(o.root).string()},
                                       {"weights", fs::absolute(o.weights).string()}}
                                      .dump(2) + "\n");
  }

  // The work: every (sequence, variant) not finished before, in order. With a group, rank 0 decides
  // it (its folder is the benchmark's) and every rank takes the next item from the store's counter.
  Json todo = Json::array();
  BenchmarkSummary summary;
  summary.sequences = static_cast<int>(mine.size());
  int64_t total = 0;
  for (const BenchmarkSequence& s : mine) total += static_cast<int64_t>(s.frames.size() * o.variants.size());
  int64_t done = 0;
  for (size_t i = 0; i < mine.size(); ++i) {
    for (size_t v = 0; v < o.variants.size(); ++v) {
      if (lead && o.resume && FinishedMetrics(SequenceDir(o.out, mine[i].name, o.variants[v]) / "metrics.json")) {
        ++summary.skipped;
        done += static_cast<int64_t>(mine[i].frames.size());
        spdlog::info("{} ({}): done before, skipped", mine[i].name, ToString(o.variants[v]));
        continue;
      }
      todo.push_back({i, v});
    }
  }
  if (group != nullptr) {
    if (lead) {
      group->Set("benchmark/todo", todo.dump());
      group->Add("benchmark/frames", done);
    }
    group->WaitForAll("benchmark/setup");
    todo = Json::parse(group->Get("benchmark/todo"));
  }
  const Timer timer;
  const auto run_one = [&](const BenchmarkSequence& s, BenchmarkVariant variant, int64_t base) -> std::optional<Json> {
    const fs::path dir = SequenceDir(o.out, s.name, variant);
    const int64_t n = static_cast<int64_t>(s.frames.size());
    ReconstructionOptions r;
    r.input = s.frames.front().parent_path();
    r.input_files = s.frames;
    r.weights = o.weights;
    r.out = dir;
    r.backbone = ResolveBackbone(r);
    ApplyReconstructionPreset(PresetOf(o.dataset), r.backbone, &r);
    r.size = o.size;
    // A group on CUDA: each rank on its node's device LOCAL_RANK.
    r.device = group != nullptr && o.device == "cuda" ? "cuda:" + std::to_string(o.dist.local_rank) : o.device;
    r.precision = o.precision;
    r.pipeline.pgo.background = false;  // reproducible: global solves inside the update
    r.pipeline.enable_pgo = variant != BenchmarkVariant::kChain;
    r.relative_pose = variant != BenchmarkVariant::kGlobalAnchor;
    double threshold = 0.0;
    int gap = 0;
    const bool seq_loops = loops && variant == BenchmarkVariant::kScal3r && KittiLoopSettings(s.name, &threshold, &gap);
    if (seq_loops) {
      r.loop_weights = o.loop_weights;
      r.loop_backbone = o.loop_backbone;
      r.pipeline.loop.similarity_threshold = threshold;
      r.pipeline.loop.temporal_gap = gap;
      r.loop_threshold_from_model = o.loop_threshold_from_model;
    }
    std::unique_ptr<SevenScenesCloudScorer> clouds;
    if (o.dataset == BenchmarkDataset::kSevenScenes) {
      clouds = std::make_unique<SevenScenesCloudScorer>(s);
      r.on_frame_points = [&](const FramePointMap& m) { clouds->Add(m); };
    }
    const std::string what = s.name + " (" + ToString(variant) + ")";
    spdlog::info("{}: {} frames", what, n);
    fs::remove(dir / "metrics.json");
    const ReconstructionSummary run = RunReconstruction(r, [&](int64_t d, int64_t) {
      if (progress) progress(base + d, total, what);
    });
    if (run.interrupted) return std::nullopt;  // not scored: --resume runs this sequence again
    const Trajectory trajectory = ReadTumTrajectory(dir / "trajectory.tum");
    Json metrics = {{"sequence", s.name}, {"variant", ToString(variant)}, {"frames", n}};
    metrics.update(ScoreTrajectory(s, trajectory, dir / "trajectory.tum"));
    if (clouds) {
      const SevenScenesScore c = clouds->Score(trajectory);
      const ReconstructionMetrics& rm = c.metrics;
      metrics.update(Json{{"accuracy_mean", rm.accuracy_mean},
                          {"accuracy_median", rm.accuracy_median},
                          {"completeness_mean", rm.completeness_mean},
                          {"completeness_median", rm.completeness_median},
                          {"nc_mean", rm.nc_mean},
                          {"nc_median", rm.nc_median},
                          {"nc_accuracy_mean", rm.nc_accuracy_mean},
                          {"nc_completeness_mean", rm.nc_completeness_mean},
                          {"points", rm.predicted_points},
                          {"alignment_scale", c.alignment_scale},
                          {"icp_fitness", c.icp.fitness},
                          {"icp_iterations", c.icp.iterations}});
    }
    metrics["loop_closure"] = seq_loops;
    if (seq_loops) {
      // The threshold the run used (the loop model's with --loop-threshold-from-model).
      const Json run_options = ReadJson(dir / "run.json").value("options", Json::object());
      metrics["loop_settings"] = {{"threshold", run_options.value("loop_threshold", threshold)}, {"gap", gap}};
    }
    metrics["loops"] = run.loops;
    metrics["keyframes"] = run.keyframes;
    metrics["seconds"] = run.seconds;
    metrics["fps"] = run.seconds > 0 ? static_cast<double>(run.frames) / run.seconds : 0.0;
    WriteFileAtomically(dir / "metrics.json", metrics.dump(2) + "\n");
    if (o.report) {
      // After the metrics (the run is done whatever happens here): the ground truth with the
      // run's own timestamps (one pose per frame), then the report, linked from metrics.json.
      try {
        Trajectory gt = s.ground_truth;
        gt.timestamps_s = trajectory.timestamps_s;
        WriteTumTrajectory(dir / "groundtruth.tum", gt);
        ReportOptions ro;
        ro.run_dir = dir;
        ro.ground_truth = dir / "groundtruth.tum";
        WriteRunReport(ro);
        metrics["report"] = "report.html";
        WriteFileAtomically(dir / "metrics.json", metrics.dump(2) + "\n");
      } catch (const std::exception& e) {
        spdlog::warn("{}: no report ({})", what, e.what());
      }
    }
    spdlog::info("{}: ATE {:.4f}, RPE-t {:.4f}, RPE-r {:.4f} deg, {:.2f} fps", what, metrics["ate"].get<double>(),
                 metrics["rpe_trans"].get<double>(), metrics["rpe_rot_deg"].get<double>(), metrics["fps"].get<double>());
    return metrics;
  };
  // Rank 0: the metrics.json of every item some rank finished (from the store: another node's
  // folder is not this one); returns how many.
  const auto gather_metrics = [&]() -> size_t {
    size_t found = 0;
    for (size_t item = 0; item < todo.size(); ++item) {
      const std::string key = "benchmark/metrics/" + std::to_string(item);
      if (!group->Has(key)) continue;
      ++found;
      const BenchmarkSequence& s = mine[todo[item][0].get<size_t>()];
      const fs::path dir = SequenceDir(o.out, s.name, o.variants[todo[item][1].get<size_t>()]);
      const std::string content = group->Get(key);
      if (!fs::exists(dir / "metrics.json") || ReadFileToString(dir / "metrics.json") != content) {
        fs::create_directories(dir);
        WriteFileAtomically(dir / "metrics.json", content);
      }
    }
    return found;
  };
  try {
    for (size_t k = 0;; ++k) {
      // The next item: in order alone, from the shared counter in a group (after checking that no
      // other rank has failed: a sequence can take hours and uses no collective).
      if (group != nullptr) group->CheckPeers();
      const int64_t item = group == nullptr ? static_cast<int64_t>(k) : group->Add("benchmark/next", 1) - 1;
      if (item >= static_cast<int64_t>(todo.size())) break;
      const BenchmarkSequence& s = mine[todo[static_cast<size_t>(item)][0].get<size_t>()];
      const BenchmarkVariant variant = o.variants[todo[static_cast<size_t>(item)][1].get<size_t>()];
      const int64_t n = static_cast<int64_t>(s.frames.size());
      const int64_t base = group == nullptr ? done : group->Add("benchmark/frames", 0);
      const std::optional<Json> metrics = run_one(s, variant, base);
      if (!metrics) {
        summary.interrupted = true;
        break;
      }
      done += n;
      summary.frames += n;
      ++summary.ran;
      if (group != nullptr) {
        // For rank 0's folder (another node's runs are not in it): the metrics, as written.
        group->Set("benchmark/metrics/" + std::to_string(item), metrics->dump(2) + "\n");
        group->Add("benchmark/frames", n);
      }
      if (lead) WriteBenchmarkResults(o.out);
    }
    if (group != nullptr) {
      // Every rank's last item finished (however long it takes), then rank 0 writes each item's
      // metrics.json into its folder and the results; an item without metrics (a rank was
      // interrupted) leaves the benchmark interrupted (--resume runs it).
      group->WaitForAll("benchmark/done");
      if (lead && gather_metrics() < todo.size()) summary.interrupted = true;
    }
  } catch (...) {
    // The finished sequences' table stays current whatever failed (with what the group finished).
    if (lead) {
      if (group != nullptr) {
        try {
          gather_metrics();
        } catch (const std::exception& e) {
          spdlog::error("{}: could not gather the other ranks' metrics: {}", o.out.string(), e.what());
        }
      }
      try {
        WriteBenchmarkResults(o.out);
      } catch (const std::exception& e) {
        spdlog::error("{}: could not write the results: {}", o.out.string(), e.what());
      }
    }
    throw;
  }
  if (lead) WriteBenchmarkResults(o.out);
  summary.seconds = timer.ElapsedSeconds();
  return summary;
}

}  // namespace

BenchmarkSummary RunBenchmark(const BenchmarkOptions& options,
                              const std::function<void(int64_t, int64_t, const std::string&)>& progress) {
  SCAL3R_THROW_CHECK(options.Check()) << "invalid BenchmarkOptions";
  SCAL3R_THROW_CHECK(!options.dist.enabled() || options.shard_count == 1)
      << "--shard and a multi-process run (WORLD_SIZE " << options.dist.world_size << "): choose one";
  return dist::RunInGroup(options.dist, torch::Device(options.device),
                          [&](dist::ProcessGroup* group) { return RunBenchmarkIn(options, group, progress); });
}

void WriteBenchmarkResults(const fs::path& dir) {
  const Json settings = ReadJson(dir / "benchmark.json");
  SCAL3R_THROW_CHECK(settings.contains("protocol") && settings.contains("sequences"))
      << (dir / "benchmark.json").string() << ": not a benchmark's settings";
  const Json& protocol = settings["protocol"];
  const std::string dataset = protocol["dataset"].get<std::string>();
  std::vector<std::string> metrics = kPoseMetrics;
  if (dataset == "7scenes") metrics.insert(metrics.end(), kCloudMetrics.begin(), kCloudMetrics.end());
  std::vector<std::string> variants;
  for (const auto& v : protocol["variants"]) variants.push_back(v.get<std::string>());
  std::set<std::string> here;
  for (const auto& s : settings["sequences"]) here.insert(s.get<std::string>());

  Json sequences = Json::array();
  std::map<std::string, std::map<std::string, double>> sums;
  std::map<std::string, int> counts, non_finite;
  std::map<std::string, std::map<std::string, int>> metric_counts;
  std::map<std::string, Json> fps;  // sequence -> variant -> fps (results.md and .csv only)
  std::map<std::string, std::string> reports;  // sequence -> a report of it (results.md only)
  bool complete = true;
  for (const auto& name_json : protocol["selection"]) {
    const std::string name = name_json.get<std::string>();
    Json row = {{"name", name}};
    bool any = false;
    for (const std::string& v : variants) {
      const fs::path file = dir / "sequences" / name / v / "metrics.json";
      const std::optional<Json> finished = here.count(name) ? FinishedMetrics(file) : std::nullopt;
      if (!finished) {
        complete = false;
        continue;
      }
      const Json& m = *finished;
      SCAL3R_THROW_CHECK(m.contains("frames") && m["frames"].is_number_integer()) << file.string() << ": no 'frames'";
      Json cell = {{"frames", m["frames"]}};
      for (const std::string& k : metrics) {
        SCAL3R_THROW_CHECK(m.contains(k)) << file.string() << ": no '" << k << "'";
        // A non-finite figure (written as null) stays out of the mean and is counted.
        cell[k] = m[k];
        if (m[k].is_number()) {
          sums[v][k] += m[k].get<double>();
          ++metric_counts[v][k];
        } else {
          ++non_finite[v];
        }
      }
      ++counts[v];
      row[v] = cell;
      fps[name][v] = m.value("fps", 0.0);
      if (m.contains("report")) reports[name] = "sequences/" + name + "/" + v + "/report.html";
      any = true;
    }
    if (any) sequences.push_back(row);
  }
  Json average = Json::object();
  for (const std::string& v : variants) {
    if (counts[v] == 0) continue;
    Json a = {{"sequences", counts[v]}};
    for (const std::string& k : metrics) {
      a[k] = metric_counts[v][k] > 0 ? Json(sums[v][k] / metric_counts[v][k]) : Json(nullptr);
    }
    if (non_finite[v] > 0) a["non_finite"] = non_finite[v];
    average[v] = a;
  }
  const Json results = {{"dataset", dataset},
                        {"variants", variants},
                        {"metrics", metrics},
                        {"complete", complete},
                        {"sequences", sequences},
                        {"average", average}};
  WriteFileAtomically(dir / "results.json", results.dump(2) + "\n");

  // results.csv: one row per sequence and variant, then the averages.
  std::string csv = "sequence,variant,frames";
  for (const std::string& k : metrics) csv += "," + k;
  csv += ",fps\n";
  auto number = [](double x) { return FormatDouble(x); };
  for (const Json& row : sequences) {
    for (const std::string& v : variants) {
      if (!row.contains(v)) continue;
      csv += row["name"].get<std::string>() + "," + v + "," + std::to_string(row[v]["frames"].get<int64_t>());
      for (const std::string& k : metrics) csv += "," + (row[v][k].is_number() ? number(row[v][k].get<double>()) : "");
      csv += "," + number(fps[row["name"].get<std::string>()][v].get<double>()) + "\n";
    }
  }
  for (const std::string& v : variants) {
    if (!average.contains(v)) continue;
    csv += "average," + v + ",";
    for (const std::string& k : metrics) {
      csv += "," + (average[v][k].is_number() ? number(average[v][k].get<double>()) : "");
    }
    csv += ",\n";
  }
  WriteFileAtomically(dir / "results.csv", csv);

  // results.md: the paper's layout, one column group per variant.
  std::map<std::string, std::string> header = {{"ate", "ATE"}, {"rpe_trans", "RPE-t"}, {"rpe_rot_deg", "RPE-r (deg)"},
                                               {"accuracy_mean", "Acc"}, {"accuracy_median", "Acc med"},
                                               {"completeness_mean", "Comp"}, {"completeness_median", "Comp med"},
                                               {"nc_mean", "NC"}, {"nc_median", "NC med"}};
  std::string md = "# " + dataset + " (" + std::to_string(sequences.size()) + " of " +
                   std::to_string(protocol["selection"].size()) + " sequences" + (complete ? "" : ", incomplete") +
                   ")\n\nATE: RMSE after Umeyama Sim(3), ground-truth units; RPE over consecutive frames after the same "
                   "alignment; mean over the sequences in the last row.\n\n| sequence |";
  std::string rule = "|---|";
  for (const std::string& v : variants) {
    for (const std::string& k : metrics) {
      md += " " + v + " " + header[k] + " |";
      rule += "---:|";
    }
    md += " " + v + " fps |";
    rule += "---:|";
  }
  md += "\n" + rule + "\n";
  for (const Json& row : sequences) {
    const std::string name = row["name"].get<std::string>();
    md += "| " + (reports.count(name) ? "[" + name + "](" + reports[name] + ")" : name) + " |";
    for (const std::string& v : variants) {
      for (const std::string& k : metrics) md += " " + Cell(row.contains(v) ? row[v] : Json(), k, "%.3f") + " |";
      const Json& f = fps[row["name"].get<std::string>()];
      md += " " + (f.contains(v) ? Cell(f, v, "%.2f") : std::string("-")) + " |";
    }
    md += "\n";
  }
  md += "| **average** |";
  for (const std::string& v : variants) {
    for (const std::string& k : metrics) md += " **" + Cell(average.contains(v) ? average[v] : Json(), k, "%.3f") + "** |";
    md += " |";
  }
  md += "\n";
  WriteFileAtomically(dir / "results.md", md);
}

void MergeBenchmarks(const std::vector<fs::path>& shards, const fs::path& out) {
  SCAL3R_THROW_CHECK(!shards.empty()) << "benchmark merge: no shard folders";
  SCAL3R_THROW_CHECK(!fs::exists(out / "benchmark.json"))
      << out.string() << ": already holds a benchmark (benchmark.json); merge into a new folder";
  Json protocol;
  std::map<std::string, fs::path> owner;
  for (const fs::path& shard : shards) {
    const Json s = ReadJson(shard / "benchmark.json");
    SCAL3R_THROW_CHECK(s.contains("protocol") && s.contains("sequences"))
        << (shard / "benchmark.json").string() << ": not a benchmark's settings";
    if (protocol.is_null()) {
      protocol = s["protocol"];
    } else {
      SCAL3R_THROW_CHECK(s["protocol"] == protocol)
          << (shard / "benchmark.json").string() << ": another benchmark's settings than "
          << (shards.front() / "benchmark.json").string() << " (" << FirstDifference(protocol, s["protocol"])
          << " differs)";
    }
    for (const auto& name_json : s["sequences"]) {
      const std::string name = name_json.get<std::string>();
      const auto [it, inserted] = owner.emplace(name, shard);
      SCAL3R_THROW_CHECK(inserted) << "sequence '" << name << "' is in two shards: " << it->second.string() << " and "
                                   << shard.string();
    }
  }
  fs::create_directories(out / "sequences");
  Json names = Json::array();
  for (const auto& name_json : protocol["selection"]) {
    const std::string name = name_json.get<std::string>();
    const auto it = owner.find(name);
    if (it == owner.end()) {
      spdlog::warn("benchmark merge: sequence '{}' is in no shard", name);
      continue;
    }
    const fs::path from = it->second / "sequences" / name;
    if (fs::is_directory(from)) {
      fs::create_directories((out / "sequences" / name).parent_path());
      fs::copy(from, out / "sequences" / name, fs::copy_options::recursive | fs::copy_options::overwrite_existing);
    }
    names.push_back(name);
  }
  WriteFileAtomically(out / "benchmark.json",
                      Json{{"protocol", protocol}, {"shard", "0/1"}, {"sequences", names}, {"merged_from", [&] {
                             Json list = Json::array();
                             for (const fs::path& s : shards) list.push_back(fs::absolute(s).string());
                             return list;
                           }()}}
                              .dump(2) + "\n");
  WriteBenchmarkResults(out);
}

}  // namespace scal3r
