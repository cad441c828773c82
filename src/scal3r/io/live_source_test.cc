// Live input read from a real HTTP MJPEG stream on 127.0.0.1 (OpenCV's FFmpeg backend): order,
// timestamps, the queue's drop policies, the interval and limit, a stalled stream, Ctrl-C while
// waiting, and the errors for inputs that cannot be opened.
#include "scal3r/io/live_source.h"

#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <set>
#include <thread>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "scal3r/io/mjpeg_stream_testing.h"
#include "scal3r/util/interrupt.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/net_util.h"

namespace scal3r {
namespace {

using testing::MjpegTestServer;

// Frame i: a flat colour whose red channel is 5 i (BGR order, as OpenCV writes it).
std::vector<cv::Mat> Frames(int n) {
  std::vector<cv::Mat> frames;
  for (int i = 0; i < n; ++i) frames.emplace_back(64, 96, CV_8UC3, cv::Scalar(40, 120, 5 * i));
  return frames;
}

double MeanRed(const RgbImage& image) {
  double sum = 0;
  for (size_t i = 0; i < image.pixels.size(); i += 3) sum += image.pixels[i];
  return sum / static_cast<double>(image.pixels.size() / 3);
}

double Now() { return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count(); }

std::vector<SourceFrame> ReadAll(FrameSource* source, double seconds_per_frame = 0.0) {
  std::vector<SourceFrame> frames;
  while (auto f = source->Next()) {
    frames.push_back(std::move(*f));
    if (seconds_per_frame > 0) std::this_thread::sleep_for(std::chrono::duration<double>(seconds_per_frame));
  }
  return frames;
}

TEST(LiveSource, NamesLiveInputs) {
  for (const char* live : {"cam:0", "/dev/video0", "rtsp://10.0.0.2:554/stream", "http://127.0.0.1:8080/x.mjpg",
                           "udp://@:1234", "rtp+tcp://h/x"}) {
    EXPECT_TRUE(IsLiveInput(live)) << live;
  }
  for (const char* file : {"video.mp4", "frames/", "/data/tum/rgb", "synth:indoor?seed=1", "a:b", "://x", "1http://x"}) {
    EXPECT_FALSE(IsLiveInput(file)) << file;
  }
}

TEST(LiveSource, ChecksItsOptions) {
  FrameSourceOptions o;
  EXPECT_TRUE(o.Check());
  o.drop_frames = "latest";
  EXPECT_FALSE(o.Check());
  o = FrameSourceOptions();
  o.queue_size = 0;
  EXPECT_FALSE(o.Check());
  o = FrameSourceOptions();
  o.stream_timeout_s = 0;
  EXPECT_FALSE(o.Check());
}

TEST(LiveSource, NeverDropsEveryFrameInOrderWithCaptureTimes) {
  MjpegTestServer server(Frames(20), 100.0, MjpegTestServer::Mode::kEnd);
  FrameSourceOptions o;
  o.drop_frames = "never";
  o.queue_size = 2;
  const double before = Now();
  auto source = FrameSource::Open(server.url(), o);
  EXPECT_EQ(source->size_hint(), 0);
  // Slower than the stream: the capture waits instead of dropping.
  const std::vector<SourceFrame> frames = ReadAll(source.get(), 0.02);
  const double after = Now();
  ASSERT_EQ(frames.size(), 20u);
  for (int i = 0; i < 20; ++i) {
    const SourceFrame& f = frames[static_cast<size_t>(i)];
    EXPECT_EQ(f.index, i);
    EXPECT_EQ(f.name, "frame_" + std::to_string(i));
    EXPECT_EQ(f.image.width, 96);
    EXPECT_EQ(f.image.height, 64);
    EXPECT_NEAR(MeanRed(f.image), 5.0 * i, 2.0) << "frame " << i;  // JPEG keeps a flat colour to a level or two
    ASSERT_TRUE(f.timestamp_s.has_value());
    EXPECT_GE(*f.timestamp_s, before);
    EXPECT_LE(*f.timestamp_s, after);
    if (i > 0) {
      EXPECT_GT(*f.timestamp_s, *frames[static_cast<size_t>(i - 1)].timestamp_s);
    }
  }
  const FrameSourceStats s = source->stats();
  EXPECT_TRUE(s.live);
  EXPECT_EQ(s.captured, 20);
  EXPECT_EQ(s.dropped, 0);
}

// A consumer at 10 fps on a 100 fps stream: "oldest" keeps the newest frames (the last one is
// always read), "newest" keeps the first ones; what is dropped is counted.
TEST(LiveSource, DropPoliciesKeepTheNewestOrTheOldest) {
  for (const std::string policy : {"oldest", "newest"}) {
    SCOPED_TRACE(policy);
    MjpegTestServer server(Frames(40), 100.0, MjpegTestServer::Mode::kEnd);
    FrameSourceOptions o;
    o.drop_frames = policy;
    o.queue_size = 2;
    auto source = FrameSource::Open(server.url(), o);
    const std::vector<SourceFrame> frames = ReadAll(source.get(), 0.1);
    const FrameSourceStats s = source->stats();
    EXPECT_EQ(s.captured, 40);
    EXPECT_GT(s.dropped, 10);
    EXPECT_EQ(static_cast<int64_t>(frames.size()) + s.dropped, 40);
    for (size_t i = 1; i < frames.size(); ++i) EXPECT_GT(frames[i].index, frames[i - 1].index);
    for (const SourceFrame& f : frames) EXPECT_NEAR(MeanRed(f.image), 5.0 * f.index, 2.0) << f.index;
    ASSERT_GE(frames.size(), 2u);
    if (policy == "oldest") {
      EXPECT_EQ(frames.back().index, 39);
    } else {
      EXPECT_EQ(frames[0].index, 0);
      EXPECT_EQ(frames[1].index, 1);
      EXPECT_LT(frames.back().index, 39);
    }
  }
}

TEST(LiveSource, IntervalAndLimit) {
  MjpegTestServer server(Frames(30), 200.0, MjpegTestServer::Mode::kEnd);
  FrameSourceOptions o;
  o.drop_frames = "never";
  o.frame_interval = 3;
  o.max_frames = 4;
  auto source = FrameSource::Open(server.url(), o);
  const std::vector<SourceFrame> frames = ReadAll(source.get());
  ASSERT_EQ(frames.size(), 4u);
  for (int i = 0; i < 4; ++i) EXPECT_EQ(frames[static_cast<size_t>(i)].index, 3 * i);
}

TEST(LiveSource, StalledStreamEndsAfterTheTimeout) {
  MjpegTestServer server(Frames(3), 100.0, MjpegTestServer::Mode::kStall);
  FrameSourceOptions o;
  o.stream_timeout_s = 1.0;
  o.drop_frames = "never";
  const auto start = std::chrono::steady_clock::now();
  {
    auto source = FrameSource::Open(server.url(), o);
    EXPECT_EQ(ReadAll(source.get()).size(), 3u);
  }
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_GE(elapsed, 0.5);
  EXPECT_LT(elapsed, 6.0);
}

// Ctrl-C while the stream is silent: Next() ends at once, and the source goes without waiting for
// the blocked read (the stream timeout here is a minute).
TEST(LiveSource, InterruptEndsAWaitForAStalledStream) {
  // 30 frames before the silence: FFmpeg's probe at open has what it needs.
  auto server = std::make_unique<MjpegTestServer>(Frames(30), 100.0, MjpegTestServer::Mode::kStall);
  ClearInterrupt();
  FrameSourceOptions o;
  o.stream_timeout_s = 60.0;
  o.drop_frames = "never";
  const auto start = std::chrono::steady_clock::now();
  {
    auto source = FrameSource::Open(server->url(), o);
    EXPECT_EQ(RunningLiveCaptures(), 0);  // capture starts with the first Next()
    for (int i = 0; i < 30; ++i) ASSERT_TRUE(source->Next().has_value()) << i;
    EXPECT_EQ(RunningLiveCaptures(), 1);
    std::thread signaller([] {
      std::this_thread::sleep_for(std::chrono::milliseconds(300));
      ::kill(::getpid(), SIGINT);
    });
    EXPECT_FALSE(source->Next().has_value());
    signaller.join();
    EXPECT_TRUE(InterruptRequested());
  }
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_LT(elapsed, 10.0);
  ClearInterrupt();
  // The source did not wait for its blocked read; closing the stream ends it.
  EXPECT_EQ(RunningLiveCaptures(), 1);
  server.reset();
  for (int i = 0; i < 500 && RunningLiveCaptures() > 0; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  EXPECT_EQ(RunningLiveCaptures(), 0);
}

void ExpectOpenError(const std::string& input, const std::string& fragment) {
  FrameSourceOptions o;
  o.stream_timeout_s = 2.0;
  try {
    FrameSource::Open(input, o);
    ADD_FAILURE() << input << " opened";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(input), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
  }
}

TEST(LiveSource, InputsThatCannotBeOpenedAreNamed) {
  ExpectOpenError("http://127.0.0.1:" + std::to_string(FreeLoopbackPort()) + "/stream.mjpg", "cannot open the stream");
  ExpectOpenError("cam:97", "no such camera (/dev/video97 does not exist)");
  ExpectOpenError("/dev/video97", "no such camera");
  ExpectOpenError("cam:front", "a camera is cam:N");
}

}  // namespace
}  // namespace scal3r
