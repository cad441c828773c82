#include "scal3r/io/live_source.h"

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <exception>
#include <filesystem>
#include <mutex>
#include <thread>

#include <opencv2/videoio.hpp>

#include "scal3r/io/opencv_image.h"
#include "scal3r/util/interrupt.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

double UnixSeconds() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// What the capture thread and the source share; the thread holds it too, so that a source whose
// thread is still blocked in a read (a stalled stream after Ctrl-C) can go without waiting for it.
struct CaptureState {
  std::string input;
  FrameSourceOptions options;
  cv::VideoCapture capture;  // the capture thread's once it runs
  std::mutex mutex;
  std::condition_variable changed;
  std::deque<SourceFrame> queue;
  bool stop = false, ended = false;
  std::exception_ptr error;
  int64_t captured = 0, dropped = 0;
};

std::atomic<int64_t> running_captures{0};

void Capture(const std::shared_ptr<CaptureState>& s) {
  try {
    int64_t position = 0;
    cv::Mat bgr;
    while (true) {
      {
        std::lock_guard<std::mutex> lock(s->mutex);
        if (s->stop) break;
      }
      if (!s->capture.read(bgr) || bgr.empty()) {
        std::lock_guard<std::mutex> lock(s->mutex);
        // A source gone without waiting for this read (it detached the thread) wants no log line:
        // the process may be exiting.
        if (s->stop) break;
        spdlog::info("{}: the stream ended after {} frames (closed, or no frame for {} s)", s->input, position,
                     s->options.stream_timeout_s);
        break;
      }
      const int64_t index = position++;
      if (index % s->options.frame_interval != 0) continue;
      SourceFrame frame;
      frame.timestamp_s = UnixSeconds();
      frame.index = index;
      frame.name = "frame_" + std::to_string(index);
      frame.image = RgbImageFromBgr(bgr);
      std::unique_lock<std::mutex> lock(s->mutex);
      ++s->captured;
      if (static_cast<int>(s->queue.size()) >= s->options.queue_size) {
        if (s->options.drop_frames == "never") {
          s->changed.wait(lock, [&] { return s->stop || static_cast<int>(s->queue.size()) < s->options.queue_size; });
          if (s->stop) break;
        } else if (s->options.drop_frames == "oldest") {
          s->queue.pop_front();
          ++s->dropped;
        } else {  // newest
          ++s->dropped;
          continue;
        }
      }
      s->queue.push_back(std::move(frame));
      lock.unlock();
      s->changed.notify_all();
    }
  } catch (...) {
    std::lock_guard<std::mutex> lock(s->mutex);
    s->error = std::current_exception();
  }
  {
    std::lock_guard<std::mutex> lock(s->mutex);
    s->ended = true;
  }
  s->changed.notify_all();
}

class LiveSource : public FrameSource {
 public:
  LiveSource(const std::string& input, const FrameSourceOptions& o) : state_(std::make_shared<CaptureState>()) {
    state_->input = input;
    state_->options = o;
    const int timeout_ms = static_cast<int>(std::min(o.stream_timeout_s * 1000.0, 2.0e9));
    const std::vector<int> params = {cv::CAP_PROP_OPEN_TIMEOUT_MSEC, timeout_ms, cv::CAP_PROP_READ_TIMEOUT_MSEC,
                                     timeout_ms};
    cv::VideoCapture& capture = state_->capture;
    if (input.rfind("cam:", 0) == 0 || input.rfind("/dev/", 0) == 0) {
      std::string device = input;
      if (input.rfind("cam:", 0) == 0) {
        const std::string n = input.substr(4);
        SCAL3R_THROW_CHECK(!n.empty() && n.find_first_not_of("0123456789") == std::string::npos)
            << input << ": a camera is cam:N with N the index of /dev/videoN";
        device = "/dev/video" + n;
      }
      SCAL3R_THROW_CHECK(std::filesystem::exists(device)) << input << ": no such camera (" << device << " does not exist)";
      // (OpenCV's V4L2 backend takes no open parameters: it refuses the timeouts and the open would
      // fail; its own select timeout is 10 s, OPENCV_VIDEOIO_V4L_SELECT_TIMEOUT.)
      SCAL3R_THROW_CHECK(capture.open(device, cv::CAP_V4L2))
          << input << ": cannot open the camera (" << device << " is busy, not a video capture device, or not readable)";
    } else {
      SCAL3R_THROW_CHECK(capture.open(input, cv::CAP_FFMPEG, params))
          << input << ": cannot open the stream with OpenCV's FFmpeg backend (refused, no answer within "
          << o.stream_timeout_s << " s, or not a video stream)";
    }
    spdlog::info("{}: live input ({} backend), queue of {}, drop frames: {}", input, capture.getBackendName(),
                 o.queue_size, o.drop_frames);
  }

  ~LiveSource() override {
    if (!thread_.joinable()) return;  // never read
    std::unique_lock<std::mutex> lock(state_->mutex);
    state_->stop = true;
    state_->changed.notify_all();
    // A read in progress returns with the camera's next frame, or within the stream timeout on a
    // stalled stream: that one is not waited for (the thread ends on its own, or with the process).
    const bool ended = state_->changed.wait_for(lock, std::chrono::seconds(1), [&] { return state_->ended; });
    lock.unlock();
    if (ended) {
      thread_.join();
    } else {
      thread_.detach();
    }
  }

  std::optional<SourceFrame> Next() override {
    // Capture starts with the first request (frames that arrive while the model loads are not
    // queued, dropped or counted).
    if (!thread_.joinable()) {
      ++running_captures;
      thread_ = std::thread([state = state_]() mutable {
        Capture(state);
        state.reset();  // the camera or stream closes here when the source is gone
        --running_captures;
      });
    }
    const FrameSourceOptions& o = state_->options;
    if (o.max_frames > 0 && returned_ >= o.max_frames) return std::nullopt;
    std::unique_lock<std::mutex> lock(state_->mutex);
    while (state_->queue.empty()) {
      if (state_->error) std::rethrow_exception(state_->error);
      if (state_->ended || InterruptRequested()) return std::nullopt;
      state_->changed.wait_for(lock, std::chrono::milliseconds(100));
    }
    SourceFrame frame = std::move(state_->queue.front());
    state_->queue.pop_front();
    lock.unlock();
    state_->changed.notify_all();  // a "never" capture waits for room
    ++returned_;
    return frame;
  }

  int64_t size_hint() const override { return 0; }
  int64_t Skip(int64_t) override { return 0; }  // the frames are new

  FrameSourceStats stats() const override {
    std::lock_guard<std::mutex> lock(state_->mutex);
    FrameSourceStats s;
    s.live = true;
    s.captured = state_->captured;
    s.dropped = state_->dropped;
    return s;
  }

 private:
  std::shared_ptr<CaptureState> state_;
  std::thread thread_;
  int64_t returned_ = 0;  // the consumer's
};

}  // namespace

int64_t RunningLiveCaptures() { return running_captures.load(); }

std::unique_ptr<FrameSource> OpenLiveSource(const std::string& input, const FrameSourceOptions& options) {
  SCAL3R_THROW_CHECK(options.Check()) << "invalid FrameSourceOptions";
  SCAL3R_THROW_CHECK(IsLiveInput(input)) << input << ": not a camera (cam:N, /dev/videoN) or stream URL";
  return std::make_unique<LiveSource>(input, options);
}

}  // namespace scal3r
