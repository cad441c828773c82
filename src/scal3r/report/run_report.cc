#include "scal3r/report/run_report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include <nlohmann/json.hpp>

#include "scal3r/eval/trajectory_evaluation.h"
#include "scal3r/io/ply_writer.h"
#include "scal3r/io/run_cameras.h"
#include "scal3r/report/report_page.h"
#include "scal3r/report/svg_plot.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/string_util.h"

namespace scal3r {
namespace {

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const double pos = q * (v.size() - 1);
  const size_t i = static_cast<size_t>(std::floor(pos));
  const size_t j = std::min(i + 1, v.size() - 1);
  return v[i] + (pos - i) * (v[j] - v[i]);
}

// Two plot axes: the largest spreads ("top" view) and the largest with the smallest ("side").
struct ViewAxes {
  int a = 0, b = 2, c = 1;
};
ViewAxes ChooseAxes(const Trajectory& t) {
  double spread[3] = {0, 0, 0};
  for (int k = 0; k < 3; ++k) {
    double lo = 1e300, hi = -1e300;
    for (const auto& m : t.world_from_cam) {
      lo = std::min(lo, m(k, 3));
      hi = std::max(hi, m(k, 3));
    }
    spread[k] = t.world_from_cam.empty() ? 0 : hi - lo;
  }
  int order[3] = {0, 1, 2};
  std::sort(order, order + 3, [&](int i, int j) { return spread[i] > spread[j]; });
  return {order[0], order[1], order[2]};
}

const char* kAxisName[3] = {"x", "y", "z"};

SvgSeries PositionSeries(const std::string& name, const std::string& color, const Trajectory& t, int u, int v,
                         const std::vector<size_t>* only = nullptr, bool markers = false) {
  SvgSeries s;
  s.name = name;
  s.color = color;
  s.markers_only = markers;
  auto add = [&](size_t i) {
    s.x.push_back(t.world_from_cam[i](u, 3));
    s.y.push_back(t.world_from_cam[i](v, 3));
  };
  if (only != nullptr) {
    for (const size_t i : *only) {
      if (i < t.size()) add(i);
    }
  } else {
    for (size_t i = 0; i < t.size(); ++i) add(i);
  }
  return s;
}

// The viewer: decodes the embedded cloud, draws points, trajectory and frusta, OrbitControls.
// body[data-viewer] says how far it got (ready / no-webgl / missing), body[data-errors] counts
// script errors: what the browser test reads.
const char* kViewerJs = R"JS(
(function () {
  const body = document.body;
  const D = window.SCAL3R_DATA;
  const el = document.getElementById('viewer');
  function bytes(s) { const b = atob(s); const u = new Uint8Array(b.length); for (let i = 0; i < b.length; ++i) u[i] = b.charCodeAt(i); return u; }
  let renderer;
  try { renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true }); }
  catch (e) { body.dataset.viewer = 'no-webgl'; el.textContent = 'WebGL is not available: ' + e.message; return; }
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  renderer.setSize(el.clientWidth, el.clientHeight);
  renderer.setClearColor(0x1e1e24);
  el.appendChild(renderer.domElement);
  const scene = new THREE.Scene();
  const root = new THREE.Group();
  root.rotation.x = Math.PI;  // OpenCV world (y down, z forward) -> three.js (y up)
  scene.add(root);
  const colors = THREE.VertexColors !== undefined ? THREE.VertexColors : true;
  if (D.count > 0) {
    const g = new THREE.BufferGeometry();
    g.setAttribute('position', new THREE.BufferAttribute(new Float32Array(bytes(D.points).buffer), 3));
    g.setAttribute('color', new THREE.BufferAttribute(bytes(D.colors), 3, true));
    root.add(new THREE.Points(g, new THREE.PointsMaterial({ size: D.point_size, vertexColors: colors })));
  }
  const line = (flat, color, segments) => {
    const g = new THREE.BufferGeometry();
    g.setAttribute('position', new THREE.BufferAttribute(new Float32Array(flat), 3));
    const m = new THREE.LineBasicMaterial({ color: color });
    root.add(segments ? new THREE.LineSegments(g, m) : new THREE.Line(g, m));
  };
  if (D.trajectory.length >= 6) line(D.trajectory, 0xffaa00, false);
  if (D.frusta.length >= 6) line(D.frusta, 0x4fb0ff, true);
  if (D.loops.length >= 6) line(D.loops, 0xff3355, true);
  const center = new THREE.Vector3(D.center[0], -D.center[1], -D.center[2]);
  const camera = new THREE.PerspectiveCamera(60, el.clientWidth / el.clientHeight, D.extent * 1e-3, D.extent * 100);
  camera.position.set(center.x + 0.4 * D.extent, center.y + 0.9 * D.extent, center.z + 0.9 * D.extent);
  const controls = new THREE.OrbitControls(camera, renderer.domElement);
  controls.target.copy(center);
  controls.update();
  const render = () => renderer.render(scene, camera);
  controls.addEventListener('change', render);
  window.addEventListener('resize', () => {
    camera.aspect = el.clientWidth / el.clientHeight; camera.updateProjectionMatrix();
    renderer.setSize(el.clientWidth, el.clientHeight); render();
  });
  render();
  body.dataset.viewer = 'ready';
})();
)JS";

}  // namespace

bool ReportHasViewer() {
#ifdef SCAL3R_REPORT_THREE_JS
  return true;
#else
  return false;
#endif
}

bool ReportOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(max_viewer_points, 0);
  SCAL3R_CHECK_OPTION_GE(max_time_diff_s, 0.0);
  return !run_dir.empty();
}

ReportSummary WriteRunReport(const ReportOptions& options) {
  SCAL3R_THROW_CHECK(options.Check()) << "invalid ReportOptions";
  const std::filesystem::path& dir = options.run_dir;
  SCAL3R_THROW_CHECK(std::filesystem::is_directory(dir)) << dir.string() << ": run folder not found";
  const auto run_json = dir / "run.json";
  SCAL3R_THROW_CHECK(std::filesystem::is_regular_file(run_json)) << run_json.string() << ": not found (not a run folder?)";
  nlohmann::json run;
  try {
    run = nlohmann::json::parse(ReadFileToString(run_json));
  } catch (const nlohmann::json::exception& e) {
    SCAL3R_THROW_CHECK(false) << run_json.string() << ": not valid JSON (" << e.what() << ")";
  }
  const auto trajectory_path = dir / "trajectory.tum";
  SCAL3R_THROW_CHECK(std::filesystem::is_regular_file(trajectory_path)) << trajectory_path.string() << ": not found";
  const Trajectory trajectory = ReadTumTrajectory(trajectory_path);
  SCAL3R_THROW_CHECK(trajectory.size() > 0) << trajectory_path.string() << ": no poses";
  ReportSummary summary;
  summary.path = options.out.empty() ? dir / "report.html" : options.out;
  summary.viewer = ReportHasViewer();

  // Per view: timings, memory, keyframes, loops; views map to trajectory rows (an overlap view
  // repeats its frame).
  std::vector<double> view_x, forward_ms, keyframe_ms, pgo_ms, loop_ms, total_ms, rss;
  std::vector<size_t> keyframe_rows;
  std::vector<std::pair<size_t, size_t>> loop_rows;
  std::vector<size_t> row_of_view;
  const nlohmann::json frames = run.value("frames", nlohmann::json::array());
  int64_t last_frame = -1;
  size_t row = 0;
  for (size_t v = 0; v < frames.size(); ++v) {
    const auto& f = frames[v];
    const int64_t frame = f.value("frame", static_cast<int64_t>(v));
    if (v > 0 && frame != last_frame) ++row;
    last_frame = frame;
    row_of_view.push_back(row);
    view_x.push_back(static_cast<double>(v));
    forward_ms.push_back(1e3 * f.value("forward_s", 0.0));
    keyframe_ms.push_back(1e3 * f.value("keyframe_s", 0.0));
    pgo_ms.push_back(1e3 * f.value("pgo_s", 0.0));
    loop_ms.push_back(1e3 * f.value("loop_s", 0.0));
    total_ms.push_back(forward_ms.back() + keyframe_ms.back() + pgo_ms.back() + loop_ms.back());
    rss.push_back(f.value("rss_mib", std::nan("")));
    if (f.value("keyframe", false)) keyframe_rows.push_back(row);
    for (const auto& l : f.value("loops", nlohmann::json::array())) {
      const size_t q = l.at(0).get<size_t>(), p = l.at(1).get<size_t>();
      if (q < row_of_view.size() && p < row_of_view.size()) loop_rows.emplace_back(row_of_view[q], row_of_view[p]);
    }
  }

  // Ground truth: associated and Sim(3)-aligned as `scal3r eval ate --align sim3`.
  Trajectory est_plot = trajectory, gt_plot;
  std::vector<double> ate_x, ate;
  std::vector<size_t> est_row_of_pair;
  if (!options.ground_truth.empty()) {
    const Trajectory gt = ReadTrajectory(options.ground_truth, options.ground_truth_format);
    TrajectoryEvaluationOptions eo;
    eo.format = options.ground_truth_format;
    eo.ape.alignment = AlignmentMode::kSim3;
    eo.association.max_diff_s = options.max_time_diff_s;
    const TrajectoryEvaluation ev = EvaluateTrajectories(gt, trajectory, eo);
    summary.ate_rmse = ev.result.stats.rmse;
    if (options.ground_truth_format == TrajectoryFormat::kKitti) {
      gt_plot = gt;
      est_plot = ApplyAlignment(trajectory, ev.result.alignment.ref_from_est);
      for (size_t i = 0; i < trajectory.size(); ++i) est_row_of_pair.push_back(i);
    } else {
      AssociationOptions ao;
      ao.max_diff_s = options.max_time_diff_s;
      const AssociationResult a = AssociateTrajectories(gt, trajectory, ao);
      gt_plot = a.reference;
      est_plot = ApplyAlignment(a.estimate, ev.result.alignment.ref_from_est);
      est_row_of_pair = a.estimate_indices;
    }
    for (size_t k = 0; k < ev.result.errors.size(); ++k) {
      ate_x.push_back(static_cast<double>(k < est_row_of_pair.size() ? est_row_of_pair[k] : k));
      ate.push_back(ev.result.errors[k]);
    }
  }
  // Keyframes and loops in plot rows (through the association when there is ground truth).
  auto plot_rows = [&](const std::vector<size_t>& rows) {
    if (est_row_of_pair.empty()) return rows;
    std::vector<size_t> out;
    for (const size_t r : rows) {
      const auto it = std::find(est_row_of_pair.begin(), est_row_of_pair.end(), r);
      if (it != est_row_of_pair.end()) out.push_back(static_cast<size_t>(it - est_row_of_pair.begin()));
    }
    return out;
  };
  const std::vector<size_t> kf_plot = plot_rows(keyframe_rows);

  std::ostringstream html;
  html << "<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>scal3r run report: " << HtmlEscape(dir.string())
       << "</title><style>" << ReportStyle() << "</style></head><body data-viewer=\"" << (summary.viewer ? "pending" : "missing")
       << "\" data-errors=\"0\">";
  html << "<script>window.addEventListener('error', function () { document.body.dataset.errors = "
          "String(Number(document.body.dataset.errors) + 1); });</script>";
  html << "<h1>scal3r run report</h1><div class=\"note\">" << HtmlEscape(std::filesystem::absolute(dir).string())
       << "</div>";

  // Summary.
  html << "<h2>Summary</h2><table>";
  const nlohmann::json s = run.value("summary", nlohmann::json::object());
  for (const auto& item : s.items()) {
    html << "<tr><th>" << HtmlEscape(item.key()) << "</th><td>" << HtmlEscape(item.value().dump()) << "</td></tr>";
  }
  if (summary.ate_rmse) {
    html << "<tr><th>ATE RMSE (Sim(3), m)</th><td>" << FormatNumber("%.4f", *summary.ate_rmse) << " against "
         << HtmlEscape(options.ground_truth.string()) << "</td></tr>";
  }
  html << "</table>";

  // Trajectory.
  const ViewAxes ax = ChooseAxes(gt_plot.size() > 0 ? gt_plot : est_plot);
  html << "<h2>Trajectory</h2><div class=\"plots\">";
  for (int view = 0; view < 2; ++view) {
    const int u = ax.a, v = view == 0 ? ax.b : ax.c;
    std::vector<SvgSeries> series;
    if (gt_plot.size() > 0) series.push_back(PositionSeries("ground truth", "#888", gt_plot, u, v));
    series.push_back(PositionSeries(gt_plot.size() > 0 ? "estimate (Sim(3)-aligned)" : "estimate", "#e67e00",
                                    est_plot, u, v));
    SvgSeries kf = PositionSeries("keyframes", "#1f77b4", est_plot, u, v, &kf_plot, true);
    series.push_back(kf);
    bool first_loop = true;
    for (const auto& [q, p] : loop_rows) {
      const std::vector<size_t> pair = plot_rows({q, p});
      if (pair.size() != 2) continue;
      SvgSeries l = PositionSeries(first_loop ? "loop closures" : "", "#d62728", est_plot, u, v, &pair);
      first_loop = false;
      series.push_back(l);
    }
    SvgPlotOptions po;
    po.title = view == 0 ? "Top view" : "Side view";
    po.x_label = std::string(kAxisName[u]) + " (m)";
    po.y_label = std::string(kAxisName[v]) + " (m)";
    po.equal_aspect = true;
    html << SvgLinePlot(series, po);
  }
  html << "</div><div class=\"note\">" << trajectory.size() << " poses, " << keyframe_rows.size() << " keyframes, "
       << loop_rows.size() << " accepted loop closures. Axes: the two widest extents of the "
       << (gt_plot.size() > 0 ? "ground truth" : "trajectory") << " (top) and the widest with the narrowest (side).</div>";

  if (!ate.empty()) {
    SvgPlotOptions po;
    po.title = "ATE along the sequence (Sim(3)-aligned, translation)";
    po.x_label = "frame";
    po.y_label = "error (m)";
    SvgSeries e{"APE", "#d62728", ate_x, ate};
    html << "<h2>Accuracy</h2>" << SvgLinePlot({e}, po);
  }

  // Latency and memory.
  html << "<h2>Latency and memory</h2><div class=\"plots\">";
  {
    SvgPlotOptions po;
    po.title = "Per-view latency";
    po.x_label = "view";
    po.y_label = "ms";
    html << SvgLinePlot({{"forward", "#1f77b4", view_x, forward_ms},
                         {"keyframes", "#2ca02c", view_x, keyframe_ms},
                         {"PGO", "#ff7f0e", view_x, pgo_ms},
                         {"loops", "#9467bd", view_x, loop_ms}},
                        po);
    SvgPlotOptions pm;
    pm.title = "Resident memory";
    pm.x_label = "view";
    pm.y_label = "MiB";
    const std::string memory = SvgLinePlot({{"RSS", "#8c564b", view_x, rss}}, pm);
    html << (memory.empty() ? "<div class=\"note\">run.json has no per-view memory (older run)</div>" : memory);
  }
  html << "</div><table><tr><th>component</th><th>median (ms)</th><th>p99 (ms)</th><th>max (ms)</th></tr>";
  for (const auto& [name, values] : std::vector<std::pair<const char*, const std::vector<double>*>>{
           {"forward", &forward_ms}, {"keyframes", &keyframe_ms}, {"PGO", &pgo_ms}, {"loops", &loop_ms},
           {"total", &total_ms}}) {
    const double mx = values->empty() ? 0 : *std::max_element(values->begin(), values->end());
    html << "<tr><td>" << name << "</td><td>" << FormatNumber("%.2f", Percentile(*values, 0.5)) << "</td><td>"
         << FormatNumber("%.2f", Percentile(*values, 0.99)) << "</td><td>" << FormatNumber("%.2f", mx) << "</td></tr>";
  }
  html << "</table>";

  // The 3-D viewer.
  html << "<h2>Point cloud</h2>";
  std::vector<ColoredPoint> cloud;
  if (std::filesystem::is_regular_file(dir / "points.ply")) cloud = ReadPly(dir / "points.ply");
  summary.points = static_cast<int64_t>(cloud.size());
  const size_t stride = options.max_viewer_points > 0 && cloud.size() > static_cast<size_t>(options.max_viewer_points)
                            ? (cloud.size() + options.max_viewer_points - 1) / options.max_viewer_points
                            : 1;
  std::vector<float> positions;
  std::vector<uint8_t> colors;
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e300), hi = -lo;
  for (size_t i = 0; options.max_viewer_points > 0 && i < cloud.size(); i += stride) {
    if (!cloud[i].position.allFinite()) continue;
    for (int k = 0; k < 3; ++k) positions.push_back(cloud[i].position[k]);
    colors.insert(colors.end(), {cloud[i].r, cloud[i].g, cloud[i].b});
  }
  summary.viewer_points = static_cast<int64_t>(positions.size() / 3);
  for (const auto& m : trajectory.world_from_cam) {
    lo = lo.cwiseMin(m.topRightCorner<3, 1>());
    hi = hi.cwiseMax(m.topRightCorner<3, 1>());
  }
  // The view's centre and size from the points' 2nd-98th percentiles (outliers ignored).
  for (int k = 0; k < 3 && summary.viewer_points > 10; ++k) {
    std::vector<double> c;
    for (size_t i = k; i < positions.size(); i += 3) c.push_back(positions[i]);
    lo[k] = std::min(lo[k], Percentile(c, 0.02));
    hi[k] = std::max(hi[k], Percentile(c, 0.98));
  }
  const Eigen::Vector3d center = 0.5 * (lo + hi);
  const double extent = std::max((hi - lo).norm(), 1e-3);
  // Frusta of the keyframes (at most 2,000), from the median intrinsics when cameras.json exists.
  double half_w = std::tan(M_PI / 6), half_h = half_w * 0.75;
  if (std::filesystem::is_regular_file(dir / "cameras.json")) {
    const RunCameras cams = ReadRunCameras(dir / "cameras.json");
    if (cams.median_network.fx > 0 && cams.network_width > 0) {
      half_w = 0.5 * cams.network_width / cams.median_network.fx;
      half_h = 0.5 * cams.network_height / cams.median_network.fy;
    }
  }
  std::vector<float> frusta, path, loops;
  const double depth = 0.03 * extent;
  const size_t kf_stride = std::max<size_t>(1, keyframe_rows.size() / 2000 + 1);
  for (size_t n = 0; n < keyframe_rows.size(); n += kf_stride) {
    if (keyframe_rows[n] >= trajectory.size()) continue;
    const Eigen::Matrix4d& T = trajectory.world_from_cam[keyframe_rows[n]];
    const Eigen::Vector3d apex = T.topRightCorner<3, 1>();
    Eigen::Vector3d corner[4];
    const double sx[4] = {-1, 1, 1, -1}, sy[4] = {-1, -1, 1, 1};
    for (int c = 0; c < 4; ++c) {
      corner[c] = apex + T.topLeftCorner<3, 3>() * Eigen::Vector3d(sx[c] * half_w * depth, sy[c] * half_h * depth, depth);
    }
    auto seg = [&](const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
      for (int k = 0; k < 3; ++k) frusta.push_back(static_cast<float>(a[k]));
      for (int k = 0; k < 3; ++k) frusta.push_back(static_cast<float>(b[k]));
    };
    for (int c = 0; c < 4; ++c) {
      seg(apex, corner[c]);
      seg(corner[c], corner[(c + 1) % 4]);
    }
  }
  for (const auto& m : trajectory.world_from_cam) {
    for (int k = 0; k < 3; ++k) path.push_back(static_cast<float>(m(k, 3)));
  }
  for (const auto& [q, p] : loop_rows) {
    for (const size_t r : {q, p}) {
      for (int k = 0; k < 3; ++k) loops.push_back(static_cast<float>(trajectory.world_from_cam[r](k, 3)));
    }
  }
  if (summary.viewer) {
    html << "<div id=\"viewer\"></div><div class=\"note\">Drag to orbit, scroll to zoom, right-drag to pan. Showing "
         << summary.viewer_points << " of " << summary.points << " points"
         << (stride > 1 ? " (every " + std::to_string(stride) + "th)" : std::string()) << ", " << keyframe_rows.size()
         << " keyframe frusta (blue), the trajectory (orange), loop closures (red).</div>";
    nlohmann::json data;
    data["count"] = summary.viewer_points;
    data["points"] = Base64(positions.data(), positions.size() * sizeof(float));
    data["colors"] = Base64(colors.data(), colors.size());
    data["trajectory"] = path;
    data["frusta"] = frusta;
    data["loops"] = loops;
    data["center"] = {center.x(), center.y(), center.z()};
    data["extent"] = extent;
    data["point_size"] = std::max(extent / 600.0, 1e-4);
    html << "<script>window.SCAL3R_DATA = " << data.dump() << ";</script>";
    html << EmbeddedThreeJsScripts();
    html << "<script>" << kViewerJs << "</script>";
  } else {
    // No three.js in this build: a static top view of (a subsample of) the cloud.
    std::vector<double> px, py;
    for (size_t i = 0; i < positions.size() / 3; i += std::max<size_t>(1, positions.size() / 3 / 20000)) {
      px.push_back(positions[3 * i + ax.a]);
      py.push_back(positions[3 * i + ax.b]);
    }
    SvgSeries pts{"points", "#555", px, py, true, 0.8};
    SvgPlotOptions po;
    po.title = "Point cloud, top view (static: this build has no three.js; install libjs-three and rebuild)";
    po.x_label = kAxisName[ax.a];
    po.y_label = kAxisName[ax.b];
    po.equal_aspect = true;
    po.width = 800;
    po.height = 600;
    html << SvgLinePlot({pts}, po);
  }

  // Options.
  html << "<h2>Options</h2><details open><summary>run.json options</summary><table>";
  const nlohmann::json run_options = run.value("options", nlohmann::json::object());
  for (const auto& item : run_options.items()) {
    html << "<tr><th>" << HtmlEscape(item.key()) << "</th><td>" << HtmlEscape(item.value().dump()) << "</td></tr>";
  }
  html << "</table></details><div class=\"note\">Written by scal3r report. Self-contained: nothing is fetched.</div>"
       << "</body></html>\n";
  const std::string page = html.str();
  WriteFileAtomically(summary.path, page);
  summary.bytes = static_cast<int64_t>(page.size());
  return summary;
}

}  // namespace scal3r
