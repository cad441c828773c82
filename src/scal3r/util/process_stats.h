// Process memory, a monotonic timer and the BLAS thread count, for benchmarks and reports (Linux).
#pragma once

#include <chrono>
#include <cstdint>

namespace scal3r {

// Resident set size now (VmRSS), in bytes; 0 if unavailable.
int64_t CurrentRssBytes();
// Peak resident set size of the process so far (VmHWM), in bytes; 0 if unavailable.
int64_t PeakRssBytes();

// Sets OpenBLAS's thread count for the whole process (it has no per-thread setting) and returns
// the previous one; -1 (and nothing changes) when the process's BLAS is not OpenBLAS. For
// processes whose only BLAS user is the pose-graph solver (scal3r pgo, bench pgo): CHOLMOD's
// supernodal factorisation calls BLAS on blocks so small that OpenBLAS's helper threads only
// spin (measured: 71 vs 62 ms per factorisation, and the other core busy).
int SetOpenBlasThreads(int threads);

// Seconds since construction (steady clock).
class Timer {
 public:
  Timer() : start_(std::chrono::steady_clock::now()) {}
  void Restart() { start_ = std::chrono::steady_clock::now(); }
  double ElapsedSeconds() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  }

 private:
  std::chrono::steady_clock::time_point start_;
};

}  // namespace scal3r
