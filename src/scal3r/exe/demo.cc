// scal3r demo: the embedded model (or --weights) on a held-out synthetic loop, run four ways on the
// same rendered frames — the backbone's own absolute poses (global anchor), the pure chain of
// relative poses, Scal3R with the online pose graph, and with loop closure when a loop model is
// given — and scored against the rendered ground truth: ATE (Sim(3) Umeyama, RMSE), RPE
// (translation and rotation after the same alignment; delta 1 frame in the table, 1, 5 and 10 in
// demo.json) and frames/s, as a table on stdout, demo.json and demo.md. --state-update both runs
// every variant a second time with TTT3R's state update (names suffixed _ttt3r; ratios stay
// against the first global anchor and chain).
#include <cstdio>
#include <string>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "scal3r/eval/trajectory_evaluation.h"
#include "scal3r/exe/command.h"
#include "scal3r/nn/torch_util.h"
#include "scal3r/io/model_metadata.h"
#include "scal3r/pipeline/reconstruction.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"
#include "scal3r/util/string_util.h"

namespace scal3r {
namespace {

struct Variant {
  std::string name, description;
  bool relative_pose = true, pgo = true, loops = false;
  bool ttt3r = false;  // TTT3R's state update (nn/state_update.h) instead of CUT3R's
};

struct VariantResult {
  std::string name, description;
  bool ttt3r = false;
  bool ran = false;
  std::string skipped_why;
  double ate = 0.0, rpe_trans = 0.0, rpe_rot_deg = 0.0, fps = 0.0;
  std::vector<std::pair<int, std::pair<double, double>>> rpe_by_gap;  // gap -> (translation, rotation deg)
  int64_t frames = 0, keyframes = 0, loops = 0;
};

const int kGaps[] = {1, 5, 10};

double Score(const std::filesystem::path& gt, const std::filesystem::path& est, TrajectoryMetric metric,
             PoseRelation relation, double delta = 1.0) {
  TrajectoryEvaluationOptions e;
  e.metric = metric;
  e.format = TrajectoryFormat::kTum;
  e.ape.alignment = AlignmentMode::kSim3;
  e.ape.relation = relation;
  e.rpe.alignment = AlignmentMode::kSim3;
  e.rpe.relation = relation;
  e.rpe.delta = delta;
  return EvaluateTrajectoryFiles(gt, est, e).result.stats.rmse;
}

// The network input of a model trained here (128x96 for files without it).
std::pair<int, int> ModelInputSize(const std::filesystem::path& weights) {
  const ModelMetadata m = ReadModelMetadata(weights);
  if (m.input_width > 0) return {m.input_width, m.input_height};
  return {128, 96};
}

}  // namespace

int RunDemo(int argc, char** argv) {
  CLI::App app("The embedded demonstration model on a held-out synthetic loop: the backbone's own poses, the "
               "relative-pose chain, online PGO and PGO + loop closure, scored against the rendered ground truth.",
               "scal3r demo");
  std::string world = "indoor";
  int frames = 1000;
  double fps = 0.0;
  uint64_t seed = 1001;
  std::filesystem::path weights, loop_weights, out = "scal3r_demo";
  int threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  std::string state_update = "cut3r";
  app.add_option("--world", world, "indoor (ring of rooms) or outdoor (streets, figure-8 route)")
      ->check(CLI::IsMember({"indoor", "outdoor"}))->capture_default_str();
  app.add_option("--frames", frames, "Frames of the loop")->check(CLI::Range(8, 1000000))->capture_default_str();
  app.add_option("--fps", fps, "Frame rate of the rendered camera (default: 10 indoors, so that 1,000 frames lap "
                 "the ring of rooms once and a half; 30 outdoors)")->check(CLI::PositiveNumber);
  app.add_option("--seed", seed, "World seed (seeds >= 1000 are never used in the embedded model's training)")
      ->capture_default_str();
  app.add_option("--weights", weights, "Model (default: the embedded one, models/" + std::string(kEmbeddedModelFile) + ")");
  app.add_option("--loop-weights", loop_weights, "Loop-descriptor model for the PGO + loops variant (default "
                 "with the embedded model: models/" + std::string(kEmbeddedLoopModelFile) + "; without one that variant is skipped)");
  app.add_option("--out", out, "Output folder: one run folder per variant, demo.json, demo.md")->capture_default_str();
  app.add_option("--state-update", state_update, "The backbone's state update: cut3r, ttt3r (TTT3R's weighted update, "
                 "attn mode, bias 0), or both (every variant twice, on the same frames)")
      ->check(CLI::IsMember({"cut3r", "ttt3r", "both"}))->capture_default_str();
  app.add_option("--threads", threads, "Intra-op threads (default: all cores)")->check(CLI::PositiveNumber);
  if (const auto code = ParseCommandLine(app, argc, argv)) return *code;
  nn::SetComputeThreads(threads);
  return RunGuarded([&] {
    if (weights.empty()) {
      weights = FindModelFile(kEmbeddedModelFile);
      if (loop_weights.empty()) {
        // No embedded loop model: the loop variant is skipped and says why.
        loop_weights = TryFindModelFile(kEmbeddedLoopModelFile).value_or(std::filesystem::path());
      }
    }
    SCAL3R_THROW_CHECK(std::filesystem::is_regular_file(weights)) << weights.string() << ": weights not found";
    SCAL3R_THROW_CHECK(loop_weights.empty() || std::filesystem::is_regular_file(loop_weights))
        << loop_weights.string() << ": loop weights not found";
    const auto [W, H] = ModelInputSize(weights);
    if (fps <= 0.0) fps = world == "indoor" ? 10.0 : 30.0;
    char fps_text[32];
    std::snprintf(fps_text, sizeof(fps_text), "%g", fps);
    const std::string input = "synth:" + world + "?seed=" + std::to_string(seed) + "&frames=" + std::to_string(frames) +
                              "&size=" + std::to_string(W) + "x" + std::to_string(H) + "&fps=" + fps_text;
    std::printf("scal3r demo: %s with %s\n", input.c_str(), weights.string().c_str());
    const std::vector<Variant> base_variants = {
        {"global_anchor", "backbone's own absolute poses", false, false, false},
        {"chain", "relative poses chained (no pose graph)", true, false, false},
        {"pgo", "Scal3R: online pose graph", true, true, false},
        {"pgo_loops", "Scal3R: pose graph + loop closure", true, true, true},
    };
    std::vector<Variant> variants;
    for (const bool ttt3r : {false, true}) {
      if ((ttt3r && state_update == "cut3r") || (!ttt3r && state_update == "ttt3r")) continue;
      for (Variant v : base_variants) {
        v.ttt3r = ttt3r;
        if (ttt3r) {
          v.name += "_ttt3r";
          v.description += ", TTT3R state update";
        }
        variants.push_back(v);
      }
    }
    std::vector<VariantResult> results;
    for (const Variant& v : variants) {
      VariantResult r;
      r.name = v.name;
      r.description = v.description;
      r.ttt3r = v.ttt3r;
      if (v.loops && loop_weights.empty()) {
        r.skipped_why = "no loop model (--loop-weights)";
        results.push_back(r);
        continue;
      }
      ReconstructionOptions o;
      o.input = input;
      o.weights = weights;
      o.out = out / v.name;
      o.backbone = ResolveBackbone(o);
      ApplyReconstructionPreset("default", o.backbone, &o);
      o.relative_pose = v.relative_pose;
      if (v.ttt3r) o.state_update.rule = nn::StateUpdateRule::kTtt3r;
      o.pipeline.enable_pgo = v.pgo;
      if (v.loops) o.loop_weights = loop_weights;
      o.report = true;  // out/<variant>/report.html against the rendered ground truth
      ProgressLine progress("scal3r demo " + v.name);
      const ReconstructionSummary s =
          RunReconstruction(o, [&](int64_t done, int64_t total) { progress.Update(done, total); });
      r.ran = true;
      r.frames = s.frames;
      r.keyframes = s.keyframes;
      r.loops = s.loops;
      r.fps = s.seconds > 0 ? static_cast<double>(s.frames) / s.seconds : 0.0;
      const auto gt = o.out / "groundtruth.tum", est = o.out / "trajectory.tum";
      r.ate = Score(gt, est, TrajectoryMetric::kApe, PoseRelation::kTranslation);
      r.rpe_trans = Score(gt, est, TrajectoryMetric::kRpe, PoseRelation::kTranslation);
      r.rpe_rot_deg = Score(gt, est, TrajectoryMetric::kRpe, PoseRelation::kRotationAngleDeg);
      for (const int gap : kGaps) {
        if (gap >= r.frames) continue;  // no pair that far apart
        r.rpe_by_gap.push_back({gap, {Score(gt, est, TrajectoryMetric::kRpe, PoseRelation::kTranslation, gap),
                                      Score(gt, est, TrajectoryMetric::kRpe, PoseRelation::kRotationAngleDeg, gap)}});
      }
      results.push_back(r);
    }
    const double anchor = results[0].ran ? results[0].ate : 0.0;
    const double chain = results[1].ran ? results[1].ate : 0.0;
    std::string table = "| variant | ATE (m, Sim(3)) | ATE / global anchor | ATE / chain | RPE trans (m) | RPE rot (deg) | "
                        "loops | frames/s |\n|---|---|---|---|---|---|---|---|\n";
    nlohmann::ordered_json json;
    json["input"] = input;
    json["weights"] = weights.string();
    json["variants"] = nlohmann::ordered_json::array();
    for (const VariantResult& r : results) {
      char row[512];
      if (r.ran) {
        std::snprintf(row, sizeof(row), "| %s (%s) | %.3f | %.2f | %.2f | %.4f | %.3f | %lld | %.1f |\n", r.name.c_str(),
                      r.description.c_str(), r.ate, anchor > 0 ? r.ate / anchor : 0.0, chain > 0 ? r.ate / chain : 0.0,
                      r.rpe_trans, r.rpe_rot_deg, static_cast<long long>(r.loops), r.fps);
      } else {
        std::snprintf(row, sizeof(row), "| %s (%s) | skipped: %s | | | | | | |\n", r.name.c_str(), r.description.c_str(),
                      r.skipped_why.c_str());
      }
      table += row;
      nlohmann::ordered_json j = {{"name", r.name}, {"description", r.description}, {"ran", r.ran},
                                  {"state_update", r.ttt3r ? "ttt3r" : "cut3r"}};
      if (r.ran) {
        j["ate_rmse"] = r.ate;
        j["ate_over_global_anchor"] = anchor > 0 ? r.ate / anchor : 0.0;
        j["ate_over_chain"] = chain > 0 ? r.ate / chain : 0.0;
        j["rpe_trans_rmse"] = r.rpe_trans;
        j["rpe_rot_deg_rmse"] = r.rpe_rot_deg;
        nlohmann::ordered_json gaps = nlohmann::ordered_json::object();
        for (const auto& [gap, e] : r.rpe_by_gap) {
          gaps[std::to_string(gap)] = {{"trans_rmse", e.first}, {"rot_deg_rmse", e.second}};
        }
        j["rpe_by_gap"] = gaps;
        j["fps"] = r.fps;
        j["frames"] = r.frames;
        j["keyframes"] = r.keyframes;
        j["loops"] = r.loops;
      } else {
        j["skipped"] = r.skipped_why;
      }
      json["variants"].push_back(j);
    }
    std::printf("\n%s\n", table.c_str());
    WriteFileAtomically(out / "demo.json", json.dump(2) + "\n");
    WriteFileAtomically(out / "demo.md", "# scal3r demo: " + input + "\n\n" + table);
    std::printf("outputs in %s: demo.json, demo.md, one run folder per variant (with report.html)\n",
                out.string().c_str());
    return kExitSuccess;
  });
}

}  // namespace scal3r
