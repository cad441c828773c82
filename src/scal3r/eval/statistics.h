// Summary statistics of a list of per-pair errors, defined as evo (numpy) defines them.
#pragma once

#include <cstddef>
#include <vector>

namespace scal3r {

struct ErrorStatistics {
  double rmse = 0.0;    // sqrt(mean(e^2))
  double mean = 0.0;    // mean(e)
  double median = 0.0;  // numpy median: mean of the two middle values for an even count
  double std = 0.0;     // population standard deviation (ddof 0): sqrt(mean((e - mean)^2))
  double min = 0.0;
  double max = 0.0;
  double sse = 0.0;  // sum(e^2)
  size_t count = 0;  // number of errors
};

// Throws scal3r::Error for an empty list.
ErrorStatistics ComputeErrorStatistics(const std::vector<double>& errors);

}  // namespace scal3r
