// Smooth, seeded camera paths along a world's closed routes: circular fillets at the turns, a
// lane offset (cars drive on the right), speed variation, and hand-held or car-like wobble of
// position and orientation. Long sequences lap the route again and again, so places are revisited;
// the revisit pairs are listed as ground truth for loop closure. Every pose is checked against the
// world's obstacles (the path never enters geometry).
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "scal3r/render/world.h"

namespace scal3r {
namespace render {

class SplitMix64;

struct CameraPathOptions {
  std::string route;       // a key of World::routes; empty: the world's default
  int64_t frames = 300;
  double fps = 0.0;        // 0: 30 (hand-held) or 10 (car)
  double speed_mps = 0.0;  // 0: 0.8 (hand-held) or 8 (car)
  double wobble = 1.0;     // scale of the hand-held / car wobble (0: none)
  uint64_t seed = 0;

  bool Check() const;
};

class CameraPath {
 public:
  // Throws scal3r::Error for an unknown route, or when a pose comes closer to an obstacle than the
  // world's clearance (naming the frame).
  CameraPath(const World& world, const CameraPathOptions& options);

  int64_t size() const { return static_cast<int64_t>(world_from_cam_.size()); }
  double fps() const { return fps_; }
  double speed_mps() const { return speed_; }
  const std::string& route() const { return route_name_; }
  double lap_length_m() const { return length_; }
  double timestamp_s(int64_t i) const { return static_cast<double>(i) / fps_; }
  // world_from_cam of frame i (OpenCV camera axes in the z-up world).
  const Eigen::Matrix4d& world_from_cam(int64_t i) const { return world_from_cam_[static_cast<size_t>(i)]; }
  // The pose at any time (motion blur samples between frames).
  Eigen::Matrix4d PoseAt(double t) const;

  // Pairs (i, j), i < j - min_gap, of frames that see the same place: for each j the closest earlier
  // frame within `max_distance_m` (0: 0.6 indoor, 3 outdoor) whose optical axis is within
  // `max_angle_deg`. min_gap 0: a quarter lap.
  std::vector<std::pair<int64_t, int64_t>> Revisits(double max_distance_m = 0.0, double max_angle_deg = 25.0,
                                                    int64_t min_gap = 0) const;

 private:
  Eigen::Vector2d PointAt(double s) const;  // on the (offset) dense path, s modulo the lap

  // A sum of three seeded sinusoids (peak |value| <= amplitude), a smooth function of time.
  struct Wobble {
    double a[3] = {0, 0, 0}, f[3] = {0, 0, 0}, phi[3] = {0, 0, 0};
    double operator()(double t) const;
    // Seeded frequencies in [f_lo, f_hi] Hz and phases, amplitude / 3 each.
    static Wobble Make(SplitMix64* rng, double amplitude, double f_lo, double f_hi);
  };

  bool car_ = false;
  double fps_ = 30, speed_ = 1, length_ = 0, eye_height_ = 1.5, look_ahead_ = 0.5;
  double default_revisit_distance_ = 0.6;
  std::string route_name_;
  std::vector<Eigen::Vector2d> points_;  // dense closed path (5 cm)
  std::vector<double> arc_;              // arc length at each point; arc_.back() = length_ at the closing point
  Wobble speed_wobble_, lateral_, height_, yaw_, pitch_, roll_;  // metres / radians
  double pitch0_ = 0, bob_ = 0;  // mean pitch; step bob amplitude (1.8 Hz)
  std::vector<Eigen::Matrix4d> world_from_cam_;
};

}  // namespace render
}  // namespace scal3r
