// scal3r eval ate|rpe: APE / RPE of an estimated trajectory against a reference, as evo_ape /
// evo_rpe compute them.
#include <cstdio>
#include <string>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "scal3r/eval/trajectory_evaluation.h"
#include "scal3r/exe/command.h"
#include "scal3r/util/file_util.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

struct EvalFlags {
  std::string gt;
  std::string est;
  std::string format = "tum";
  std::string align = "none";
  std::string json;
  bool rotation = false;
  double t_max_diff = 0.01;
  double t_offset = 0.0;
  // rpe only
  double delta = 1.0;
  std::string delta_unit = "frames";
  bool all_pairs = false;
};

void AddCommonFlags(CLI::App* app, EvalFlags* flags) {
  app->add_option("--gt", flags->gt, "Reference (ground-truth) trajectory file")->required();
  app->add_option("--est", flags->est, "Estimated trajectory file")->required();
  app->add_option("--format", flags->format,
                  "kitti (both KITTI, paired by line), tum (both TUM, associated by timestamp), "
                  "euroc (reference EuRoC CSV, estimate TUM)")
      ->check(CLI::IsMember({"kitti", "tum", "euroc"}))
      ->capture_default_str();
  app->add_option("--align", flags->align,
                  "Umeyama alignment of the estimate onto the reference: none, se3 (evo -a), "
                  "sim3 (evo -as)")
      ->check(CLI::IsMember({"none", "se3", "sim3"}))
      ->capture_default_str();
  app->add_flag("--rotation", flags->rotation,
                "Rotation angle error in degrees instead of the translation error");
  app->add_option("--t-max-diff", flags->t_max_diff,
                  "Largest timestamp difference of an associated pair, seconds (tum, euroc)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  app->add_option("--t-offset", flags->t_offset,
                  "Offset added to the estimate's timestamps, seconds (tum, euroc)")
      ->capture_default_str();
  app->add_option("--json", flags->json,
                  "Write {rmse, mean, median, std, min, max, sse, pairs, scale} to this file");
}

void PrintTable(const std::string& title, const TrajectoryEvaluation& evaluation,
                const EvalFlags& flags) {
  const TrajectoryMetricResult& r = evaluation.result;
  std::printf("%s\n", title.c_str());
  std::printf("  reference  %s (%zu poses)\n", flags.gt.c_str(), evaluation.num_reference_poses);
  std::printf("  estimate   %s (%zu poses)\n", flags.est.c_str(), evaluation.num_estimate_poses);
  if (evaluation.num_associated.has_value()) {
    std::printf("  associated %zu of %zu poses (max diff %g s, offset %g s)\n",
                *evaluation.num_associated, *evaluation.max_associated, flags.t_max_diff,
                flags.t_offset);
  }
  std::printf("  alignment  %s", ToString(r.alignment.mode).c_str());
  if (r.alignment.mode == AlignmentMode::kSim3) {
    std::printf(" (scale %.6f)", r.alignment.ref_from_est.scale());
  }
  std::printf("\n\n");
  const std::pair<const char*, double> rows[] = {
      {"rmse", r.stats.rmse}, {"mean", r.stats.mean}, {"median", r.stats.median},
      {"std", r.stats.std},   {"min", r.stats.min},   {"max", r.stats.max},
      {"sse", r.stats.sse}};
  for (const auto& [name, value] : rows) std::printf("  %8s  %.6f\n", name, value);
  std::printf("  %8s  %zu\n", "pairs", r.stats.count);
}

std::string ResultJson(const TrajectoryEvaluation& evaluation) {
  const TrajectoryMetricResult& r = evaluation.result;
  nlohmann::ordered_json json;
  json["rmse"] = r.stats.rmse;
  json["mean"] = r.stats.mean;
  json["median"] = r.stats.median;
  json["std"] = r.stats.std;
  json["min"] = r.stats.min;
  json["max"] = r.stats.max;
  json["sse"] = r.stats.sse;
  json["pairs"] = r.stats.count;
  json["scale"] = r.alignment.ref_from_est.scale();
  return json.dump(2) + "\n";
}

int RunMetric(TrajectoryMetric metric, const EvalFlags& flags) {
  TrajectoryEvaluationOptions options;
  options.metric = metric;
  options.format = TrajectoryFormatFromString(flags.format);
  const AlignmentMode alignment = AlignmentModeFromString(flags.align);
  const PoseRelation relation =
      flags.rotation ? PoseRelation::kRotationAngleDeg : PoseRelation::kTranslation;
  options.ape.alignment = alignment;
  options.ape.relation = relation;
  options.rpe.alignment = alignment;
  options.rpe.relation = relation;
  options.rpe.delta = flags.delta;
  options.rpe.delta_unit = DeltaUnitFromString(flags.delta_unit);
  options.rpe.all_pairs = flags.all_pairs;
  options.association.max_diff_s = flags.t_max_diff;
  options.association.offset_s = flags.t_offset;
  SCAL3R_THROW_CHECK(options.Check())
      << "invalid evaluation flags (see the message above; for rpe, --delta must be a positive "
         "whole number of frames, and --all-pairs needs --delta-unit frames)";

  const TrajectoryEvaluation evaluation = EvaluateTrajectoryFiles(flags.gt, flags.est, options);

  std::string title;
  if (metric == TrajectoryMetric::kApe) {
    title = "APE w.r.t. " + ToString(relation) + (flags.rotation ? " (deg)" : " (m)");
  } else {
    char delta[64];
    std::snprintf(delta, sizeof(delta), "%g", flags.delta);
    title = "RPE w.r.t. " + ToString(relation) + (flags.rotation ? " (deg)" : " (m)") +
            " for delta = " + delta + " (" + ToString(options.rpe.delta_unit) + ")" +
            (flags.all_pairs ? " using all pairs" : " using consecutive pairs");
  }
  PrintTable(title, evaluation, flags);
  if (!flags.json.empty()) {
    WriteFileAtomically(flags.json, ResultJson(evaluation));
    spdlog::info("wrote {}", flags.json);
  }
  return kExitSuccess;
}

}  // namespace

int RunEval(int argc, char** argv) {
  CLI::App app("Trajectory accuracy as evo computes it: APE (ATE) and RPE.", "scal3r eval");
  app.require_subcommand(1);
  int verbosity = 0;
  app.add_flag("-v,--verbose", verbosity, "More log output (repeat for debug)");

  EvalFlags ate_flags;
  CLI::App* ate = app.add_subcommand("ate", "Absolute pose error (evo_ape)");
  ate->alias("ape");
  AddCommonFlags(ate, &ate_flags);

  EvalFlags rpe_flags;
  CLI::App* rpe = app.add_subcommand("rpe", "Relative pose error (evo_rpe)");
  AddCommonFlags(rpe, &rpe_flags);
  rpe->add_option("--delta", rpe_flags.delta, "Pair distance in --delta-unit")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  rpe->add_option("--delta-unit", rpe_flags.delta_unit,
                  "frames, or m (travelled distance along the aligned estimate)")
      ->check(CLI::IsMember({"frames", "f", "m", "meters"}))
      ->capture_default_str();
  rpe->add_flag("--all-pairs", rpe_flags.all_pairs,
                "All pairs (i, i + delta) instead of consecutive pairs (frames only)");

  if (const auto code = ParseCommandLine(app, argc, argv)) return *code;
  InitLogging(verbosity > 0 ? 2 : 1);
  return RunGuarded([&] {
    if (ate->parsed()) return RunMetric(TrajectoryMetric::kApe, ate_flags);
    return RunMetric(TrajectoryMetric::kRpe, rpe_flags);
  });
}

}  // namespace scal3r
