#include "scal3r/io/frame_source.h"

#include <algorithm>
#include <cctype>

#include <opencv2/videoio.hpp>

#include "scal3r/io/live_source.h"
#include "scal3r/io/opencv_image.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

bool IsImageFile(const std::filesystem::path& p) {
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  return ext == ".jpg" || ext == ".jpeg" || ext == ".png" || ext == ".bmp";
}

std::vector<std::filesystem::path> ListImages(const std::filesystem::path& dir) {
  std::vector<std::filesystem::path> all;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    if (entry.is_regular_file() && IsImageFile(entry.path())) all.push_back(entry.path());
  }
  std::sort(all.begin(), all.end(), [](const auto& a, const auto& b) { return a.filename() < b.filename(); });
  SCAL3R_THROW_CHECK(!all.empty()) << dir.string() << ": no images (jpg, jpeg, png, bmp) in the folder";
  return all;
}

// Image files in a given order (a folder's sorted listing, or a dataset's frame list).
class FolderSource : public FrameSource {
 public:
  FolderSource(const std::vector<std::filesystem::path>& all, const FrameSourceOptions& o) {
    for (size_t i = 0; i < all.size(); i += static_cast<size_t>(o.frame_interval)) {
      files_.push_back({all[i], static_cast<int64_t>(i)});
      if (o.max_frames > 0 && static_cast<int>(files_.size()) >= o.max_frames) break;
    }
  }
  std::optional<SourceFrame> Next() override {
    if (next_ >= files_.size()) return std::nullopt;
    const auto& [path, index] = files_[next_++];
    SourceFrame frame;
    frame.image = ReadImageRgb(path);
    frame.name = path.filename().string();
    frame.index = index;
    return frame;
  }
  int64_t size_hint() const override { return static_cast<int64_t>(files_.size()); }
  int64_t Skip(int64_t n) override {
    const size_t skipped = std::min(files_.size() - next_, static_cast<size_t>(std::max<int64_t>(n, 0)));
    next_ += skipped;
    return static_cast<int64_t>(skipped);
  }

 private:
  std::vector<std::pair<std::filesystem::path, int64_t>> files_;
  size_t next_ = 0;
};

class VideoSource : public FrameSource {
 public:
  VideoSource(const std::filesystem::path& path, const FrameSourceOptions& o) : options_(o), path_(path) {
    SCAL3R_THROW_CHECK(capture_.open(path.string())) << path.string() << ": cannot open the video";
    const double count = capture_.get(cv::CAP_PROP_FRAME_COUNT);
    if (count > 0) {
      hint_ = (static_cast<int64_t>(count) + o.frame_interval - 1) / o.frame_interval;
      if (o.max_frames > 0) hint_ = std::min<int64_t>(hint_, o.max_frames);
    }
  }
  std::optional<SourceFrame> Next() override {
    if (options_.max_frames > 0 && returned_ >= options_.max_frames) return std::nullopt;
    cv::Mat bgr;
    while (true) {
      if (!capture_.read(bgr) || bgr.empty()) return std::nullopt;
      const int64_t index = position_++;
      if (index % options_.frame_interval != 0) continue;
      SourceFrame frame;
      frame.index = index;
      frame.name = "frame_" + std::to_string(index);
      frame.image = RgbImageFromBgr(bgr);
      ++returned_;
      return frame;
    }
  }
  int64_t size_hint() const override { return hint_; }
  int64_t Skip(int64_t n) override {
    int64_t skipped = 0;
    while (skipped < n && (options_.max_frames == 0 || returned_ < options_.max_frames)) {
      if (!capture_.grab()) break;  // decoded, not converted
      if (position_++ % options_.frame_interval != 0) continue;
      ++returned_;
      ++skipped;
    }
    return skipped;
  }

 private:
  FrameSourceOptions options_;
  std::filesystem::path path_;
  cv::VideoCapture capture_;
  int64_t position_ = 0, returned_ = 0, hint_ = 0;
};

}  // namespace

int64_t FrameSource::Skip(int64_t n) {
  int64_t skipped = 0;
  while (skipped < n && Next()) ++skipped;
  return skipped;
}

bool FrameSourceOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(frame_interval, 1);
  SCAL3R_CHECK_OPTION_GE(max_frames, 0);
  SCAL3R_CHECK_OPTION_GE(queue_size, 1);
  SCAL3R_CHECK_OPTION_GT(stream_timeout_s, 0.0);
  if (drop_frames != "oldest" && drop_frames != "newest" && drop_frames != "never") {
    spdlog::error("invalid option: drop_frames is oldest, newest or never (got '{}')", drop_frames);
    return false;
  }
  return true;
}

bool IsLiveInput(const std::string& input) {
  if (input.rfind("cam:", 0) == 0 || input.rfind("/dev/video", 0) == 0) return true;
  // scheme://... with a scheme of letters, digits, + - . (RFC 3986), e.g. rtsp, http, https, udp.
  const size_t colon = input.find("://");
  if (colon == std::string::npos || colon == 0 || !std::isalpha(static_cast<unsigned char>(input[0]))) return false;
  for (size_t i = 0; i < colon; ++i) {
    const unsigned char c = static_cast<unsigned char>(input[i]);
    if (!std::isalnum(c) && c != '+' && c != '-' && c != '.') return false;
  }
  return true;
}

std::unique_ptr<FrameSource> FrameSource::Open(const std::filesystem::path& path, const FrameSourceOptions& options) {
  SCAL3R_THROW_CHECK(options.Check()) << "invalid FrameSourceOptions";
  if (IsLiveInput(path.string())) return OpenLiveSource(path.string(), options);
  SCAL3R_THROW_CHECK(std::filesystem::exists(path)) << path.string() << ": no such file or folder";
  if (std::filesystem::is_directory(path)) return std::make_unique<FolderSource>(ListImages(path), options);
  return std::make_unique<VideoSource>(path, options);
}

std::unique_ptr<FrameSource> FrameSource::FromFiles(const std::vector<std::filesystem::path>& files,
                                                    const FrameSourceOptions& options) {
  SCAL3R_THROW_CHECK(options.Check()) << "invalid FrameSourceOptions";
  SCAL3R_THROW_CHECK(!files.empty()) << "no input frames";
  for (const auto& f : files) SCAL3R_THROW_CHECK(std::filesystem::is_regular_file(f)) << f.string() << ": no such frame";
  return std::make_unique<FolderSource>(files, options);
}

}  // namespace scal3r
