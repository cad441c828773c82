#include "scal3r/util/logging.h"

#include <string>

#include <gtest/gtest.h>

namespace scal3r {
namespace {

TEST(Logging, ThrowCheckThrowsErrorWithLocationAndMessage) {
  try {
    const int value = 3;
    SCAL3R_THROW_CHECK(value < 2) << "value " << value << " is too large";
    FAIL() << "SCAL3R_THROW_CHECK did not throw";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("logging_test.cc:"), std::string::npos) << what;
    EXPECT_NE(what.find("value 3 is too large"), std::string::npos) << what;
  }
}

TEST(Logging, ThrowCheckPassesWhenConditionHolds) {
  EXPECT_NO_THROW({ SCAL3R_THROW_CHECK(1 < 2) << "never"; });
}

TEST(Logging, ThrowAlwaysThrows) { EXPECT_THROW({ SCAL3R_THROW() << "x"; }, Error); }

struct ToyOptions {
  double threshold = 0.5;
  int count = 3;
  bool Check() const {
    SCAL3R_CHECK_OPTION_GT(threshold, 0.0);
    SCAL3R_CHECK_OPTION_GE(count, 1);
    return true;
  }
};

TEST(Logging, OptionChecksRejectViolations) {
  ToyOptions options;
  EXPECT_TRUE(options.Check());
  options.threshold = 0.0;
  EXPECT_FALSE(options.Check());
  options.threshold = 1.0;
  options.count = 0;
  EXPECT_FALSE(options.Check());
}

TEST(LoggingDeathTest, CheckAborts) {
  EXPECT_DEATH({ SCAL3R_CHECK(1 == 2) << "boom"; }, "check failed");
}

}  // namespace
}  // namespace scal3r
