#include "scal3r/eval/statistics.h"

#include <algorithm>
#include <cmath>

#include "scal3r/util/logging.h"

namespace scal3r {

ErrorStatistics ComputeErrorStatistics(const std::vector<double>& errors) {
  SCAL3R_THROW_CHECK(!errors.empty()) << "no errors to summarise";
  const double n = static_cast<double>(errors.size());
  ErrorStatistics stats;
  stats.count = errors.size();
  double sum = 0.0;
  double sum_sq = 0.0;
  for (const double e : errors) {
    sum += e;
    sum_sq += e * e;
  }
  stats.mean = sum / n;
  stats.sse = sum_sq;
  stats.rmse = std::sqrt(sum_sq / n);
  double var_sum = 0.0;
  for (const double e : errors) var_sum += (e - stats.mean) * (e - stats.mean);
  stats.std = std::sqrt(var_sum / n);
  const auto [min_it, max_it] = std::minmax_element(errors.begin(), errors.end());
  stats.min = *min_it;
  stats.max = *max_it;
  std::vector<double> sorted = errors;
  const size_t mid = sorted.size() / 2;
  std::nth_element(sorted.begin(), sorted.begin() + static_cast<long>(mid), sorted.end());
  const double upper = sorted[mid];
  if (sorted.size() % 2 == 1) {
    stats.median = upper;
  } else {
    const double lower = *std::max_element(sorted.begin(), sorted.begin() + static_cast<long>(mid));
    stats.median = 0.5 * (lower + upper);
  }
  return stats;
}

}  // namespace scal3r
