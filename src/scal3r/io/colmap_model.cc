#include "scal3r/io/colmap_model.h"

#include <cstring>
#include <fstream>
#include <limits>
#include <sstream>

#include "scal3r/io/trajectory_io.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

constexpr uint64_t kInvalidPoint3D = std::numeric_limits<uint64_t>::max();

template <typename T>
void Put(std::ostream& out, T value) {
  out.write(reinterpret_cast<const char*>(&value), sizeof(T));  // little-endian hosts only (x86, arm64)
}

class BinaryReader {
 public:
  explicit BinaryReader(const std::filesystem::path& path) : path_(path), data_(ReadFileToString(path)) {}
  template <typename T>
  T Get() {
    SCAL3R_THROW_CHECK(pos_ + sizeof(T) <= data_.size())
        << path_.string() << ": truncated at byte " << pos_ << " (file of " << data_.size() << " bytes)";
    T value;
    std::memcpy(&value, data_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return value;
  }
  std::string GetString() {
    const size_t end = data_.find('\0', pos_);
    SCAL3R_THROW_CHECK(end != std::string::npos) << path_.string() << ": unterminated name at byte " << pos_;
    std::string s = data_.substr(pos_, end - pos_);
    pos_ = end + 1;
    return s;
  }
  // A count that cannot exceed what is left of the file (each element >= `min_bytes`).
  uint64_t GetCount(size_t min_bytes) {
    const uint64_t n = Get<uint64_t>();
    SCAL3R_THROW_CHECK(n <= (data_.size() - pos_) / std::max<size_t>(min_bytes, 1))
        << path_.string() << ": count " << n << " at byte " << pos_ - 8 << " exceeds the file";
    return n;
  }
  void ExpectEnd() const {
    SCAL3R_THROW_CHECK(pos_ == data_.size())
        << path_.string() << ": " << data_.size() - pos_ << " trailing bytes after the model";
  }

 private:
  std::filesystem::path path_;
  std::string data_;
  size_t pos_ = 0;
};

// Data lines of a COLMAP text file: comments and blank lines skipped, except that images.txt's
// second line of an image may be blank (`keep_blank_after_data`).
std::vector<std::pair<int, std::string>> ReadTextLines(const std::filesystem::path& path) {
  std::ifstream in(path);
  SCAL3R_THROW_CHECK(in.good()) << path.string() << ": cannot open";
  std::vector<std::pair<int, std::string>> lines;
  std::string line;
  int number = 0;
  while (std::getline(in, line)) {
    ++number;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    lines.emplace_back(number, line);
  }
  return lines;
}

bool IsSkippable(const std::string& line) {
  const size_t first = line.find_first_not_of(" \t");
  return first == std::string::npos || line[first] == '#';
}

void CheckCamera(const ColmapCamera& c, const std::string& where) {
  SCAL3R_THROW_CHECK(c.params.size() == ColmapCameraParamCount(c.model))
      << where << ": camera " << c.id << " (" << c.model << ") has " << c.params.size() << " parameters, expected "
      << ColmapCameraParamCount(c.model);
}

}  // namespace

int ColmapCameraModelId(const std::string& model) {
  if (model == "PINHOLE") return 1;
  if (model == "OPENCV") return 4;
  SCAL3R_THROW_CHECK(false) << "unsupported COLMAP camera model '" << model << "' (PINHOLE, OPENCV)";
  return -1;
}

size_t ColmapCameraParamCount(const std::string& model) {
  return ColmapCameraModelId(model) == 1 ? 4 : 8;
}

void WriteColmapText(const ColmapModel& model, const std::filesystem::path& dir) {
  std::filesystem::create_directories(dir);
  WriteFileAtomically(dir / "cameras.txt", [&](std::ostream& out) {
    out << "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
        << "# Number of cameras: " << model.cameras.size() << "\n";
    for (const auto& [id, c] : model.cameras) {
      CheckCamera(c, (dir / "cameras.txt").string());
      out << id << " " << c.model << " " << c.width << " " << c.height;
      for (const double p : c.params) out << " " << FormatDouble(p);
      out << "\n";
    }
  });
  size_t observations = 0;
  for (const auto& [id, im] : model.images) observations += im.points2d.size();
  WriteFileAtomically(dir / "images.txt", [&](std::ostream& out) {
    out << "# Image list with two lines of data per image:\n"
        << "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n#   POINTS2D[] as (X, Y, POINT3D_ID)\n"
        << "# Number of images: " << model.images.size() << ", mean observations per image: "
        << (model.images.empty() ? 0.0 : static_cast<double>(observations) / model.images.size()) << "\n";
    for (const auto& [id, im] : model.images) {
      out << id;
      for (int i = 0; i < 4; ++i) out << " " << FormatDouble(im.qvec[i]);
      for (int i = 0; i < 3; ++i) out << " " << FormatDouble(im.tvec[i]);
      out << " " << im.camera_id << " " << im.name << "\n";
      for (size_t k = 0; k < im.points2d.size(); ++k) {
        if (k > 0) out << " ";
        out << FormatDouble(im.points2d[k].x()) << " " << FormatDouble(im.points2d[k].y()) << " "
            << im.point3d_ids[k];
      }
      out << "\n";
    }
  });
  size_t track_length = 0;
  for (const auto& [id, p] : model.points) track_length += p.track.size();
  WriteFileAtomically(dir / "points3D.txt", [&](std::ostream& out) {
    out << "# 3D point list with one line of data per point:\n"
        << "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
        << "# Number of points: " << model.points.size() << ", mean track length: "
        << (model.points.empty() ? 0.0 : static_cast<double>(track_length) / model.points.size()) << "\n";
    for (const auto& [id, p] : model.points) {
      out << id << " " << FormatDouble(p.xyz.x()) << " " << FormatDouble(p.xyz.y()) << " " << FormatDouble(p.xyz.z())
          << " " << int(p.r) << " " << int(p.g) << " " << int(p.b) << " " << FormatDouble(p.error);
      for (const ColmapTrackElement& t : p.track) out << " " << t.image_id << " " << t.point2d_idx;
      out << "\n";
    }
  });
}

void WriteColmapBinary(const ColmapModel& model, const std::filesystem::path& dir) {
  std::filesystem::create_directories(dir);
  WriteFileAtomically(dir / "cameras.bin", [&](std::ostream& out) {
    Put<uint64_t>(out, model.cameras.size());
    for (const auto& [id, c] : model.cameras) {
      CheckCamera(c, (dir / "cameras.bin").string());
      Put<uint32_t>(out, id);
      Put<int32_t>(out, ColmapCameraModelId(c.model));
      Put<uint64_t>(out, c.width);
      Put<uint64_t>(out, c.height);
      for (const double p : c.params) Put<double>(out, p);
    }
  });
  WriteFileAtomically(dir / "images.bin", [&](std::ostream& out) {
    Put<uint64_t>(out, model.images.size());
    for (const auto& [id, im] : model.images) {
      Put<uint32_t>(out, id);
      for (int i = 0; i < 4; ++i) Put<double>(out, im.qvec[i]);
      for (int i = 0; i < 3; ++i) Put<double>(out, im.tvec[i]);
      Put<uint32_t>(out, im.camera_id);
      out.write(im.name.c_str(), static_cast<std::streamsize>(im.name.size() + 1));
      Put<uint64_t>(out, im.points2d.size());
      for (size_t k = 0; k < im.points2d.size(); ++k) {
        Put<double>(out, im.points2d[k].x());
        Put<double>(out, im.points2d[k].y());
        Put<uint64_t>(out, im.point3d_ids[k] < 0 ? kInvalidPoint3D : static_cast<uint64_t>(im.point3d_ids[k]));
      }
    }
  });
  WriteFileAtomically(dir / "points3D.bin", [&](std::ostream& out) {
    Put<uint64_t>(out, model.points.size());
    for (const auto& [id, p] : model.points) {
      Put<uint64_t>(out, id);
      for (int i = 0; i < 3; ++i) Put<double>(out, p.xyz[i]);
      Put<uint8_t>(out, p.r);
      Put<uint8_t>(out, p.g);
      Put<uint8_t>(out, p.b);
      Put<double>(out, p.error);
      Put<uint64_t>(out, p.track.size());
      for (const ColmapTrackElement& t : p.track) {
        Put<uint32_t>(out, t.image_id);
        Put<uint32_t>(out, t.point2d_idx);
      }
    }
  });
}

ColmapModel ReadColmapBinary(const std::filesystem::path& dir) {
  ColmapModel model;
  {
    BinaryReader in(dir / "cameras.bin");
    const uint64_t n = in.GetCount(24);
    for (uint64_t i = 0; i < n; ++i) {
      ColmapCamera c;
      c.id = in.Get<uint32_t>();
      const int32_t model_id = in.Get<int32_t>();
      SCAL3R_THROW_CHECK(model_id == 1 || model_id == 4)
          << (dir / "cameras.bin").string() << ": camera " << c.id << " has unsupported model id " << model_id;
      c.model = model_id == 1 ? "PINHOLE" : "OPENCV";
      c.width = in.Get<uint64_t>();
      c.height = in.Get<uint64_t>();
      for (size_t k = 0; k < ColmapCameraParamCount(c.model); ++k) c.params.push_back(in.Get<double>());
      model.cameras[c.id] = c;
    }
    in.ExpectEnd();
  }
  {
    BinaryReader in(dir / "images.bin");
    const uint64_t n = in.GetCount(69);
    for (uint64_t i = 0; i < n; ++i) {
      ColmapImage im;
      im.id = in.Get<uint32_t>();
      for (int k = 0; k < 4; ++k) im.qvec[k] = in.Get<double>();
      for (int k = 0; k < 3; ++k) im.tvec[k] = in.Get<double>();
      im.camera_id = in.Get<uint32_t>();
      im.name = in.GetString();
      const uint64_t m = in.GetCount(24);
      for (uint64_t k = 0; k < m; ++k) {
        const double x = in.Get<double>(), y = in.Get<double>();
        const uint64_t p = in.Get<uint64_t>();
        im.points2d.emplace_back(x, y);
        im.point3d_ids.push_back(p == kInvalidPoint3D ? -1 : static_cast<int64_t>(p));
      }
      model.images[im.id] = im;
    }
    in.ExpectEnd();
  }
  {
    BinaryReader in(dir / "points3D.bin");
    const uint64_t n = in.GetCount(51);
    for (uint64_t i = 0; i < n; ++i) {
      ColmapPoint3D p;
      p.id = in.Get<uint64_t>();
      for (int k = 0; k < 3; ++k) p.xyz[k] = in.Get<double>();
      p.r = in.Get<uint8_t>();
      p.g = in.Get<uint8_t>();
      p.b = in.Get<uint8_t>();
      p.error = in.Get<double>();
      const uint64_t m = in.GetCount(8);
      for (uint64_t k = 0; k < m; ++k) {
        ColmapTrackElement t;
        t.image_id = in.Get<uint32_t>();
        t.point2d_idx = in.Get<uint32_t>();
        p.track.push_back(t);
      }
      model.points[p.id] = p;
    }
    in.ExpectEnd();
  }
  return model;
}

ColmapModel ReadColmapText(const std::filesystem::path& dir) {
  ColmapModel model;
  auto fail_at = [](const std::filesystem::path& path, int line) {
    return path.string() + ":" + std::to_string(line);
  };
  {
    const auto path = dir / "cameras.txt";
    for (const auto& [number, line] : ReadTextLines(path)) {
      if (IsSkippable(line)) continue;
      std::istringstream s(line);
      ColmapCamera c;
      SCAL3R_THROW_CHECK(static_cast<bool>(s >> c.id >> c.model >> c.width >> c.height))
          << fail_at(path, number) << ": expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]";
      double p = 0;
      while (s >> p) c.params.push_back(p);
      SCAL3R_THROW_CHECK(s.eof()) << fail_at(path, number) << ": a parameter is not a number";
      CheckCamera(c, fail_at(path, number));
      model.cameras[c.id] = c;
    }
  }
  {
    const auto path = dir / "images.txt";
    const auto lines = ReadTextLines(path);
    for (size_t i = 0; i < lines.size(); ++i) {
      if (IsSkippable(lines[i].second)) continue;
      std::istringstream s(lines[i].second);
      ColmapImage im;
      SCAL3R_THROW_CHECK(static_cast<bool>(s >> im.id >> im.qvec[0] >> im.qvec[1] >> im.qvec[2] >> im.qvec[3] >>
                                           im.tvec[0] >> im.tvec[1] >> im.tvec[2] >> im.camera_id >> im.name))
          << fail_at(path, lines[i].first) << ": expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME";
      SCAL3R_THROW_CHECK(i + 1 < lines.size())
          << fail_at(path, lines[i].first) << ": image " << im.id << " lacks its POINTS2D line";
      ++i;
      std::istringstream p(lines[i].second);
      double x = 0, y = 0;
      int64_t id = 0;
      while (p >> x >> y >> id) {
        im.points2d.emplace_back(x, y);
        im.point3d_ids.push_back(id);
      }
      SCAL3R_THROW_CHECK(p.eof()) << fail_at(path, lines[i].first) << ": expected (X, Y, POINT3D_ID) triples";
      model.images[im.id] = im;
    }
  }
  {
    const auto path = dir / "points3D.txt";
    for (const auto& [number, line] : ReadTextLines(path)) {
      if (IsSkippable(line)) continue;
      std::istringstream s(line);
      ColmapPoint3D p;
      int r = 0, g = 0, b = 0;
      SCAL3R_THROW_CHECK(static_cast<bool>(s >> p.id >> p.xyz[0] >> p.xyz[1] >> p.xyz[2] >> r >> g >> b >> p.error))
          << fail_at(path, number) << ": expected POINT3D_ID X Y Z R G B ERROR TRACK[]";
      p.r = static_cast<uint8_t>(r);
      p.g = static_cast<uint8_t>(g);
      p.b = static_cast<uint8_t>(b);
      ColmapTrackElement t;
      while (s >> t.image_id >> t.point2d_idx) p.track.push_back(t);
      SCAL3R_THROW_CHECK(s.eof()) << fail_at(path, number) << ": expected (IMAGE_ID, POINT2D_IDX) pairs";
      model.points[p.id] = p;
    }
  }
  return model;
}

}  // namespace scal3r
