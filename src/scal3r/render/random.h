// A small, portable, seeded random generator (SplitMix64): the same numbers on every platform and
// standard library, so that a synthetic world regenerates bit for bit from its seed.
#pragma once

#include <cmath>
#include <cstdint>

namespace scal3r {
namespace render {

class SplitMix64 {
 public:
  explicit SplitMix64(uint64_t seed) : state_(seed) {}
  uint64_t Next() {
    uint64_t z = (state_ += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  double Uniform() { return static_cast<double>(Next() >> 11) * (1.0 / 9007199254740992.0); }  // [0, 1)
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  uint64_t Below(uint64_t n) { return Next() % n; }
  // Standard normal (Box-Muller, one value per call).
  double Normal() {
    const double u1 = 1.0 - Uniform(), u2 = Uniform();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
  }

 private:
  uint64_t state_;
};

// A stateless hash of several integers, for per-pixel or per-frame randomness.
inline uint64_t HashCombine(uint64_t a, uint64_t b) {
  SplitMix64 m(a ^ (b * 0xD6E8FEB86659FD93ull + 0x9E3779B97F4A7C15ull));
  return m.Next();
}

}  // namespace render
}  // namespace scal3r
