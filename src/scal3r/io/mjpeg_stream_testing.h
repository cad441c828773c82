// Tests: an HTTP MJPEG stream (multipart/x-mixed-replace, as IP cameras serve it) on 127.0.0.1,
// paced at a frame rate, for live-input tests without a camera (io/live_source.h).
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <string>
#include <thread>
#include <vector>

#include <httplib.h>
#include <opencv2/imgcodecs.hpp>

namespace scal3r {
namespace testing {

class MjpegTestServer {
 public:
  // After the frames: close the stream (kEnd), serve them again and again until destroyed (kLoop),
  // or keep the connection open without sending anything (kStall).
  enum class Mode { kEnd, kLoop, kStall };

  MjpegTestServer(const std::vector<cv::Mat>& frames, double fps, Mode mode) : fps_(fps), mode_(mode) {
    for (const cv::Mat& f : frames) {
      std::vector<uint8_t> jpeg;
      cv::imencode(".jpg", f, jpeg, {cv::IMWRITE_JPEG_QUALITY, 95});
      jpegs_.push_back(std::move(jpeg));
    }
    server_.Get("/stream.mjpg", [this](const httplib::Request&, httplib::Response& res) {
      const auto start = std::chrono::steady_clock::now();
      auto sent = std::make_shared<int64_t>(0);
      res.set_content_provider("multipart/x-mixed-replace; boundary=scal3rframe",
                               [this, start, sent](size_t, httplib::DataSink& sink) {
        const int64_t n = static_cast<int64_t>(jpegs_.size());
        if (*sent >= n && mode_ != Mode::kLoop) {
          if (mode_ == Mode::kEnd) {
            sink.done();
            return true;
          }
          while (!stop_) std::this_thread::sleep_for(std::chrono::milliseconds(20));  // kStall
          return false;
        }
        // Pace: frame i leaves at start + i / fps.
        const auto due = start + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                     std::chrono::duration<double>(static_cast<double>(*sent) / fps_));
        while (!stop_ && std::chrono::steady_clock::now() < due) std::this_thread::sleep_for(std::chrono::milliseconds(1));
        if (stop_) return false;
        const std::vector<uint8_t>& jpeg = jpegs_[static_cast<size_t>(*sent % n)];
        const std::string head = "--scal3rframe\r\nContent-Type: image/jpeg\r\nContent-Length: " +
                                 std::to_string(jpeg.size()) + "\r\n\r\n";
        if (!sink.write(head.data(), head.size()) ||
            !sink.write(reinterpret_cast<const char*>(jpeg.data()), jpeg.size()) || !sink.write("\r\n", 2)) {
          return false;
        }
        ++*sent;
        ++served_;
        return true;
      });
    });
    port_ = server_.bind_to_any_port("127.0.0.1");
    thread_ = std::thread([this] { server_.listen_after_bind(); });
    while (!server_.is_running()) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  ~MjpegTestServer() {
    stop_ = true;
    server_.stop();
    thread_.join();
  }

  std::string url() const { return "http://127.0.0.1:" + std::to_string(port_) + "/stream.mjpg"; }
  int64_t served() const { return served_; }  // frames written to clients so far

 private:
  double fps_;
  Mode mode_;
  std::vector<std::vector<uint8_t>> jpegs_;
  httplib::Server server_;
  int port_ = 0;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  std::atomic<int64_t> served_{0};
};

}  // namespace testing
}  // namespace scal3r
