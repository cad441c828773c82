#include "scal3r/eval/statistics.h"

#include <cmath>

#include <gtest/gtest.h>

#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

TEST(ErrorStatistics, MatchesNumpyDefinitions) {
  const ErrorStatistics s = ComputeErrorStatistics({3.0, 1.0, 4.0, 1.0, 5.0, 9.0});
  EXPECT_EQ(s.count, 6u);
  EXPECT_DOUBLE_EQ(s.mean, 23.0 / 6.0);
  EXPECT_DOUBLE_EQ(s.median, 3.5);  // mean of the two middle values 3 and 4
  EXPECT_DOUBLE_EQ(s.min, 1.0);
  EXPECT_DOUBLE_EQ(s.max, 9.0);
  EXPECT_DOUBLE_EQ(s.sse, 133.0);
  EXPECT_DOUBLE_EQ(s.rmse, std::sqrt(133.0 / 6.0));
  // Population standard deviation (ddof = 0).
  const double mean = 23.0 / 6.0;
  double var = 0.0;
  for (double e : {3.0, 1.0, 4.0, 1.0, 5.0, 9.0}) var += (e - mean) * (e - mean);
  EXPECT_DOUBLE_EQ(s.std, std::sqrt(var / 6.0));
}

TEST(ErrorStatistics, OddCountMedianIsMiddle) {
  EXPECT_DOUBLE_EQ(ComputeErrorStatistics({5.0, 1.0, 3.0}).median, 3.0);
  EXPECT_DOUBLE_EQ(ComputeErrorStatistics({2.0}).std, 0.0);
}

TEST(ErrorStatistics, EmptyIsAnError) { EXPECT_THROW(ComputeErrorStatistics({}), Error); }

}  // namespace
}  // namespace scal3r
