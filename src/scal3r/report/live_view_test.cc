#include "scal3r/report/live_view.h"

#include <cmath>
#include <cstring>
#include <thread>

#include <Eigen/Geometry>
#include <gtest/gtest.h>
#include <httplib.h>
#include <nlohmann/json.hpp>

#include "scal3r/report/run_report.h"
#include "scal3r/report/report_page.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

struct Event {
  int64_t id = -1;
  std::string type;
  nlohmann::json data;
};

// Parses a text/event-stream body ("id:", "event:", "data:" lines; blank line ends an event;
// ":" comments ignored).
std::vector<Event> ParseEvents(const std::string& stream) {
  std::vector<Event> out;
  Event e;
  size_t pos = 0;
  while (pos < stream.size()) {
    const size_t end = stream.find('\n', pos);
    if (end == std::string::npos) break;
    const std::string line = stream.substr(pos, end - pos);
    pos = end + 1;
    if (line.empty()) {
      if (!e.type.empty()) out.push_back(e);
      e = Event();
    } else if (line.rfind("id: ", 0) == 0) {
      e.id = std::stoll(line.substr(4));
    } else if (line.rfind("event: ", 0) == 0) {
      e.type = line.substr(7);
    } else if (line.rfind("data: ", 0) == 0) {
      e.data = nlohmann::json::parse(line.substr(6));
    }
  }
  return out;
}

// Reads /events until a `done` event arrived (or the server ends the stream); a bounded request.
std::vector<Event> ReadStream(int port, std::string* raw = nullptr) {
  httplib::Client client("127.0.0.1", port);
  client.set_read_timeout(20, 0);
  std::string body;
  const auto res = client.Get("/events", [&](const char* data, size_t n) {
    body.append(data, n);
    return body.find("event: done\n") == std::string::npos || body.rfind("\n\n") < body.find("event: done\n");
  });
  if (raw != nullptr) *raw = body;
  return ParseEvents(body);
}

Eigen::Matrix4d CirclePose(int i, int n) {
  const double a = 2 * M_PI * i / n;
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.topLeftCorner<3, 3>() = Eigen::AngleAxisd(-a, Eigen::Vector3d::UnitY()).toRotationMatrix();
  T.topRightCorner<3, 1>() = Eigen::Vector3d(3 * std::sin(a), 0.2 * std::sin(2 * a), -3 * std::cos(a));
  return T;
}

// A run of `n` views on a circle, every 4th a keyframe with `points` points on a sphere in front
// of it; one loop at the end; the final poses; done.
void PublishRun(LiveViewServer* server, int n, int points) {
  for (int i = 0; i < n; ++i) {
    LiveViewUpdate u;
    u.view = i;
    u.frame = i;
    u.position = CirclePose(i, n).topRightCorner<3, 1>();
    u.keyframe = i % 4 == 0;
    if (i == n - 1) u.loops = {{n - 1, 1}};
    u.frames_done = i + 1;
    u.fps = 5.0;
    server->PublishView(u);
    if (u.keyframe) {
      LiveKeyframe k;
      k.view = i;
      k.world_from_cam = CirclePose(i, n);
      for (int p = 0; p < points; ++p) {
        const double t = 2.399963 * p, z = 1.0 - 2.0 * (p + 0.5) / points, r = std::sqrt(1 - z * z);
        k.points_cam.emplace_back(static_cast<float>(0.5 * r * std::cos(t)), static_cast<float>(0.5 * r * std::sin(t)),
                                  static_cast<float>(3.0 + 0.5 * z));
        k.colors.push_back({static_cast<uint8_t>(128 + 120 * r * std::cos(t)), 200, static_cast<uint8_t>(100 + 100 * z)});
      }
      server->PublishKeyframe(k);
    }
  }
  std::vector<Eigen::Matrix4d> poses;
  std::vector<int64_t> keyframes;
  for (int i = 0; i < n; ++i) {
    poses.push_back(CirclePose(i, n));
    if (i % 4 == 0) keyframes.push_back(i);
  }
  server->PublishPoses(poses, keyframes);
  server->PublishDone(R"({"frames": )" + std::to_string(n) + "}", false);
}

TEST(LiveView, Base64RoundTrips) {
  const std::vector<float> v = {1.5f, -2.25f, 3e-7f, 1e30f, 0.0f};
  for (size_t n = 0; n <= v.size(); ++n) {
    EXPECT_EQ(Base64DecodeFloats(Base64(v.data(), n * sizeof(float))), std::vector<float>(v.begin(), v.begin() + n));
  }
  EXPECT_EQ(Base64("Ma", 2), "TWE=");
  EXPECT_EQ(Base64Decode("TWE="), "Ma");
}

TEST(LiveView, ServesThePageTheStateAndEveryEvent) {
  LiveViewOptions o;
  o.title = "test run";
  o.expected_frames = 12;
  o.max_points_per_keyframe = 50;
  o.report = testing::MakeTempDir("live_report") / "report.html";
  LiveViewServer server(o);
  ASSERT_GT(server.port(), 0);
  EXPECT_EQ(server.url(), "http://127.0.0.1:" + std::to_string(server.port()) + "/");
  PublishRun(&server, 12, 200);  // 3 keyframes of 200 points, subsampled to 50

  httplib::Client client("127.0.0.1", server.port());
  const auto page = client.Get("/");
  ASSERT_TRUE(page) << "GET / failed";
  EXPECT_EQ(page->status, 200);
  EXPECT_NE(page->body.find("new EventSource('events')"), std::string::npos);
  EXPECT_NE(page->body.find("test run"), std::string::npos);
  EXPECT_EQ(page->body.find("src=\"http"), std::string::npos);  // nothing fetched from elsewhere
  const auto state = client.Get("/state");
  ASSERT_TRUE(state);
  const nlohmann::json s = nlohmann::json::parse(state->body);
  EXPECT_EQ(s.at("views").get<int>(), 12);
  EXPECT_EQ(s.at("keyframes").get<int>(), 3);
  EXPECT_EQ(s.at("points").get<int>(), 150);
  EXPECT_TRUE(s.at("done").get<bool>());
  const auto report = client.Get("/report.html");
  ASSERT_TRUE(report);
  EXPECT_EQ(report->status, 404);  // not written yet
  WriteFileAtomically(o.report, "<html>the report</html>");
  EXPECT_EQ(client.Get("/report.html")->body, "<html>the report</html>");

  const std::vector<Event> events = ReadStream(server.port());
  // hello, 12 views, 3 keyframes, poses, done.
  ASSERT_EQ(events.size(), 18u);
  EXPECT_EQ(events.front().type, "hello");
  EXPECT_EQ(events.front().data.at("expected_frames").get<int>(), 12);
  EXPECT_EQ(events.back().type, "done");
  EXPECT_EQ(events.back().data.at("summary").at("frames").get<int>(), 12);
  int views = 0, keyframes = 0;
  for (size_t i = 0; i < events.size(); ++i) {
    EXPECT_EQ(events[i].id, static_cast<int64_t>(i));
    const Event& e = events[i];
    if (e.type == "view") {
      const Eigen::Vector3d p = CirclePose(views, 12).topRightCorner<3, 1>();
      EXPECT_EQ(e.data.at("view").get<int>(), views);
      EXPECT_NEAR(e.data.at("position").at(0).get<double>(), p.x(), 1e-12);
      EXPECT_NEAR(e.data.at("position").at(2).get<double>(), p.z(), 1e-12);
      ++views;
    } else if (e.type == "keyframe") {
      EXPECT_EQ(e.data.at("count").get<int>(), 50);
      const std::vector<float> xyz = Base64DecodeFloats(e.data.at("points").get<std::string>());
      ASSERT_EQ(xyz.size(), 150u);
      EXPECT_NEAR(xyz[2], 3.0 + 0.5 * (1.0 - 1.0 / 200), 1e-5);  // the first point, camera frame
      const Eigen::Matrix4d T = CirclePose(e.data.at("view").get<int>(), 12);
      EXPECT_NEAR(e.data.at("pose").at(3).get<double>(), T(0, 3), 1e-6);  // row-major 3x4
      ++keyframes;
    } else if (e.type == "poses") {
      const std::vector<float> p = Base64DecodeFloats(e.data.at("positions").get<std::string>());
      ASSERT_EQ(p.size(), 36u);
      EXPECT_NEAR(p[3 * 7 + 2], CirclePose(7, 12)(2, 3), 1e-6);
      EXPECT_EQ(e.data.at("keyframes").size(), 3u);
    }
  }
  EXPECT_EQ(views, 12);
  EXPECT_EQ(keyframes, 3);
  // A client that reconnects with Last-Event-ID gets only what followed.
  httplib::Client again("127.0.0.1", server.port());
  std::string tail;
  again.Get("/events", {{"Last-Event-ID", "15"}}, [&](const char* d, size_t n) {
    tail.append(d, n);
    return tail.find("event: done\n") == std::string::npos;
  });
  const std::vector<Event> rest = ParseEvents(tail + "\n\n");
  ASSERT_FALSE(rest.empty());
  EXPECT_EQ(rest.front().id, 16);
  EXPECT_EQ(server.requests_served(), 6);
  server.Stop();
  EXPECT_FALSE(httplib::Client("127.0.0.1", server.port()).Get("/state"));  // stopped
}

TEST(LiveView, AConnectedClientGetsEventsAsTheyArePublishedAndTheEnd) {
  LiveViewServer server(LiveViewOptions{});
  std::string raw;
  std::vector<Event> events;
  std::thread reader([&] {
    httplib::Client client("127.0.0.1", server.port());
    client.set_read_timeout(20, 0);
    const auto res = client.Get("/events", [&](const char* d, size_t n) {
      raw.append(d, n);
      return true;  // to the end of the stream: Stop() ends it
    });
    events = ParseEvents(raw);
  });
  for (int i = 0; i < 5; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    LiveViewUpdate u;
    u.view = i;
    u.frames_done = i + 1;
    server.PublishView(u);
  }
  server.PublishDone("{}", true);
  server.Stop();  // drains: the reader has everything, then the stream ends
  reader.join();
  ASSERT_EQ(events.size(), 7u) << raw;
  EXPECT_EQ(events[5].data.at("view").get<int>(), 4);
  EXPECT_TRUE(events[6].data.at("report").get<bool>());
}

TEST(LiveView, TheHistoryForLateClientsIsBounded) {
  LiveViewOptions o;
  o.max_history_points = 1000;
  o.max_points_per_keyframe = 100;
  o.max_history_views = 30;
  LiveViewServer server(o);
  std::vector<Eigen::Matrix4d> poses(80, Eigen::Matrix4d::Identity());
  server.PublishPoses(poses, {0, 4});  // superseded by the run's final poses
  PublishRun(&server, 80, 100);  // 20 keyframes of 100 points
  const std::vector<Event> events = ReadStream(server.port());
  int64_t points = 0, keyframes = 0, pose_events = 0, view_events = 0;
  for (const Event& e : events) {
    if (e.type == "view") {
      EXPECT_GE(e.data.at("view").get<int>(), 80 - 30);  // the last 30
      ++view_events;
    }
    if (e.type == "keyframe") {
      points += e.data.at("count").get<int64_t>();
      ++keyframes;
      EXPECT_EQ(e.data.contains("points"), e.data.at("count").get<int>() > 0);
    }
    if (e.type == "poses") {
      ++pose_events;
      const std::vector<float> p = Base64DecodeFloats(e.data.at("positions").get<std::string>());
      ASSERT_EQ(p.size(), 240u);
      EXPECT_NEAR(p[3 * 7 + 2], CirclePose(7, 80)(2, 3), 1e-6);
    }
  }
  EXPECT_EQ(keyframes, 20);  // every keyframe's pose stays
  EXPECT_LE(points, 1000);
  EXPECT_GE(points, 400);  // thinned by halves, not emptied
  EXPECT_EQ(pose_events, 1);  // only the latest
  EXPECT_EQ(view_events, 30);
  EXPECT_EQ(server.events_published(), 1 + 1 + 80 + 20 + 2);
  // Ids stay those of the stream: increasing, with gaps where events left the history.
  for (size_t i = 1; i < events.size(); ++i) EXPECT_GT(events[i].id, events[i - 1].id) << i;
}

TEST(LiveView, APortInUseIsNamed) {
  LiveViewServer first(LiveViewOptions{});
  LiveViewOptions o;
  o.port = first.port();
  try {
    LiveViewServer second(o);
    FAIL() << "two servers on one port";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("127.0.0.1:" + std::to_string(first.port())), std::string::npos) << e.what();
  }
  o.port = 70000;
  EXPECT_THROW(LiveViewServer{o}, Error);
}

// Debian's headless chromium opens the live page while the server runs: it reads the whole
// stream, draws, and reports no script error.
TEST(LiveView, HeadlessChromiumFillsThePageFromTheStream) {
  int status = 0;
  testing::RunShellCommand("chromium --version", &status);
  if (status != 0) GTEST_SKIP() << "chromium is not installed (scripts/install-deps.sh installs it)";
  LiveViewOptions o;
  o.expected_frames = 40;
  LiveViewServer server(o);
  PublishRun(&server, 40, 500);  // 10 keyframes
  const std::string dom = testing::RunShellCommand(
      "timeout 120 chromium --headless=new --no-sandbox --disable-gpu --use-angle=swiftshader "
      "--enable-unsafe-swiftshader --window-size=1200,1800 --virtual-time-budget=10000 --dump-dom " + server.url(),
      &status);
  ASSERT_EQ(status, 0) << dom.substr(0, 2000);
  EXPECT_NE(dom.find("data-errors=\"0\""), std::string::npos) << dom.substr(0, 800);
  EXPECT_NE(dom.find("data-done=\"1\""), std::string::npos) << dom.substr(0, 800);
  // hello + 40 views + 10 keyframes + poses + done
  EXPECT_NE(dom.find("data-received=\"53\""), std::string::npos) << dom.substr(0, 800);
  EXPECT_NE(dom.find("data-points=\"5000\""), std::string::npos) << dom.substr(0, 800);  // 10 x 500
  EXPECT_NE(dom.find("finished: 40 / 40 frames"), std::string::npos) << dom.substr(0, 2000);
  if (ReportHasViewer()) {
    EXPECT_NE(dom.find("data-viewer=\"ready\""), std::string::npos) << dom.substr(0, 800);
  }
}

}  // namespace
}  // namespace scal3r
