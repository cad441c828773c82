#include "scal3r/io/association.h"

#include <algorithm>
#include <cmath>

#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

// Index of the first minimum of |stamps[k] - query| (numpy argmin semantics).
class NearestStamp {
 public:
  explicit NearestStamp(const std::vector<double>& stamps)
      : stamps_(stamps), sorted_(std::is_sorted(stamps.begin(), stamps.end())) {}

  size_t Find(double query) const {
    if (!sorted_) return Linear(query);
    // Candidates: the last stamp below the query and the first at or above it. Equal stamps are
    // resolved to their first occurrence, which is what a linear first-minimum scan returns.
    const auto it = std::lower_bound(stamps_.begin(), stamps_.end(), query);
    size_t best = stamps_.size();
    double best_diff = 0.0;
    const auto consider = [&](size_t k) {
      // Walk back to the first of a run of equal stamps.
      while (k > 0 && stamps_[k - 1] == stamps_[k]) --k;
      const double diff = std::abs(stamps_[k] - query);
      if (best == stamps_.size() || diff < best_diff || (diff == best_diff && k < best)) {
        best = k;
        best_diff = diff;
      }
    };
    const size_t upper = static_cast<size_t>(it - stamps_.begin());
    if (upper > 0) consider(upper - 1);
    if (upper < stamps_.size()) consider(upper);
    return best;
  }

 private:
  size_t Linear(double query) const {
    size_t best = 0;
    double best_diff = std::abs(stamps_[0] - query);
    for (size_t k = 1; k < stamps_.size(); ++k) {
      const double diff = std::abs(stamps_[k] - query);
      if (diff < best_diff) {
        best = k;
        best_diff = diff;
      }
    }
    return best;
  }

  const std::vector<double>& stamps_;
  const bool sorted_;
};

}  // namespace

bool AssociationOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(max_diff_s, 0.0);
  SCAL3R_CHECK_OPTION_LT(std::abs(offset_s), 1e300);
  return true;
}

AssociationResult AssociateTrajectories(const Trajectory& reference, const Trajectory& estimate,
                                        const AssociationOptions& options) {
  SCAL3R_THROW_CHECK(options.Check()) << "invalid AssociationOptions";
  SCAL3R_THROW_CHECK(reference.has_timestamps() && estimate.has_timestamps())
      << "timestamp association needs timestamps in both trajectories";
  SCAL3R_THROW_CHECK(!reference.empty() && !estimate.empty())
      << "cannot associate an empty trajectory";

  std::vector<double> estimate_stamps = estimate.timestamps_s;
  for (double& t : estimate_stamps) t += options.offset_s;

  // The longer trajectory is matched to the shorter one.
  const bool estimate_longer = estimate_stamps.size() > reference.timestamps_s.size();
  const std::vector<double>& short_stamps =
      estimate_longer ? reference.timestamps_s : estimate_stamps;
  const std::vector<double>& long_stamps =
      estimate_longer ? estimate_stamps : reference.timestamps_s;
  const NearestStamp nearest(long_stamps);

  std::vector<size_t> short_indices;
  std::vector<size_t> long_indices;
  for (size_t i = 0; i < short_stamps.size(); ++i) {
    const size_t j = nearest.Find(short_stamps[i]);
    if (std::abs(long_stamps[j] - short_stamps[i]) <= options.max_diff_s) {
      short_indices.push_back(i);
      long_indices.push_back(j);
    }
  }
  SCAL3R_THROW_CHECK(!short_indices.empty())
      << "found no matching timestamps between reference and estimate with max. time diff "
      << options.max_diff_s << " s and time offset " << options.offset_s << " s";

  AssociationResult result;
  result.max_possible = short_stamps.size();
  result.reference_indices = estimate_longer ? short_indices : long_indices;
  result.estimate_indices = estimate_longer ? long_indices : short_indices;
  result.reference = reference.Subset(result.reference_indices);
  Trajectory shifted = estimate;
  shifted.timestamps_s = std::move(estimate_stamps);
  result.estimate = shifted.Subset(result.estimate_indices);
  return result;
}

}  // namespace scal3r
