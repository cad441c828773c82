// `scal3r run --serve PORT`: a run's live view over HTTP on the loopback interface. One page (the
// report's look: a top view of the trajectory on a canvas, the three.js viewer of the keyframes'
// points with the trajectory, a status line) and a Server-Sent Events stream that pushes, as the
// run goes, every view's position, each keyframe's points (in its camera frame, with its pose, so
// that later pose-graph corrections move them), the corrected poses after loop closures and
// global solves, and the end of the run. The HTTP server is cpp-httplib (Debian's
// libcpp-httplib-dev); nothing on the page is fetched from elsewhere.
//
//   GET /             the page
//   GET /events       text/event-stream: `hello`, `view`, `keyframe`, `poses`, `done` events, each
//                     `id: N`; a client gets the history from the start (or after Last-Event-ID)
//   GET /state        JSON: views, keyframes, points, events published, done
//   GET /report.html  the run's report once it is written (404 before)
//
// The history a new client replays is bounded: only the latest `poses` event is kept (it holds
// every view's position), only the last max_history_views `view` events, and when the stored
// keyframe points pass max_history_points every other keyframe's points are dropped from it
// (clients already connected got them). What grows with a run is then one event per keyframe.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

namespace scal3r {

struct LiveViewOptions {
  std::string host = "127.0.0.1";
  int port = 0;  // 0: any free port (LiveViewServer::port() says which)
  std::string title = "scal3r run";
  int64_t expected_frames = 0;          // for the progress line (0: unknown)
  int64_t max_points_per_keyframe = 4000;  // each keyframe's points are subsampled evenly to this
  int64_t max_history_points = 2000000;    // keyframe points kept for clients that connect later
  int64_t max_history_views = 10000;       // `view` events kept for them (0: all)
  std::filesystem::path report;          // served at /report.html once it exists (optional)

  bool Check() const;
};

struct LiveViewUpdate {
  int64_t view = 0;   // pipeline view (an overlap view after a reset repeats its frame)
  int64_t frame = 0;  // input frame
  Eigen::Vector3d position = Eigen::Vector3d::Zero();  // online estimate, world frame
  bool keyframe = false;
  std::vector<std::pair<int64_t, int64_t>> loops;  // accepted (query view, past view)
  int64_t frames_done = 0;
  double fps = 0.0;
};

struct LiveKeyframe {
  int64_t view = 0;
  Eigen::Matrix4d world_from_cam = Eigen::Matrix4d::Identity();
  std::vector<Eigen::Vector3f> points_cam;  // camera frame
  std::vector<std::array<uint8_t, 3>> colors;
};

class LiveViewServer {
 public:
  // Binds host:port and starts serving. Throws scal3r::Error naming the address when it cannot
  // (port in use, bad host).
  explicit LiveViewServer(const LiveViewOptions& options);
  ~LiveViewServer();  // Stop()
  LiveViewServer(const LiveViewServer&) = delete;
  LiveViewServer& operator=(const LiveViewServer&) = delete;

  int port() const;
  std::string url() const;  // http://host:port/

  // Thread-safe; each is one event, sent to every connected client at once.
  void PublishView(const LiveViewUpdate& update);
  void PublishKeyframe(const LiveKeyframe& keyframe);
  // The current pose of every view (index = view) and of the keyframes among them.
  void PublishPoses(const std::vector<Eigen::Matrix4d>& world_from_cam, const std::vector<int64_t>& keyframe_views);
  // The end of the run: `summary_json` (a JSON object) is shown on the page.
  void PublishDone(const std::string& summary_json, bool report_written);

  // Ends every stream after what was published (waiting up to `drain_s` for the clients to take
  // it), then the server. Idempotent.
  void Stop(double drain_s = 3.0);

  int64_t events_published() const;
  int64_t requests_served() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace scal3r
