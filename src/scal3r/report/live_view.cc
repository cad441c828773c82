#include "scal3r/report/live_view.h"

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <map>
#include <mutex>
#include <thread>

#include <httplib.h>
#include <nlohmann/json.hpp>

#include "scal3r/report/report_page.h"
#include "scal3r/report/run_report.h"
#include "scal3r/report/svg_plot.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/string_util.h"

namespace scal3r {
namespace {

// The page's script. State from the event stream; a top view (x right, z up: OpenCV world seen
// from above) on a 2-D canvas, and with three.js the 3-D viewer: one THREE.Points per keyframe in
// a group placed by the keyframe's pose, so `poses` events move the points with the poses.
// body[data-received] counts events, body[data-points] the points shown, body[data-viewer] and
// body[data-done] say how far it got: what the browser test reads.
const char* kLiveJs = R"JS(
(function () {
  const body = document.body, T = window.THREE;
  const statusEl = document.getElementById('status'), top = document.getElementById('top');
  const st = { pos: [], kf: new Set(), loops: [], points: 0, received: 0, frames: 0, fps: 0, done: null };
  function bytes(s) { const b = atob(s); const u = new Uint8Array(b.length); for (let i = 0; i < b.length; ++i) u[i] = b.charCodeAt(i); return u; }
  function floats(s) { return new Float32Array(bytes(s).buffer); }
  let viewer = null;
  if (T && document.getElementById('viewer')) {
    try { viewer = makeViewer(document.getElementById('viewer')); body.dataset.viewer = 'ready'; }
    catch (e) { body.dataset.viewer = 'no-webgl'; document.getElementById('viewer').textContent = 'WebGL is not available: ' + e.message; }
  }
  function makeViewer(el) {
    const renderer = new T.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    renderer.setPixelRatio(window.devicePixelRatio || 1);
    renderer.setSize(el.clientWidth, el.clientHeight);
    renderer.setClearColor(0x1e1e24);
    el.appendChild(renderer.domElement);
    const scene = new T.Scene(), root = new T.Group();
    root.rotation.x = Math.PI;  // OpenCV world (y down, z forward) -> three.js (y up)
    scene.add(root);
    const path = new T.BufferGeometry();
    root.add(new T.Line(path, new T.LineBasicMaterial({ color: 0xffaa00 })));
    const groups = new Map();
    const camera = new T.PerspectiveCamera(60, el.clientWidth / el.clientHeight, 1e-3, 1e4);
    const controls = new T.OrbitControls(camera, renderer.domElement);
    let moved = false, size = 0, pointSize = 0.01;
    controls.addEventListener('start', () => { moved = true; });
    controls.addEventListener('change', () => renderer.render(scene, camera));
    const colors = T.VertexColors !== undefined ? T.VertexColors : true;
    return {
      keyframe(d) {
        const g = new T.Group();
        g.matrixAutoUpdate = false;
        g.matrix.set(...d.pose, 0, 0, 0, 1);
        if (d.count > 0) {
          const geo = new T.BufferGeometry();
          geo.setAttribute('position', new T.BufferAttribute(floats(d.points), 3));
          geo.setAttribute('color', new T.BufferAttribute(bytes(d.colors), 3, true));
          g.add(new T.Points(geo, new T.PointsMaterial({ size: pointSize, vertexColors: colors })));
        }
        root.add(g);
        groups.set(d.view, g);
      },
      pose(view, m) { const g = groups.get(view); if (g) { g.matrix.set(...m, 0, 0, 0, 1); g.matrixWorldNeedsUpdate = true; } },
      draw() {
        const flat = new Float32Array(3 * st.pos.length);
        st.pos.forEach((p, i) => { if (p) flat.set(p, 3 * i); });
        path.setAttribute('position', new T.BufferAttribute(flat, 3));
        // The framing: the path and the keyframe clouds' centres, at least one cloud's size.
        const pts = [], radii = [];
        st.pos.forEach((p) => { if (p) pts.push(new T.Vector3(p[0], p[1], p[2])); });
        for (const g of groups.values()) {
          const o = g.children[0];
          if (!o) continue;
          if (!o.geometry.boundingSphere) o.geometry.computeBoundingSphere();
          pts.push(o.geometry.boundingSphere.center.clone().applyMatrix4(g.matrix));
          radii.push(o.geometry.boundingSphere.radius);
        }
        if (pts.length === 0) return;
        const sphere = new T.Sphere().setFromPoints(pts);
        radii.sort((a, b) => a - b);
        const r = Math.max(sphere.radius, radii.length ? 0.5 * radii[radii.length >> 1] : 0, 0.05);
        if (!moved && Math.abs(r - size) > 0.1 * size) {  // keep it all in view until the user takes over
          size = r;
          const c = sphere.center, cw = new T.Vector3(c.x, -c.y, -c.z);
          camera.position.set(cw.x + 0.6 * r, cw.y + 1.4 * r, cw.z + 1.6 * r);
          camera.near = r * 1e-3; camera.far = r * 200; camera.updateProjectionMatrix();
          controls.target.copy(cw); controls.update();
          pointSize = r / 300;
          root.traverse((o) => { if (o.isPoints) o.material.size = pointSize; });
        }
        renderer.render(scene, camera);
      },
    };
  }
  function drawTop() {
    const ctx = top.getContext('2d'), W = top.width, H = top.height;
    ctx.fillStyle = '#fff'; ctx.fillRect(0, 0, W, H);
    const ps = st.pos.filter((p) => p);
    if (ps.length === 0) return;
    let x0 = Infinity, x1 = -Infinity, z0 = Infinity, z1 = -Infinity;
    for (const p of ps) { x0 = Math.min(x0, p[0]); x1 = Math.max(x1, p[0]); z0 = Math.min(z0, p[2]); z1 = Math.max(z1, p[2]); }
    const s = 0.9 * Math.min(W / Math.max(x1 - x0, 1e-6), H / Math.max(z1 - z0, 1e-6));
    const X = (p) => W / 2 + s * (p[0] - (x0 + x1) / 2), Y = (p) => H / 2 - s * (p[2] - (z0 + z1) / 2);
    ctx.strokeStyle = '#e67e00'; ctx.lineWidth = 1.5; ctx.beginPath();
    ps.forEach((p, i) => { if (i === 0) ctx.moveTo(X(p), Y(p)); else ctx.lineTo(X(p), Y(p)); });
    ctx.stroke();
    ctx.fillStyle = '#1f77b4';
    for (const v of st.kf) { const p = st.pos[v]; if (p) ctx.fillRect(X(p) - 2, Y(p) - 2, 4, 4); }
    ctx.strokeStyle = '#d62728'; ctx.beginPath();
    for (const [q, p] of st.loops) { const a = st.pos[q], b = st.pos[p]; if (a && b) { ctx.moveTo(X(a), Y(a)); ctx.lineTo(X(b), Y(b)); } }
    ctx.stroke();
    ctx.fillStyle = '#555'; ctx.font = '11px sans-serif';
    ctx.fillText('top view (x right, z up), ' + (x1 - x0).toFixed(2) + ' x ' + (z1 - z0).toFixed(2) + ' m', 6, H - 6);
  }
  let pending = false;
  function redraw() {
    body.dataset.received = String(st.received);
    body.dataset.points = String(st.points);
    if (pending) return;
    pending = true;
    requestAnimationFrame(() => {
      pending = false;
      drawTop();
      if (viewer) viewer.draw();
      const total = window.SCAL3R_LIVE.expected_frames;
      let text = st.frames + (total > 0 ? ' / ' + total : '') + ' frames, ' + st.fps.toFixed(2) + ' fps, ' +
                 st.kf.size + ' keyframes, ' + st.loops.length + ' loops, ' + st.points + ' points';
      if (total > 0 && st.fps > 0 && !st.done) text += ', ETA ' + Math.round((total - st.frames) / st.fps) + ' s';
      if (st.done) text = 'finished: ' + text;
      statusEl.textContent = text;
    });
  }
  const es = new EventSource('events');
  const on = (name, f) => es.addEventListener(name, (e) => { ++st.received; f(JSON.parse(e.data)); redraw(); });
  on('hello', () => {});
  on('view', (d) => {
    st.pos[d.view] = d.position; st.frames = d.frames_done; st.fps = d.fps;
    if (d.keyframe) st.kf.add(d.view);
    for (const l of d.loops) st.loops.push(l);
  });
  on('keyframe', (d) => { st.kf.add(d.view); st.points += d.count; if (viewer) viewer.keyframe(d); });
  on('poses', (d) => {
    const p = floats(d.positions);
    for (let v = 0; 3 * v < p.length; ++v) st.pos[v] = [p[3 * v], p[3 * v + 1], p[3 * v + 2]];
    if (viewer) for (const k of d.keyframes) viewer.pose(k.view, k.pose);
  });
  on('done', (d) => {
    st.done = d; es.close(); body.dataset.done = '1';
    document.getElementById('summary').textContent = JSON.stringify(d.summary, null, 1);
    if (d.report) document.getElementById('report').innerHTML = '<a href="report.html">the run report</a>';
  });
  es.onerror = () => { if (!st.done) statusEl.textContent = 'disconnected (the run ended or was stopped); ' + statusEl.textContent; };
})();
)JS";

std::vector<float> Pose12(const Eigen::Matrix4d& m) {
  std::vector<float> out;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 4; ++c) out.push_back(static_cast<float>(m(r, c)));
  }
  return out;
}

}  // namespace

bool LiveViewOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(port, 0);
  SCAL3R_CHECK_OPTION_LE(port, 65535);
  SCAL3R_CHECK_OPTION_GT(max_points_per_keyframe, 0);
  SCAL3R_CHECK_OPTION_GE(max_history_points, 0);
  SCAL3R_CHECK_OPTION_GE(max_history_views, 0);
  return !host.empty();
}

struct LiveViewServer::Impl {
  struct Event {
    std::string text;          // as sent ("" once dropped from the history)
    std::string without_points;  // keyframe events: the same with the points dropped
    int64_t points = 0;
  };

  LiveViewOptions options;
  httplib::Server server;
  std::thread listener;
  int port = 0;
  std::string page;

  mutable std::mutex mutex;
  std::condition_variable changed;
  std::map<size_t, Event> events;  // by id; events dropped from the history are gone
  size_t next_id = 0;
  std::deque<size_t> view_events;  // ids of the `view` events still held
  size_t last_poses = SIZE_MAX;
  int64_t history_points = 0;
  int64_t views = 0, keyframes = 0, points = 0, requests = 0;
  int active_streams = 0;
  bool done = false, stopped = false;

  // Appends one event (under the lock) and wakes the streams.
  void Add(const std::string& type, const nlohmann::json& data, int64_t points_in = 0,
           const nlohmann::json* data_without_points = nullptr) {
    {
      std::lock_guard<std::mutex> lock(mutex);
      const size_t id = next_id++;
      auto format = [&](const nlohmann::json& d) {
        return "id: " + std::to_string(id) + "\nevent: " + type + "\ndata: " + d.dump() + "\n\n";
      };
      Event e;
      e.text = format(data);
      if (data_without_points != nullptr) e.without_points = format(*data_without_points);
      e.points = points_in;
      if (type == "poses") {
        if (last_poses != SIZE_MAX) events.erase(last_poses);
        last_poses = id;
      }
      if (type == "view") {
        view_events.push_back(id);
        if (options.max_history_views > 0 && static_cast<int64_t>(view_events.size()) > options.max_history_views) {
          events.erase(view_events.front());
          view_events.pop_front();
        }
      }
      events.emplace(id, std::move(e));
      history_points += points_in;
      // Past the budget: every other keyframe that still has points in the history loses them.
      if (options.max_history_points > 0 && history_points > options.max_history_points) {
        bool drop = false;
        for (auto& [old_id, old] : events) {
          (void)old_id;
          if (old.points == 0 || old.text.empty()) continue;
          if (drop) {
            old.text = old.without_points;
            history_points -= old.points;
            old.points = 0;
          }
          drop = !drop;
        }
      }
    }
    changed.notify_all();
  }

  void Serve() {
    // SO_REUSEADDR only: httplib's default adds SO_REUSEPORT, which would let a second run bind
    // the same port and share its connections.
    server.set_socket_options([](socket_t sock) {
      int yes = 1;
      setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, reinterpret_cast<const void*>(&yes), sizeof(yes));
    });
    server.set_keep_alive_timeout(1);
    server.set_read_timeout(2, 0);
    server.Get("/", [this](const httplib::Request&, httplib::Response& res) {
      Count();
      res.set_content(page, "text/html; charset=utf-8");
    });
    server.Get("/state", [this](const httplib::Request&, httplib::Response& res) {
      Count();
      std::lock_guard<std::mutex> lock(mutex);
      const nlohmann::json s = {{"views", views}, {"keyframes", keyframes}, {"points", points},
                                {"events", next_id}, {"events_held", events.size()}, {"done", done}};
      res.set_content(s.dump(), "application/json");
    });
    server.Get("/report.html", [this](const httplib::Request&, httplib::Response& res) {
      Count();
      if (options.report.empty() || !std::filesystem::is_regular_file(options.report)) {
        res.status = 404;
        res.set_content("the report is written when the run ends", "text/plain");
        return;
      }
      res.set_content(ReadFileToString(options.report), "text/html; charset=utf-8");
    });
    server.Get("/events", [this](const httplib::Request& req, httplib::Response& res) {
      Count();
      auto next = std::make_shared<size_t>(0);
      if (req.has_header("Last-Event-ID")) {
        try {
          *next = static_cast<size_t>(std::stoll(req.get_header_value("Last-Event-ID")) + 1);
        } catch (const std::exception&) {
        }
      }
      {
        std::lock_guard<std::mutex> lock(mutex);
        ++active_streams;
      }
      res.set_header("Cache-Control", "no-cache");
      res.set_chunked_content_provider(
          "text/event-stream",
          [this, next](size_t, httplib::DataSink& sink) {
            std::unique_lock<std::mutex> lock(mutex);
            changed.wait_for(lock, std::chrono::seconds(2), [&] { return *next < next_id || stopped; });
            std::string chunk;
            for (auto it = events.lower_bound(*next); it != events.end(); ++it) chunk += it->second.text;
            *next = std::max(*next, next_id);
            const bool end = stopped;
            lock.unlock();
            if (chunk.empty() && !end) chunk = ": keep-alive\n\n";  // finds clients that left
            if (!chunk.empty() && !sink.write(chunk.data(), chunk.size())) return false;
            if (end) sink.done();
            return true;
          },
          [this](bool) {
            {
              std::lock_guard<std::mutex> lock(mutex);
              --active_streams;
            }
            changed.notify_all();
          });
    });
  }

  void Count() {
    std::lock_guard<std::mutex> lock(mutex);
    ++requests;
  }
};

LiveViewServer::LiveViewServer(const LiveViewOptions& options) : impl_(std::make_unique<Impl>()) {
  SCAL3R_THROW_CHECK(options.Check()) << "invalid LiveViewOptions";
  Impl& s = *impl_;
  s.options = options;
  std::string page = "<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>" + HtmlEscape(options.title) +
                     " (live)</title><style>" + ReportStyle() +
                     "#top { border: 1px solid #ddd; background: #fff; }</style></head>"
                     "<body data-viewer=\"" + std::string(ReportHasViewer() ? "pending" : "missing") +
                     "\" data-errors=\"0\" data-received=\"0\" data-points=\"0\">"
                     "<script>window.addEventListener('error', function () { document.body.dataset.errors = "
                     "String(Number(document.body.dataset.errors) + 1); });</script>"
                     "<h1>" + HtmlEscape(options.title) + " <span class=\"note\">live</span></h1>"
                     "<div id=\"status\" class=\"note\">waiting for the first view</div><div id=\"report\"></div>"
                     "<h2>Trajectory</h2><canvas id=\"top\" width=\"560\" height=\"420\"></canvas>";
  if (ReportHasViewer()) {
    page += "<h2>Points</h2><div id=\"viewer\"></div><div class=\"note\">Keyframe points (subsampled to at most " +
            std::to_string(options.max_points_per_keyframe) +
            " each) and the trajectory (orange), moved as the pose graph corrects them. Drag to orbit, scroll to zoom."
            "</div>";
  }
  page += "<h2>Summary</h2><pre id=\"summary\" class=\"note\">(at the end of the run)</pre>";
  const nlohmann::json config = {{"expected_frames", options.expected_frames}};
  page += "<script>window.SCAL3R_LIVE = " + config.dump() + ";</script>" + EmbeddedThreeJsScripts() + "<script>" +
          kLiveJs + "</script></body></html>\n";
  s.page = std::move(page);
  s.Serve();
  if (options.port == 0) {
    s.port = s.server.bind_to_any_port(options.host);
  } else {
    s.port = s.server.bind_to_port(options.host, options.port) ? options.port : -1;
  }
  SCAL3R_THROW_CHECK(s.port > 0) << options.host << ":" << options.port
                                 << ": cannot listen there for the live view (port in use, or not a local address?)";
  s.listener = std::thread([&s] { s.server.listen_after_bind(); });
  // Until the accept loop runs, server.stop() would not reach it (and Stop() would wait forever).
  for (int i = 0; i < 5000 && !s.server.is_running(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  if (!s.server.is_running()) {
    s.server.stop();
    s.listener.join();
    SCAL3R_THROW_CHECK(false) << options.host << ":" << s.port << ": the live view's server did not start";
  }
  s.Add("hello", {{"title", options.title}, {"expected_frames", options.expected_frames}});
}

LiveViewServer::~LiveViewServer() { Stop(); }

int LiveViewServer::port() const { return impl_->port; }

std::string LiveViewServer::url() const {
  return "http://" + impl_->options.host + ":" + std::to_string(impl_->port) + "/";
}

void LiveViewServer::PublishView(const LiveViewUpdate& u) {
  nlohmann::json loops = nlohmann::json::array();
  for (const auto& [q, p] : u.loops) loops.push_back({q, p});
  {
    std::lock_guard<std::mutex> lock(impl_->mutex);
    impl_->views = std::max(impl_->views, u.view + 1);
  }
  impl_->Add("view", {{"view", u.view}, {"frame", u.frame}, {"position", {u.position.x(), u.position.y(), u.position.z()}},
                      {"keyframe", u.keyframe}, {"loops", loops}, {"frames_done", u.frames_done}, {"fps", u.fps}});
}

void LiveViewServer::PublishKeyframe(const LiveKeyframe& k) {
  const size_t n = std::min(k.points_cam.size(), k.colors.size());
  const size_t budget = static_cast<size_t>(impl_->options.max_points_per_keyframe);
  const size_t stride = n > budget ? (n + budget - 1) / budget : 1;
  std::vector<float> xyz;
  std::vector<uint8_t> rgb;
  for (size_t i = 0; i < n; i += stride) {
    if (!k.points_cam[i].allFinite()) continue;
    xyz.insert(xyz.end(), k.points_cam[i].data(), k.points_cam[i].data() + 3);
    rgb.insert(rgb.end(), k.colors[i].begin(), k.colors[i].end());
  }
  const int64_t count = static_cast<int64_t>(xyz.size() / 3);
  nlohmann::json data = {{"view", k.view}, {"pose", Pose12(k.world_from_cam)}, {"count", count}};
  nlohmann::json without = data;
  without["count"] = 0;
  data["points"] = Base64(xyz.data(), xyz.size() * sizeof(float));
  data["colors"] = Base64(rgb.data(), rgb.size());
  {
    std::lock_guard<std::mutex> lock(impl_->mutex);
    ++impl_->keyframes;
    impl_->points += count;
  }
  impl_->Add("keyframe", data, count, &without);
}

void LiveViewServer::PublishPoses(const std::vector<Eigen::Matrix4d>& world_from_cam,
                                  const std::vector<int64_t>& keyframe_views) {
  std::vector<float> positions;
  for (const Eigen::Matrix4d& m : world_from_cam) {
    for (int r = 0; r < 3; ++r) positions.push_back(static_cast<float>(m(r, 3)));
  }
  nlohmann::json keyframes = nlohmann::json::array();
  for (const int64_t v : keyframe_views) {
    if (v >= 0 && static_cast<size_t>(v) < world_from_cam.size()) {
      keyframes.push_back({{"view", v}, {"pose", Pose12(world_from_cam[static_cast<size_t>(v)])}});
    }
  }
  impl_->Add("poses", {{"views", world_from_cam.size()}, {"positions", Base64(positions.data(), positions.size() * 4)},
                       {"keyframes", keyframes}});
}

void LiveViewServer::PublishDone(const std::string& summary_json, bool report_written) {
  nlohmann::json summary;
  try {
    summary = nlohmann::json::parse(summary_json);
  } catch (const nlohmann::json::exception&) {
    summary = summary_json;
  }
  {
    std::lock_guard<std::mutex> lock(impl_->mutex);
    impl_->done = true;
  }
  impl_->Add("done", {{"summary", summary}, {"report", report_written}});
}

void LiveViewServer::Stop(double drain_s) {
  Impl& s = *impl_;
  {
    std::unique_lock<std::mutex> lock(s.mutex);
    if (s.stopped) return;
    s.stopped = true;
    s.changed.notify_all();
    // Streams end once they sent everything (their providers see `stopped`).
    s.changed.wait_for(lock, std::chrono::duration<double>(std::max(drain_s, 0.0)),
                       [&] { return s.active_streams == 0; });
  }
  s.server.stop();
  if (s.listener.joinable()) s.listener.join();
}

int64_t LiveViewServer::events_published() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return static_cast<int64_t>(impl_->next_id);
}

int64_t LiveViewServer::requests_served() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->requests;
}

}  // namespace scal3r
