// Process memory and a monotonic timer, for benchmarks and reports (Linux /proc).
#pragma once

#include <chrono>
#include <cstdint>

namespace scal3r {

// Resident set size now (VmRSS), in bytes; 0 if unavailable.
int64_t CurrentRssBytes();
// Peak resident set size of the process so far (VmHWM), in bytes; 0 if unavailable.
int64_t PeakRssBytes();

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
