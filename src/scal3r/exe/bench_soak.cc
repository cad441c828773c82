// scal3r bench soak: a long `scal3r run` (PGO, keyframes, loop queries on) on a rendered sequence
// (synth:, lapping its route), once per memory mode in a fresh process each: "bounded" (the
// default run) and "keep-all" (--keep-all-state, the earlier behaviour) as the baseline of the
// same run. From each run's run.json (per-view RSS and timings) it reports windows of --window
// frames: the RSS at the window's end and the backend's per-frame latency (keyframe selection +
// pose graph + loop search; the backbone's forward pass and the loop descriptor's network are not
// the backend's) as median and p99.
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "scal3r/exe/bench_soak.h"
#include "scal3r/exe/command.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/process_stats.h"
#include "scal3r/util/string_util.h"

extern char** environ;

namespace scal3r {
namespace {

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  const size_t k = std::min(v.size() - 1, static_cast<size_t>(q * static_cast<double>(v.size())));
  std::nth_element(v.begin(), v.begin() + static_cast<long>(k), v.end());
  return v[k];
}

}  // namespace

int BenchSoak(const BenchSoakOptions& o) {
  SCAL3R_THROW_CHECK(o.frames >= 1 && o.window >= 1 && o.window <= o.frames)
      << "--frames and --window must be positive, --window at most --frames";
  const std::vector<std::string> modes = SplitString(o.modes, ',');
  for (const std::string& m : modes) {
    SCAL3R_THROW_CHECK(m == "bounded" || m == "keep-all") << "--modes: '" << m << "' is not bounded or keep-all";
  }
  const bool own_folder = o.out.empty();
  const std::filesystem::path root =
      own_folder ? std::filesystem::temp_directory_path() / ("scal3r-bench-soak-" + std::to_string(::getpid()))
                 : std::filesystem::path(o.out);
  std::filesystem::create_directories(root);
  const int threads = o.threads > 0 ? o.threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  const std::string input = "synth:" + o.world + "?seed=" + std::to_string(o.seed) + "&frames=" +
                            std::to_string(o.frames) + "&fps=10&size=128x96";
  std::printf("scal3r bench soak: %lld frames of %s, windows of %lld, %d thread(s), %s, weights %s\n",
              static_cast<long long>(o.frames), input.c_str(), static_cast<long long>(o.window), threads,
              o.precision.c_str(), o.weights.empty() ? "embedded" : o.weights.c_str());
  nlohmann::ordered_json json;
  json["frames"] = o.frames;
  json["window"] = o.window;
  json["input"] = input;
  json["threads"] = threads;
  json["precision"] = o.precision;
  json["modes"] = nlohmann::ordered_json::object();
  for (const std::string& mode : modes) {
    const std::filesystem::path out = root / mode;
    std::vector<std::string> args = {"scal3r", "run", "--input", input, "--out", out.string(), "--threads",
                                     std::to_string(threads), "--precision", o.precision};
    if (!o.weights.empty()) args.insert(args.end(), {"--weights", o.weights});
    if (!o.loop_weights.empty()) args.insert(args.end(), {"--loop-weights", o.loop_weights});
    if (mode == "keep-all") args.push_back("--keep-all-state");
    std::printf("\n[%s] scal3r run ... %s\n", mode.c_str(), mode == "keep-all" ? "--keep-all-state" : "");
    std::fflush(stdout);
    const Timer timer;
    const int code = WaitForChild(SpawnSelf(args, {}, "scal3r run"));
    SCAL3R_THROW_CHECK(code == 0) << "the " << mode << " run failed (exit " << code << "; its messages are above)";
    const double seconds = timer.ElapsedSeconds();
    const nlohmann::json run = nlohmann::json::parse(ReadFileToString(out / "run.json"));
    const nlohmann::json& frames = run.at("frames");
    nlohmann::ordered_json windows = nlohmann::ordered_json::array();
    std::printf("%-8s %9s %9s %13s %11s %12s\n", "window", "frames", "rss_mib", "backend_med", "backend_p99",
                "forward_med");
    std::vector<double> backend, forward;
    int64_t done = 0;
    for (size_t i = 0; i < frames.size(); ++i) {
      const nlohmann::json& f = frames[i];
      // The backend: keyframe selection, the pose graph, the loop search (not the networks).
      backend.push_back(1e3 * (f.at("keyframe_s").get<double>() + f.at("pgo_s").get<double>() +
                               f.at("loop_s").get<double>() - f.at("descriptor_s").get<double>()));
      forward.push_back(1e3 * f.at("forward_s").get<double>());
      ++done;
      if (done % o.window != 0 && i + 1 != frames.size()) continue;
      if (backend.size() < static_cast<size_t>(o.window) / 2 && !windows.empty()) break;  // a short tail
      const double rss = f.at("rss_mib").get<double>();
      nlohmann::ordered_json w = {{"frames", done},
                                  {"rss_mib", rss},
                                  {"backend_median_ms", Quantile(backend, 0.5)},
                                  {"backend_p99_ms", Quantile(backend, 0.99)},
                                  {"backend_max_ms", *std::max_element(backend.begin(), backend.end())},
                                  {"forward_median_ms", Quantile(forward, 0.5)}};
      std::printf("%-8zu %9lld %9.1f %10.3f ms %8.3f ms %9.2f ms\n", windows.size() + 1, static_cast<long long>(done),
                  rss, w["backend_median_ms"].get<double>(), w["backend_p99_ms"].get<double>(),
                  w["forward_median_ms"].get<double>());
      windows.push_back(w);
      backend.clear();
      forward.clear();
    }
    SCAL3R_THROW_CHECK(!windows.empty()) << out.string() << "/run.json: no frames";
    const nlohmann::ordered_json& first = windows.front();
    const nlohmann::ordered_json& last = windows.back();
    const double rss_growth = last["rss_mib"].get<double>() / first["rss_mib"].get<double>() - 1.0;
    const double p99_ratio = last["backend_p99_ms"].get<double>() / first["backend_p99_ms"].get<double>();
    const nlohmann::json& s = run.at("summary");
    std::printf("  RSS from the end of window 1 to the end: %+.1f %%; backend p99 last / first window: %.2fx; "
                "%lld keyframes, %lld loops, pose graph %lld views / %lld factors, %.1f frames/s, peak RSS %.1f MiB, "
                "%.0f s\n",
                100.0 * rss_growth, p99_ratio, static_cast<long long>(s.at("keyframes").get<int64_t>()),
                static_cast<long long>(s.at("loops").get<int64_t>()),
                static_cast<long long>(s.at("pose_graph_views").get<int64_t>()),
                static_cast<long long>(s.at("pose_graph_factors").get<int64_t>()), s.at("fps").get<double>(),
                s.at("peak_rss_mib").get<double>(), seconds);
    nlohmann::ordered_json m;
    m["windows"] = windows;
    m["rss_growth"] = rss_growth;
    m["backend_p99_ratio"] = p99_ratio;
    m["keyframes"] = s.at("keyframes");
    m["loops"] = s.at("loops");
    m["fps"] = s.at("fps");
    m["peak_rss_mib"] = s.at("peak_rss_mib");
    m["pose_graph_views"] = s.at("pose_graph_views");
    m["pose_graph_factors"] = s.at("pose_graph_factors");
    m["seconds"] = seconds;
    json["modes"][mode] = m;
  }
  if (json["modes"].contains("bounded")) json["windows"] = json["modes"]["bounded"]["windows"];
  if (json["modes"].contains("bounded") && json["modes"].contains("keep-all")) {
    const double a = json["modes"]["bounded"]["windows"].back()["rss_mib"].get<double>();
    const double b = json["modes"]["keep-all"]["windows"].back()["rss_mib"].get<double>();
    std::printf("\nRSS at the end, bounded / keep-all: %.1f / %.1f MiB = %.3f\n", a, b, a / b);
    json["final_rss_ratio"] = a / b;
  }
  if (!o.json.empty()) WriteFileAtomically(o.json, json.dump(2) + "\n");
  if (own_folder) std::filesystem::remove_all(root);
  return kExitSuccess;
}

}  // namespace scal3r
