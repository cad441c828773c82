#include "scal3r/io/benchmark_datasets.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>

#include <Eigen/Dense>
#include <opencv2/imgcodecs.hpp>

#include "scal3r/io/npy.h"
#include "scal3r/io/trajectory_io.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/string_util.h"

namespace scal3r {
namespace {

namespace fs = std::filesystem;

// The reference's Sintel sequences (scal3r-cut3r.md section 6.3).
const char* const kSintelSequences[] = {"alley_2",  "ambush_4", "ambush_5",   "ambush_6",   "cave_2",
                                        "cave_4",   "market_2", "market_5",   "market_6",   "shaman_3",
                                        "sleeping_1", "sleeping_2", "temple_2", "temple_3"};

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

// Regular files in `dir` whose lower-case name ends with one of `suffixes`, sorted by name.
// The caller has checked that `dir` is a folder (RequireFolder).
std::vector<fs::path> ListFiles(const fs::path& dir, const std::vector<std::string>& suffixes) {
  std::vector<fs::path> files;
  for (const auto& entry : fs::directory_iterator(dir)) {
    if (!entry.is_regular_file()) continue;
    const std::string name = Lower(entry.path().filename().string());
    for (const std::string& s : suffixes) {
      if (EndsWith(name, s)) {
        files.push_back(entry.path());
        break;
      }
    }
  }
  std::sort(files.begin(), files.end(), [](const fs::path& a, const fs::path& b) { return a.filename() < b.filename(); });
  return files;
}

const std::vector<std::string> kImageSuffixes = {".png", ".jpg", ".jpeg"};

void RequireFolder(const fs::path& dir, const std::string& what) {
  SCAL3R_THROW_CHECK(fs::is_directory(dir)) << dir.string() << ": " << what << " not found";
}

// The frames of a sequence: the files of `dir` with one of `suffixes`, sorted; `what` names the
// folder in the error when it is missing.
std::vector<fs::path> ListFrames(const fs::path& dir, const std::string& what, const std::vector<std::string>& suffixes) {
  RequireFolder(dir, what);
  std::vector<fs::path> frames = ListFiles(dir, suffixes);
  std::string names;
  for (const std::string& x : suffixes) names += (names.empty() ? "*" : ", *") + x;
  SCAL3R_THROW_CHECK(!frames.empty()) << dir.string() << ": no frames (" << names << ")";
  return frames;
}

// Frame positions 0, 1, ... as the timestamps of the estimate and of the ground truth.
void IndexStamps(BenchmarkSequence* s) {
  s->frame_stamps.resize(s->frames.size());
  for (size_t i = 0; i < s->frames.size(); ++i) s->frame_stamps[i] = static_cast<double>(i);
  s->ground_truth.timestamps_s = s->frame_stamps;
}

void RequireFile(const fs::path& file, const std::string& what) {
  SCAL3R_THROW_CHECK(fs::is_regular_file(file)) << file.string() << ": " << what << " not found";
}

void RequireCount(const fs::path& gt, size_t poses, const fs::path& frames_dir, size_t frames) {
  SCAL3R_THROW_CHECK(poses == frames) << gt.string() << ": " << poses << " ground-truth poses for " << frames
                                      << " frames in " << frames_dir.string();
}

// Sub-folders of root (names) that hold `child`, sorted.
std::vector<std::string> FoldersWith(const fs::path& root, const fs::path& child) {
  std::vector<std::string> names;
  for (const auto& entry : fs::directory_iterator(root)) {
    if (entry.is_directory() && fs::exists(entry.path() / child)) names.push_back(entry.path().filename().string());
  }
  std::sort(names.begin(), names.end());
  return names;
}

void MeanCentre(Trajectory* t) {
  if (t->empty()) return;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < t->size(); ++i) mean += t->position(i);
  mean /= static_cast<double>(t->size());
  for (Eigen::Matrix4d& m : t->world_from_cam) m.topRightCorner<3, 1>() -= mean;
}

// Rows of whitespace-separated numbers (strtod: "inf", "-inf" and "nan" read as such).
std::vector<std::vector<double>> ReadNumberRows(const fs::path& path) {
  std::ifstream in(path);
  SCAL3R_THROW_CHECK(in.good()) << path.string() << ": cannot open";
  std::vector<std::vector<double>> rows;
  std::string line;
  int number = 0;
  while (std::getline(in, line)) {
    ++number;
    std::istringstream words(line);
    std::vector<double> row;
    std::string word;
    while (words >> word) {
      char* end = nullptr;
      const double v = std::strtod(word.c_str(), &end);
      SCAL3R_THROW_CHECK(end != word.c_str() && *end == '\0')
          << path.string() << ":" << number << ": not a number: '" << word << "'";
      row.push_back(v);
    }
    if (!row.empty()) rows.push_back(std::move(row));
  }
  return rows;
}

Eigen::Matrix4d RowMajorPose(const std::vector<double>& v, const fs::path& path, size_t row) {
  SCAL3R_THROW_CHECK(v.size() == 12 || v.size() == 16)
      << path.string() << ": row " << row + 1 << " has " << v.size() << " numbers (12 or 16 expected)";
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  for (int r = 0; r < (v.size() == 16 ? 4 : 3); ++r) {
    for (int c = 0; c < 4; ++c) m(r, c) = v[static_cast<size_t>(4 * r + c)];
  }
  return m;
}

// The stride and frame limit applied to a sequence's frames and the matching ground truth.
void Subsample(const BenchmarkSequenceOptions& o, BenchmarkSequence* s) {
  if (o.stride == 1 && o.max_frames == 0) return;
  std::vector<size_t> keep;
  for (size_t i = 0; i < s->frames.size(); i += static_cast<size_t>(o.stride)) {
    keep.push_back(i);
    if (o.max_frames > 0 && static_cast<int>(keep.size()) >= o.max_frames) break;
  }
  auto pick = [&](auto* v) {
    if (v->empty()) return;
    std::remove_reference_t<decltype(*v)> out;
    for (const size_t i : keep) out.push_back((*v)[i]);
    *v = std::move(out);
  };
  pick(&s->frames);
  pick(&s->frame_stamps);
  pick(&s->depths);
  s->ground_truth = s->ground_truth.Subset(keep);
}

BenchmarkSequence LoadKitti(const fs::path& root, const std::string& name) {
  BenchmarkSequence s;
  s.name = name;
  const fs::path images = root / "sequences" / name / "image_2";
  s.frames = ListFrames(images, "KITTI image folder (sequences/" + name + "/image_2)", {".png"});
  const fs::path gt = root / "poses" / (name + ".txt");
  RequireFile(gt, "KITTI ground truth (poses/" + name + ".txt)");
  s.ground_truth = ReadKittiTrajectory(gt);
  RequireCount(gt, s.ground_truth.size(), images, s.frames.size());
  IndexStamps(&s);
  return s;
}

BenchmarkSequence LoadVkitti(const fs::path& root, const std::string& name) {
  BenchmarkSequence s;
  s.name = name;
  const fs::path dir = root / name / "clone" / "Camera_0";
  s.frames = ListFrames(dir, "vKITTI 2 camera folder (" + name + "/clone/Camera_0)", {"_rgb.jpg"});
  for (const fs::path& f : s.frames) {
    const std::string file = f.filename().string();
    const fs::path cam = dir / (file.substr(0, file.size() - std::string("_rgb.jpg").size()) + "_cam.npz");
    RequireFile(cam, "vKITTI 2 ground truth of " + file);
    const auto arrays = ReadNpz(cam);
    const auto pose = arrays.find("camera_pose");
    SCAL3R_THROW_CHECK(pose != arrays.end()) << cam.string() << ": no array 'camera_pose'";
    SCAL3R_THROW_CHECK(pose->second.values.size() == 16) << cam.string() << ": camera_pose is not 4x4";
    Eigen::Matrix4d m;
    for (int r = 0; r < 4; ++r) {
      for (int c = 0; c < 4; ++c) m(r, c) = pose->second.values[static_cast<size_t>(4 * r + c)];
    }
    SCAL3R_THROW_CHECK(m.allFinite()) << cam.string() << ": camera_pose is not finite";
    s.ground_truth.world_from_cam.push_back(m);
  }
  MeanCentre(&s.ground_truth);
  IndexStamps(&s);
  return s;
}

BenchmarkSequence LoadSintel(const fs::path& root, const std::string& name) {
  BenchmarkSequence s;
  s.name = name;
  const fs::path images = root / "training" / "final" / name;
  s.frames = ListFrames(images, "Sintel frames (training/final/" + name + ")", {".png"});
  const fs::path cams = root / "training" / "camdata_left" / name;
  RequireFolder(cams, "Sintel ground truth (training/camdata_left/" + name + ")");
  const std::vector<fs::path> files = ListFiles(cams, {".cam"});
  RequireCount(cams, files.size(), images, s.frames.size());
  for (const fs::path& f : files) s.ground_truth.world_from_cam.push_back(ReadSintelCam(f));
  MeanCentre(&s.ground_truth);
  IndexStamps(&s);
  return s;
}

BenchmarkSequence LoadTum(const fs::path& root, const std::string& name) {
  BenchmarkSequence s;
  s.name = name;
  const fs::path images = root / name / "rgb_90";
  s.frames = ListFrames(images, "TUM frames (" + name + "/rgb_90)", kImageSuffixes);
  const fs::path gt = root / name / "groundtruth_90.txt";
  RequireFile(gt, "TUM ground truth (" + name + "/groundtruth_90.txt)");
  s.ground_truth = ReadTumTrajectory(gt);
  RequireCount(gt, s.ground_truth.size(), images, s.frames.size());
  for (const fs::path& f : s.frames) {
    const std::string stem = f.stem().string();
    char* end = nullptr;
    const double t = std::strtod(stem.c_str(), &end);
    SCAL3R_THROW_CHECK(end != stem.c_str() && *end == '\0' && std::isfinite(t))
        << f.string() << ": a TUM frame is named by its timestamp (got '" << stem << "')";
    s.frame_stamps.push_back(t);
  }
  return s;
}

BenchmarkSequence LoadScannet(const fs::path& root, const std::string& name) {
  BenchmarkSequence s;
  s.name = name;
  const fs::path images = root / name / "color_90";
  const std::vector<fs::path> frames = ListFrames(images, "ScanNet frames (" + name + "/color_90)", kImageSuffixes);
  const fs::path gt = root / name / "pose_90.txt";
  RequireFile(gt, "ScanNet ground truth (" + name + "/pose_90.txt)");
  const auto rows = ReadNumberRows(gt);
  RequireCount(gt, rows.size(), images, frames.size());
  for (size_t i = 0; i < rows.size(); ++i) {
    // The reference drops a frame whose ground-truth line holds an inf; NaN is malformed.
    const bool has_inf = std::any_of(rows[i].begin(), rows[i].end(), [](double v) { return std::isinf(v); });
    const Eigen::Matrix4d m = RowMajorPose(rows[i], gt, i);
    if (has_inf) continue;
    SCAL3R_THROW_CHECK(m.allFinite()) << gt.string() << ": row " << i + 1 << " is not finite";
    s.frames.push_back(frames[i]);
    s.ground_truth.world_from_cam.push_back(m);
    s.ground_truth.timestamps_s.push_back(static_cast<double>(i));
  }
  SCAL3R_THROW_CHECK(!s.frames.empty()) << gt.string() << ": every pose holds an inf";
  // The estimate's stamps are the positions 0, 1, ...; the ground truth keeps the surviving rows'.
  const std::vector<double> rows_kept = s.ground_truth.timestamps_s;
  IndexStamps(&s);
  s.ground_truth.timestamps_s = rows_kept;
  return s;
}

// "sequence3" -> "seq-03" (the digits of the line, zero-padded to two).
std::string SevenScenesSequenceFolder(const std::string& line, const fs::path& split) {
  std::string digits;
  for (const char c : line) {
    if (std::isdigit(static_cast<unsigned char>(c))) digits.push_back(c);
  }
  SCAL3R_THROW_CHECK(!digits.empty()) << split.string() << ": no sequence number in '" << line << "'";
  while (digits.size() < 2) digits.insert(digits.begin(), '0');
  return "seq-" + digits;
}

BenchmarkSequence LoadSevenScenes(const fs::path& root, const std::string& name) {
  BenchmarkSequence s;
  s.name = name;
  const fs::path dir = root / name;
  const std::vector<fs::path> all = ListFrames(dir, "7-Scenes sequence (" + name + ")", {".color.png"});
  for (const fs::path& f : all) {
    const std::string file = f.filename().string();
    const std::string stem = file.substr(0, file.size() - std::string(".color.png").size());
    const fs::path depth = dir / (stem + ".depth.proj.png");
    const fs::path pose = dir / (stem + ".pose.txt");
    RequireFile(depth, "7-Scenes registered depth of " + file);
    RequireFile(pose, "7-Scenes pose of " + file);
    const auto rows = ReadNumberRows(pose);
    std::vector<double> v;
    for (const auto& r : rows) v.insert(v.end(), r.begin(), r.end());
    SCAL3R_THROW_CHECK(v.size() == 16) << pose.string() << ": " << v.size() << " numbers (a 4x4 matrix expected)";
    const Eigen::Matrix4d m = RowMajorPose(v, pose, 0);
    SCAL3R_THROW_CHECK(m.allFinite()) << pose.string() << ": the pose is not finite";
    s.frames.push_back(f);
    s.depths.push_back(depth);
    s.ground_truth.world_from_cam.push_back(m);
  }
  IndexStamps(&s);
  s.depth_intrinsics << 525.0, 0.0, 320.0, 0.0, 525.0, 240.0, 0.0, 0.0, 1.0;
  // An intrinsics.txt beside the frames ("fx fy cx cy width height", as `scal3r synth` writes it)
  // replaces them.
  const fs::path intrinsics = dir / "intrinsics.txt";
  if (fs::exists(intrinsics)) {
    const auto rows = ReadNumberRows(intrinsics);
    SCAL3R_THROW_CHECK(rows.size() == 1 && rows[0].size() == 6 && rows[0][0] > 0 && rows[0][1] > 0)
        << intrinsics.string() << ": expected one line 'fx fy cx cy width height'";
    s.depth_intrinsics << rows[0][0], 0.0, rows[0][2], 0.0, rows[0][1], rows[0][3], 0.0, 0.0, 1.0;
  }
  return s;
}

}  // namespace

BenchmarkDataset BenchmarkDatasetFromString(const std::string& name) {
  if (name == "kitti") return BenchmarkDataset::kKitti;
  if (name == "vkitti") return BenchmarkDataset::kVkitti;
  if (name == "sintel") return BenchmarkDataset::kSintel;
  if (name == "tum") return BenchmarkDataset::kTum;
  if (name == "scannet") return BenchmarkDataset::kScannet;
  if (name == "7scenes") return BenchmarkDataset::kSevenScenes;
  SCAL3R_THROW() << "unknown dataset '" << name << "' (kitti, vkitti, sintel, tum, scannet, 7scenes)";
}

std::string ToString(BenchmarkDataset dataset) {
  switch (dataset) {
    case BenchmarkDataset::kKitti: return "kitti";
    case BenchmarkDataset::kVkitti: return "vkitti";
    case BenchmarkDataset::kSintel: return "sintel";
    case BenchmarkDataset::kTum: return "tum";
    case BenchmarkDataset::kScannet: return "scannet";
    case BenchmarkDataset::kSevenScenes: return "7scenes";
  }
  return "?";
}

bool BenchmarkSequenceOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(stride, 1);
  SCAL3R_CHECK_OPTION_GE(max_frames, 0);
  return true;
}

std::vector<std::string> ListBenchmarkSequences(BenchmarkDataset dataset, const fs::path& root) {
  SCAL3R_THROW_CHECK(fs::is_directory(root)) << root.string() << ": dataset root not found";
  std::vector<std::string> names;
  std::string layout;
  switch (dataset) {
    case BenchmarkDataset::kKitti:
      layout = "sequences/00..10/image_2";
      for (int i = 0; i <= 10; ++i) {
        char name[8];
        std::snprintf(name, sizeof(name), "%02d", i);
        if (fs::is_directory(root / "sequences" / name / "image_2")) names.push_back(name);
      }
      break;
    case BenchmarkDataset::kVkitti:
      layout = "Scene*/clone/Camera_0";
      for (const std::string& n : FoldersWith(root, fs::path("clone") / "Camera_0")) {
        if (StartsWith(n, "Scene")) names.push_back(n);
      }
      break;
    case BenchmarkDataset::kSintel:
      layout = "training/final/<sequence> for alley_2 .. temple_3";
      for (const char* n : kSintelSequences) {
        if (fs::is_directory(root / "training" / "final" / n)) names.push_back(n);
      }
      break;
    case BenchmarkDataset::kTum:
      layout = "<sequence>/rgb_90";
      names = FoldersWith(root, "rgb_90");
      break;
    case BenchmarkDataset::kScannet:
      layout = "<sequence>/color_90";
      names = FoldersWith(root, "color_90");
      break;
    case BenchmarkDataset::kSevenScenes:
      layout = "<scene>/TestSplit.txt";
      for (const std::string& scene : FoldersWith(root, "TestSplit.txt")) {
        const fs::path split = root / scene / "TestSplit.txt";
        std::istringstream lines(ReadFileToString(split));
        std::string line;
        while (std::getline(lines, line)) {
          while (!line.empty() && std::isspace(static_cast<unsigned char>(line.back()))) line.pop_back();
          if (line.empty()) continue;
          names.push_back(scene + "/" + SevenScenesSequenceFolder(line, split));
        }
      }
      break;
  }
  SCAL3R_THROW_CHECK(!names.empty()) << root.string() << ": no " << ToString(dataset) << " sequence (" << layout << ")";
  return names;
}

BenchmarkSequence LoadBenchmarkSequence(BenchmarkDataset dataset, const fs::path& root, const std::string& name,
                                        const BenchmarkSequenceOptions& options) {
  SCAL3R_THROW_CHECK(options.Check()) << "invalid BenchmarkSequenceOptions";
  SCAL3R_THROW_CHECK(fs::is_directory(root)) << root.string() << ": dataset root not found";
  BenchmarkSequence s;
  switch (dataset) {
    case BenchmarkDataset::kKitti: s = LoadKitti(root, name); break;
    case BenchmarkDataset::kVkitti: s = LoadVkitti(root, name); break;
    case BenchmarkDataset::kSintel: s = LoadSintel(root, name); break;
    case BenchmarkDataset::kTum: s = LoadTum(root, name); break;
    case BenchmarkDataset::kScannet: s = LoadScannet(root, name); break;
    case BenchmarkDataset::kSevenScenes: s = LoadSevenScenes(root, name); break;
  }
  Subsample(options, &s);
  return s;
}

Eigen::Matrix4d ReadSintelCam(const fs::path& path, Eigen::Matrix3d* intrinsics) {
  const std::string bytes = ReadFileToString(path);
  constexpr size_t kSize = 4 + 9 * 8 + 12 * 8;
  SCAL3R_THROW_CHECK(bytes.size() == kSize) << path.string() << ": " << bytes.size() << " bytes, a Sintel .cam has "
                                            << kSize;
  float tag = 0.0f;
  std::memcpy(&tag, bytes.data(), 4);
  SCAL3R_THROW_CHECK(tag == 202021.25f) << path.string() << ": not a Sintel .cam file (tag " << tag << ")";
  double m[9], n[12];
  std::memcpy(m, bytes.data() + 4, sizeof(m));
  std::memcpy(n, bytes.data() + 4 + sizeof(m), sizeof(n));
  Eigen::Matrix4d cam_from_world = Eigen::Matrix4d::Identity();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 4; ++c) cam_from_world(r, c) = n[4 * r + c];
  }
  SCAL3R_THROW_CHECK(cam_from_world.allFinite()) << path.string() << ": the pose is not finite";
  if (intrinsics != nullptr) {
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) (*intrinsics)(r, c) = m[3 * r + c];
    }
  }
  const Eigen::Matrix3d rt = cam_from_world.topLeftCorner<3, 3>().transpose();
  Eigen::Matrix4d world_from_cam = Eigen::Matrix4d::Identity();
  world_from_cam.topLeftCorner<3, 3>() = rt;
  world_from_cam.topRightCorner<3, 1>() = -rt * cam_from_world.topRightCorner<3, 1>();
  return world_from_cam;
}

std::string FormatSintelCam(const Eigen::Matrix4d& world_from_cam, const Eigen::Matrix3d& intrinsics) {
  const Eigen::Matrix3d rt = world_from_cam.topLeftCorner<3, 3>().transpose();
  const Eigen::Vector3d t = -rt * world_from_cam.topRightCorner<3, 1>();
  std::string out(4 + 9 * 8 + 12 * 8, '\0');
  const float tag = 202021.25f;
  std::memcpy(out.data(), &tag, 4);
  double m[9], n[12];
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) {
      m[3 * r + c] = intrinsics(r, c);
      n[4 * r + c] = rt(r, c);
    }
    n[4 * r + 3] = t(r);
  }
  std::memcpy(out.data() + 4, m, sizeof(m));
  std::memcpy(out.data() + 4 + sizeof(m), n, sizeof(n));
  return out;
}

std::string FormatSevenScenesPose(const Eigen::Matrix4d& world_from_cam) {
  std::string text;
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) text += FormatDouble(world_from_cam(r, c)) + (c < 3 ? "\t" : "\n");
  }
  return text;
}

std::vector<float> ReadSevenScenesDepth(const fs::path& path, int* width, int* height) {
  const cv::Mat d = cv::imread(path.string(), cv::IMREAD_UNCHANGED);
  SCAL3R_THROW_CHECK(!d.empty()) << path.string() << ": cannot read the depth map";
  SCAL3R_THROW_CHECK(d.type() == CV_16UC1) << path.string() << ": a 7-Scenes depth map is a 16-bit single-channel PNG";
  *width = d.cols;
  *height = d.rows;
  std::vector<float> depth(static_cast<size_t>(d.rows) * d.cols);
  for (int y = 0; y < d.rows; ++y) {
    for (int x = 0; x < d.cols; ++x) {
      const uint16_t raw = d.at<uint16_t>(y, x);
      float z = raw == 65535 ? 0.0f : static_cast<float>(raw) / 1000.0f;
      // CUT3R's masking: > 10 m and < 1e-3 m become invalid.
      if (z > 10.0f || z < 1e-3f) z = 0.0f;
      depth[static_cast<size_t>(y) * d.cols + x] = z;
    }
  }
  return depth;
}

}  // namespace scal3r
