#include "scal3r/util/process_tuning.h"

#include <sys/resource.h>

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include <gtest/gtest.h>

namespace scal3r {
namespace {

bool TuningSwitchedOff() {
  const char* v = std::getenv("SCAL3R_TUNING");
  return v != nullptr && std::string(v) == "off";
}

long MinorFaults() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return usage.ru_minflt;
}

// Allocates, touches and frees `bytes`; returns the minor page faults it took.
long TouchFreshBlock(size_t bytes) {
  const long before = MinorFaults();
  char* p = static_cast<char*>(std::malloc(bytes));
  if (p == nullptr) return -1;
  std::memset(p, 1, bytes);
  asm volatile("" : : "g"(p) : "memory");  // the block is used: no allocation elision
  std::free(p);
  return MinorFaults() - before;
}

TEST(ProcessTuning, PreInitialiserSetTheLibrariesEnvironment) {
  if (TuningSwitchedOff()) GTEST_SKIP() << "SCAL3R_TUNING=off in the environment";
  const ProcessTuning t = GetProcessTuning();
  EXPECT_TRUE(t.enabled);
  // Set by scal3r unless the environment had it: either way, the process runs with a value.
  ASSERT_FALSE(t.omp_wait_policy.empty());
  if (t.omp_wait_policy_set) {
    EXPECT_EQ(t.omp_wait_policy, "PASSIVE");
  }
  if (t.openblas_coretype_set) {
    EXPECT_EQ(t.openblas_coretype, "SKYLAKEX");
  }
  EXPECT_TRUE(t.heap_keeps_memory);
  // The names a child must drop to run untuned: the marker and what was set.
  const std::vector<std::string> added = VariablesAddedByTuning();
  const auto listed = [&](const std::string& name) {
    return std::find(added.begin(), added.end(), name) != added.end();
  };
  EXPECT_EQ(listed("OMP_WAIT_POLICY"), t.omp_wait_policy_set);
  EXPECT_EQ(listed("OPENBLAS_CORETYPE"), t.openblas_coretype_set);
  EXPECT_EQ(listed("SCAL3R_TUNED_ENV"), t.omp_wait_policy_set || t.openblas_coretype_set);
  // Idempotent: a second call changes nothing.
  TuneProcessBeforeLibraries(nullptr, nullptr);
  EXPECT_EQ(GetProcessTuning().omp_wait_policy, t.omp_wait_policy);
}

TEST(ProcessTuning, FreedLargeBlocksAreReusedWithoutPageFaults) {
  if (TuningSwitchedOff()) GTEST_SKIP() << "SCAL3R_TUNING=off in the environment";
  // 128 MiB: far above glibc's largest dynamic mmap threshold (32 MiB), so with its defaults every
  // such block is a fresh mmap and each of its 32,768 pages faults again.
  const size_t bytes = size_t{128} << 20;
  const long pages = static_cast<long>(bytes / 4096);
  const long first = TouchFreshBlock(bytes);
  ASSERT_GE(first, 0);
  const long second = TouchFreshBlock(bytes);
  const long third = TouchFreshBlock(bytes);
  EXPECT_LT(second, pages / 50) << "first " << first;
  EXPECT_LT(third, pages / 50) << "first " << first;
}

}  // namespace
}  // namespace scal3r
