// Every case of <data>/expected.json (evo 1.36.5's own numbers) is recomputed and compared:
// statistics to 1e-9 relative, pair counts and index pairs exactly, the alignment, and the
// per-pair errors of the errors file. <data> is $SCAL3R_TRAJECTORY_DATA, by default
// ../shared/data/trajectories. Every setting (format, alignment, relation, delta, association
// window) is read from the case, so any file of the same layout can be checked.
#include <cmath>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "scal3r/eval/trajectory_metrics.h"
#include "scal3r/io/association.h"
#include "scal3r/io/trajectory_io.h"
#include "scal3r/util/testing.h"

namespace scal3r {
namespace {

constexpr double kRelTol = 1e-9;

std::filesystem::path DataFolder() {
  return testing::DataDir("SCAL3R_TRAJECTORY_DATA", "data/trajectories");
}

void ExpectRelNear(double actual, double expected, const std::string& what) {
  const double tol = kRelTol * std::max(std::abs(expected), 1e-12);
  EXPECT_NEAR(actual, expected, tol) << what;
}

// Per-pair errors of an errors file: the last column of every non-comment line.
std::vector<double> ReadErrorsFile(const std::filesystem::path& path) {
  std::ifstream in(path);
  std::vector<double> errors;
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream s(line);
    double value = 0.0;
    double last = 0.0;
    while (s >> value) last = value;
    errors.push_back(last);
  }
  return errors;
}

PoseRelation RelationFromCase(const std::string& name) {
  if (name == "translation_part") return PoseRelation::kTranslation;
  if (name == "angle_deg") return PoseRelation::kRotationAngleDeg;
  if (name == "angle_rad") return PoseRelation::kRotationAngleRad;
  ADD_FAILURE() << "unknown pose relation " << name;
  return PoseRelation::kTranslation;
}

void CheckCase(const std::filesystem::path& folder, const std::string& name,
               const nlohmann::json& c, const nlohmann::json& defaults) {
  SCOPED_TRACE("case " + name + ": " + c.value("command", std::string()));
  const TrajectoryFormat format = TrajectoryFormatFromString(c.at("format").get<std::string>());
  // In evo's euroc mode the reference is the EuRoC CSV and the estimate a TUM file.
  Trajectory reference = ReadTrajectory(folder / c.at("reference").get<std::string>(), format);
  Trajectory estimate =
      ReadTrajectory(folder / c.at("estimate").get<std::string>(),
                     format == TrajectoryFormat::kEuroc ? TrajectoryFormat::kTum : format);
  if (c.contains("loaded_poses")) {
    for (const auto& [file, count] : c.at("loaded_poses").items()) {
      const size_t n = file == c.at("reference").get<std::string>() ? reference.size()
                                                                      : estimate.size();
      EXPECT_EQ(n, count.get<size_t>()) << file;
    }
  }
  if (format != TrajectoryFormat::kKitti) {
    AssociationOptions association;
    const nlohmann::json& a = c.contains("association") ? c.at("association") : defaults;
    association.max_diff_s = a.at("t_max_diff_s").get<double>();
    association.offset_s = a.at("t_offset_s").get<double>();
    const AssociationResult associated = AssociateTrajectories(reference, estimate, association);
    if (c.contains("association")) {
      EXPECT_EQ(associated.reference.size(), c["association"]["matched"].get<size_t>());
      EXPECT_EQ(associated.max_possible, c["association"]["max_possible"].get<size_t>());
    }
    reference = associated.reference;
    estimate = associated.estimate;
  }

  const AlignmentMode alignment = AlignmentModeFromString(c.at("alignment").get<std::string>());
  const PoseRelation relation = RelationFromCase(c.at("pose_relation").get<std::string>());
  TrajectoryMetricResult result;
  const std::string metric = c.at("metric").get<std::string>();
  if (metric == "ape") {
    ApeOptions options;
    options.alignment = alignment;
    options.relation = relation;
    result = ComputeApe(reference, estimate, options);
  } else {
    ASSERT_EQ(metric, "rpe");
    RpeOptions options;
    options.alignment = alignment;
    options.relation = relation;
    options.delta = c.at("delta").get<double>();
    options.delta_unit = DeltaUnitFromString(c.at("delta_unit").get<std::string>());
    options.all_pairs = c.value("all_pairs", false);
    result = ComputeRpe(reference, estimate, options);
  }

  EXPECT_EQ(result.stats.count, c.at("num_pairs").get<size_t>());
  const nlohmann::json& stats = c.at("stats");
  ExpectRelNear(result.stats.rmse, stats.at("rmse").get<double>(), "rmse");
  ExpectRelNear(result.stats.mean, stats.at("mean").get<double>(), "mean");
  ExpectRelNear(result.stats.median, stats.at("median").get<double>(), "median");
  ExpectRelNear(result.stats.std, stats.at("std").get<double>(), "std");
  ExpectRelNear(result.stats.min, stats.at("min").get<double>(), "min");
  ExpectRelNear(result.stats.max, stats.at("max").get<double>(), "max");
  ExpectRelNear(result.stats.sse, stats.at("sse").get<double>(), "sse");

  if (c.contains("alignment_result")) {
    const nlohmann::json& a = c.at("alignment_result");
    ExpectRelNear(result.alignment.ref_from_est.scale(), a.at("scale").get<double>(), "scale");
    const Eigen::Matrix3d R = result.alignment.ref_from_est.rotation().matrix();
    for (int r = 0; r < 3; ++r) {
      for (int k = 0; k < 3; ++k) {
        EXPECT_NEAR(R(r, k), a.at("rotation_row_major")[r][k].get<double>(), 1e-9);
      }
      EXPECT_NEAR(result.alignment.ref_from_est.translation()(r),
                  a.at("translation")[r].get<double>(), 1e-9);
    }
  } else {
    EXPECT_EQ(result.alignment.mode, AlignmentMode::kNone);
  }

  if (c.contains("pairs")) {
    const auto& pairs = c.at("pairs");
    ASSERT_EQ(result.pairs.size(), pairs.size());
    for (size_t k = 0; k < pairs.size(); ++k) {
      EXPECT_EQ(result.pairs[k].first, pairs[k][0].get<size_t>()) << "pair " << k;
      EXPECT_EQ(result.pairs[k].second, pairs[k][1].get<size_t>()) << "pair " << k;
    }
  }

  if (c.contains("errors_file")) {
    const std::vector<double> expected = ReadErrorsFile(folder / c.at("errors_file").get<std::string>());
    ASSERT_EQ(result.errors.size(), expected.size());
    size_t mismatches = 0;
    for (size_t k = 0; k < expected.size(); ++k) {
      const double tol = 1e-8 * std::max(std::abs(expected[k]), 1e-6);
      if (std::abs(result.errors[k] - expected[k]) > tol && mismatches++ < 5) {
        ADD_FAILURE() << "error " << k << ": " << result.errors[k] << " vs evo " << expected[k];
      }
    }
    EXPECT_EQ(mismatches, 0u);
  }
}

TEST(EvoParity, EveryExpectedCaseMatches) {
  const std::filesystem::path folder = DataFolder();
  SCAL3R_SKIP_IF_MISSING(folder / "expected.json");
  std::ifstream in(folder / "expected.json");
  const nlohmann::json expected = nlohmann::json::parse(in);
  const nlohmann::json& defaults = expected.at("evo_defaults_used");
  ASSERT_FALSE(expected.at("cases").empty());
  for (const auto& [name, c] : expected.at("cases").items()) CheckCase(folder, name, c, defaults);
}

}  // namespace
}  // namespace scal3r
