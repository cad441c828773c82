#include "scal3r/render/camera_path.h"

#include <algorithm>
#include <cmath>
#include <unordered_map>

#include "scal3r/render/random.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace render {
namespace {

using V2 = Eigen::Vector2d;

double Cross(const V2& a, const V2& b) { return a.x() * b.y() - a.y() * b.x(); }

// Dense closed polyline of straight runs and circular fillets through the waypoints.
std::vector<V2> FilletPath(const std::vector<V2>& w, double radius, double step) {
  const size_t n = w.size();
  struct Corner {
    V2 t1, t2, centre;
    double r = 0, theta = 0, sign = 0;
    bool straight = true;
  };
  std::vector<Corner> corners(n);
  for (size_t k = 0; k < n; ++k) {
    const V2& prev = w[(k + n - 1) % n];
    const V2& p = w[k];
    const V2& next = w[(k + 1) % n];
    const V2 a = (p - prev).normalized(), b = (next - p).normalized();
    Corner& c = corners[k];
    c.t1 = c.t2 = p;
    const double theta = std::acos(std::clamp(a.dot(b), -1.0, 1.0));
    if (theta < 1e-3) continue;
    double d = radius * std::tan(0.5 * theta);
    d = std::min(d, 0.45 * std::min((p - prev).norm(), (next - p).norm()));
    c.straight = false;
    c.r = d / std::tan(0.5 * theta);
    c.theta = theta;
    c.sign = Cross(a, b) > 0 ? 1.0 : -1.0;  // +1 left turn
    c.t1 = p - a * d;
    c.t2 = p + b * d;
    const V2 left(-a.y(), a.x());
    c.centre = c.t1 + left * (c.sign * c.r);
  }
  std::vector<V2> out;
  for (size_t k = 0; k < n; ++k) {
    const Corner& c = corners[k];
    if (!c.straight) {
      const V2 r0 = c.t1 - c.centre;
      const double phi0 = std::atan2(r0.y(), r0.x());
      const int steps = std::max(2, static_cast<int>(std::ceil(c.r * c.theta / step)));
      for (int i = 0; i < steps; ++i) {
        const double phi = phi0 + c.sign * c.theta * i / steps;
        out.push_back(c.centre + c.r * V2(std::cos(phi), std::sin(phi)));
      }
    }
    const V2 from = c.t2, to = corners[(k + 1) % n].t1;
    const int steps = std::max(1, static_cast<int>(std::ceil((to - from).norm() / step)));
    for (int i = 0; i < steps; ++i) out.push_back(from + (to - from) * (static_cast<double>(i) / steps));
  }
  return out;
}

}  // namespace

bool CameraPathOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(frames, 1);
  SCAL3R_CHECK_OPTION_GE(fps, 0.0);
  SCAL3R_CHECK_OPTION_GE(speed_mps, 0.0);
  SCAL3R_CHECK_OPTION_GE(wobble, 0.0);
  return true;
}

CameraPath::CameraPath(const World& world, const CameraPathOptions& o) {
  SCAL3R_THROW_CHECK(o.Check()) << "invalid CameraPathOptions";
  route_name_ = o.route.empty() ? world.default_route : o.route;
  const auto it = world.routes.find(route_name_);
  if (it == world.routes.end()) {
    std::string names;
    for (const auto& [name, route] : world.routes) names += (names.empty() ? "" : ", ") + name;
    SCAL3R_THROW() << "unknown route '" << route_name_ << "' for the " << world.options.kind << " world (" << names << ")";
  }
  const Route& route = it->second;
  car_ = route.motion == "car";
  fps_ = o.fps > 0 ? o.fps : (car_ ? 10.0 : 30.0);
  speed_ = o.speed_mps > 0 ? o.speed_mps : (car_ ? 8.0 : 0.8);
  eye_height_ = route.eye_height_m;
  look_ahead_ = car_ ? 2.0 : 0.6;
  default_revisit_distance_ = car_ ? 3.0 : 0.6;

  const double step = 0.05;
  std::vector<V2> dense = FilletPath(route.waypoints, route.corner_radius_m, step);
  if (route.lane_offset_m != 0.0) {
    const size_t n = dense.size();
    std::vector<V2> shifted(n);
    for (size_t i = 0; i < n; ++i) {
      const V2 t = (dense[(i + 1) % n] - dense[(i + n - 1) % n]).normalized();
      shifted[i] = dense[i] + route.lane_offset_m * V2(t.y(), -t.x());
    }
    dense = std::move(shifted);
  }
  points_ = dense;
  arc_.resize(points_.size() + 1);
  arc_[0] = 0;
  for (size_t i = 0; i < points_.size(); ++i) arc_[i + 1] = arc_[i] + (points_[(i + 1) % points_.size()] - points_[i]).norm();
  length_ = arc_.back();

  SplitMix64 rng(HashCombine(o.seed, 0xCA3E));
  const double w = o.wobble;
  // Order: speed, lateral, height, yaw, pitch, roll (the seed's stream depends on it).
  const double speed_f = car_ ? 0.05 : 0.15;
  speed_wobble_ = Wobble::Make(&rng, 0.15 * speed_ / (2.0 * M_PI * speed_f * 1.5), speed_f, 1.5 * speed_f);
  lateral_ = Wobble::Make(&rng, w * (car_ ? 0.1 : 0.08), 0.05, 0.3);
  height_ = Wobble::Make(&rng, w * (car_ ? 0.02 : 0.04), 0.1, 0.5);
  yaw_ = Wobble::Make(&rng, w * (car_ ? 1.0 : 7.0) * M_PI / 180.0, 0.05, car_ ? 0.3 : 0.4);
  pitch_ = Wobble::Make(&rng, w * (car_ ? 0.6 : 3.0) * M_PI / 180.0, 0.1, 0.6);
  roll_ = Wobble::Make(&rng, w * (car_ ? 0.4 : 2.0) * M_PI / 180.0, 0.1, 0.6);
  pitch0_ = car_ ? 0.0 : -5.0 * M_PI / 180.0;
  bob_ = car_ ? 0.0 : 0.012 * w;

  world_from_cam_.reserve(static_cast<size_t>(o.frames));
  for (int64_t i = 0; i < o.frames; ++i) {
    world_from_cam_.push_back(PoseAt(timestamp_s(i)));
    const Eigen::Vector3d c = world_from_cam_.back().topRightCorner<3, 1>();
    const V2 p(c.x(), c.y());
    for (const Eigen::AlignedBox2d& box : world.obstacles) {
      SCAL3R_THROW_CHECK(DistanceToBox(box, p) >= world.clearance_m)
          << "camera path: frame " << i << " at (" << p.x() << ", " << p.y() << ") comes within "
          << DistanceToBox(box, p) << " m of an obstacle [" << box.min().transpose() << "] - [" << box.max().transpose()
          << "] (clearance " << world.clearance_m << " m)";
    }
    if (!world.walkable.empty()) {
      bool inside = false;
      for (const Eigen::AlignedBox2d& box : world.walkable) inside = inside || box.contains(p);
      SCAL3R_THROW_CHECK(inside) << "camera path: frame " << i << " at (" << p.x() << ", " << p.y() << ") leaves the rooms";
    }
    SCAL3R_THROW_CHECK(c.z() < world.ceiling_m) << "camera path: frame " << i << " above the ceiling";
  }
}

CameraPath::Wobble CameraPath::Wobble::Make(SplitMix64* rng, double amplitude, double f_lo, double f_hi) {
  Wobble w;
  for (int k = 0; k < 3; ++k) {
    w.a[k] = amplitude / 3.0;
    w.f[k] = rng->Uniform(f_lo, f_hi);
    w.phi[k] = rng->Uniform(0.0, 2.0 * M_PI);
  }
  return w;
}

double CameraPath::Wobble::operator()(double t) const {
  double v = 0;
  for (int k = 0; k < 3; ++k) v += a[k] * std::sin(2.0 * M_PI * f[k] * t + phi[k]);
  return v;
}

V2 CameraPath::PointAt(double s) const {
  s = std::fmod(s, length_);
  if (s < 0) s += length_;
  const size_t k = static_cast<size_t>(std::upper_bound(arc_.begin(), arc_.end(), s) - arc_.begin()) - 1;
  const size_t i = std::min(k, points_.size() - 1);
  const double seg = arc_[i + 1] - arc_[i];
  const double t = seg > 0 ? (s - arc_[i]) / seg : 0.0;
  return points_[i] + (points_[(i + 1) % points_.size()] - points_[i]) * t;
}

Eigen::Matrix4d CameraPath::PoseAt(double t) const {
  const double s = speed_ * t + speed_wobble_(t);
  const V2 p = PointAt(s);
  const V2 tangent = (PointAt(s + look_ahead_) - PointAt(s - look_ahead_)).normalized();
  const V2 right(tangent.y(), -tangent.x());
  const V2 q = p + right * lateral_(t);
  const double z = eye_height_ + height_(t) + bob_ * std::sin(2.0 * M_PI * 1.8 * t);
  const double yaw = std::atan2(tangent.y(), tangent.x()) + yaw_(t);
  const double pitch = pitch0_ + pitch_(t), roll = roll_(t);
  const Eigen::Vector3d f(std::cos(pitch) * std::cos(yaw), std::cos(pitch) * std::sin(yaw), std::sin(pitch));
  const Eigen::Vector3d r0 = f.cross(Eigen::Vector3d::UnitZ()).normalized();
  const Eigen::Vector3d d0 = f.cross(r0);
  const Eigen::Vector3d r = std::cos(roll) * r0 + std::sin(roll) * d0;
  const Eigen::Vector3d d = -std::sin(roll) * r0 + std::cos(roll) * d0;
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.block<3, 1>(0, 0) = r;
  T.block<3, 1>(0, 1) = d;
  T.block<3, 1>(0, 2) = f;
  T.block<3, 1>(0, 3) = Eigen::Vector3d(q.x(), q.y(), z);
  return T;
}

std::vector<std::pair<int64_t, int64_t>> CameraPath::Revisits(double max_distance_m, double max_angle_deg,
                                                              int64_t min_gap) const {
  const double r = max_distance_m > 0 ? max_distance_m : default_revisit_distance_;
  if (min_gap <= 0) min_gap = std::max<int64_t>(10, static_cast<int64_t>(0.25 * length_ / speed_ * fps_));
  const double cos_max = std::cos(max_angle_deg * M_PI / 180.0);
  auto key = [&](int64_t gx, int64_t gy) { return (gx * 73856093) ^ (gy * 19349663); };
  std::unordered_map<int64_t, std::vector<int64_t>> grid;
  std::vector<std::pair<int64_t, int64_t>> pairs;
  for (int64_t j = 0; j < size(); ++j) {
    // Insert the frame that just became old enough.
    const int64_t old = j - min_gap;
    if (old >= 0) {
      const Eigen::Vector3d c = world_from_cam(old).topRightCorner<3, 1>();
      grid[key(static_cast<int64_t>(std::floor(c.x() / r)), static_cast<int64_t>(std::floor(c.y() / r)))].push_back(old);
    }
    const Eigen::Vector3d cj = world_from_cam(j).topRightCorner<3, 1>();
    const Eigen::Vector3d fj = world_from_cam(j).block<3, 1>(0, 2);
    const int64_t gx = static_cast<int64_t>(std::floor(cj.x() / r)), gy = static_cast<int64_t>(std::floor(cj.y() / r));
    int64_t best = -1;
    double best_d = r;
    for (int64_t dx = -1; dx <= 1; ++dx) {
      for (int64_t dy = -1; dy <= 1; ++dy) {
        const auto cell = grid.find(key(gx + dx, gy + dy));
        if (cell == grid.end()) continue;
        for (const int64_t i : cell->second) {
          const double d = (world_from_cam(i).topRightCorner<3, 1>() - cj).norm();
          if (d < best_d && world_from_cam(i).block<3, 1>(0, 2).dot(fj) >= cos_max) {
            best_d = d;
            best = i;
          }
        }
      }
    }
    if (best >= 0) pairs.emplace_back(best, j);
  }
  return pairs;
}

}  // namespace render
}  // namespace scal3r
