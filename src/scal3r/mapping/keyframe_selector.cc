#include "scal3r/mapping/keyframe_selector.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <nanoflann.hpp>

#include "scal3r/util/logging.h"

namespace scal3r {

namespace {

// Direction bin of `point` seen from `center` (world axes).
int DirectionBin(const Eigen::Vector3d& point, const Eigen::Vector3d& center, int divider) {
  const Eigen::Vector3d d = point - center;
  const Eigen::Vector3d u = d / std::max(d.norm(), 1e-5);
  const double theta = std::clamp(std::acos(std::clamp(u.z(), -1.0, 1.0)) / M_PI, 1e-5, 1.0 - 1e-5);
  const double phi = std::clamp(std::atan2(u.y(), u.x()) / M_PI, -1.0 + 1e-5, 1.0 - 1e-5);
  return static_cast<int>(std::floor(divider * theta)) +
         divider * (static_cast<int>(std::floor(divider * phi)) + divider);
}

struct PointCloud {
  std::vector<Eigen::Vector3d> points;
  size_t kdtree_get_point_count() const { return points.size(); }
  double kdtree_get_pt(size_t i, size_t dim) const { return points[i](static_cast<Eigen::Index>(dim)); }
  template <class Box>
  bool kdtree_get_bbox(Box&) const { return false; }
};

using Tree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, PointCloud>,
                                                 PointCloud, 3>;

}  // namespace

class KeyframeSelector::BinTrees {
 public:
  explicit BinTrees(int num_bins) : clouds(static_cast<size_t>(num_bins)), trees(static_cast<size_t>(num_bins)) {}
  std::vector<PointCloud> clouds;
  std::vector<std::unique_ptr<Tree>> trees;
  size_t total = 0;
};

bool KeyframeSelectorOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(num_init_frames, 0);
  SCAL3R_CHECK_OPTION_GT(overlap_threshold, 0.0);
  SCAL3R_CHECK_OPTION_GT(overlap_percentile, 0.0);
  SCAL3R_CHECK_OPTION_LE(overlap_percentile, 100.0);
  SCAL3R_CHECK_OPTION_GE(quadrant_divider, 1);
  return true;
}

KeyframeSelector::KeyframeSelector(const KeyframeSelectorOptions& options)
    : options_(options) {
  SCAL3R_THROW_CHECK(options_.Check()) << "invalid KeyframeSelectorOptions";
  RebuildTrees();
}

KeyframeSelector::~KeyframeSelector() = default;

std::vector<frame_t> KeyframeSelector::stored_views() const {
  std::vector<frame_t> views;
  for (const auto& [view, points] : stored_) {
    (void)points;
    views.push_back(view);
  }
  return views;
}

void KeyframeSelector::Save(BinaryWriter& w) const {
  w.Tag("keyframe_selector");
  w.Put<uint64_t>(stored_.size());
  for (const auto& [view, stored] : stored_) {
    w.Put(view);
    w.Put<uint8_t>(stored.init);
    w.Put<uint64_t>(stored.bins.size());
    for (const std::vector<Eigen::Vector3d>& bin : stored.bins) {
      w.Put<uint64_t>(bin.size());
      for (const Eigen::Vector3d& p : bin) w.PutArray(p.data(), 3);
    }
  }
}

void KeyframeSelector::Load(BinaryReader& r) {
  r.Expect("keyframe_selector");
  stored_.clear();
  const uint64_t views = r.GetCount(sizeof(frame_t) + 1 + sizeof(uint64_t));
  const size_t num_bins = static_cast<size_t>(2 * options_.quadrant_divider * options_.quadrant_divider);
  for (uint64_t i = 0; i < views; ++i) {
    const frame_t view = r.Get<frame_t>();
    StoredView& stored = stored_[view];
    stored.init = r.Get<uint8_t>() != 0;
    stored.bins.resize(r.GetCount(sizeof(uint64_t)));
    SCAL3R_THROW_CHECK(stored.bins.size() == num_bins)
        << r.name() << ": keyframe points in " << stored.bins.size() << " direction bins, the options give "
        << num_bins;
    for (std::vector<Eigen::Vector3d>& bin : stored.bins) {
      bin.resize(r.GetCount(3 * sizeof(double)));
      for (Eigen::Vector3d& p : bin) r.GetArray(p.data(), 3);
    }
  }
  RebuildTrees();
}

void KeyframeSelector::RebuildTrees() {
  const int num_bins = 2 * options_.quadrant_divider * options_.quadrant_divider;
  trees_ = std::make_unique<BinTrees>(num_bins);
  for (const auto& [view, stored] : stored_) {
    (void)view;
    for (size_t b = 0; b < stored.bins.size(); ++b) {
      auto& cloud = trees_->clouds[b].points;
      cloud.insert(cloud.end(), stored.bins[b].begin(), stored.bins[b].end());
    }
  }
  for (size_t b = 0; b < trees_->clouds.size(); ++b) {
    trees_->total += trees_->clouds[b].points.size();
    if (trees_->clouds[b].points.empty()) continue;
    trees_->trees[b] = std::make_unique<Tree>(3, trees_->clouds[b], nanoflann::KDTreeSingleIndexAdaptorParams(10));
    trees_->trees[b]->buildIndex();
  }
}

KeyframeDecision KeyframeSelector::Process(frame_t view, const std::vector<Eigen::Vector3f>& points_in_cam,
                                           const std::vector<float>& confidence,
                                           const Rigid3d& world_from_cam, double median_confidence,
                                           const std::vector<frame_t>& buffer_views) {
  SCAL3R_THROW_CHECK(points_in_cam.size() == confidence.size())
      << "keyframe selection: " << points_in_cam.size() << " points but " << confidence.size()
      << " confidences";
  const int divider = options_.quadrant_divider;
  const int num_bins = 2 * divider * divider;
  const Eigen::Vector3d center = world_from_cam.translation();
  // Confident points in world coordinates, with their depths.
  std::vector<Eigen::Vector3d> world;
  std::vector<double> depth;
  for (size_t i = 0; i < points_in_cam.size(); ++i) {
    if (!(confidence[i] > options_.min_confidence)) continue;
    const Eigen::Vector3d p = points_in_cam[i].cast<double>();
    world.push_back(world_from_cam * p);
    depth.push_back(p.z());
  }
  const auto store = [&] {
    StoredView stored;
    stored.bins.resize(static_cast<size_t>(num_bins));
    stored.init = view < options_.num_init_frames;
    for (const Eigen::Vector3d& P : world) stored.bins[static_cast<size_t>(DirectionBin(P, center, divider))].push_back(P);
    stored_[view] = std::move(stored);
    RebuildTrees();
  };
  KeyframeDecision decision;
  if (view < options_.num_init_frames) {
    decision.is_keyframe = true;
    decision.overlap_score = std::numeric_limits<double>::quiet_NaN();
    if (!world.empty()) store();
    return decision;
  }
  if (world.empty()) return decision;  // never a keyframe
  // Forget the points of views that left the buffer (init views stay).
  bool dropped = false;
  for (auto it = stored_.begin(); it != stored_.end();) {
    if (!it->second.init && std::find(buffer_views.begin(), buffer_views.end(), it->first) == buffer_views.end()) {
      it = stored_.erase(it);
      dropped = true;
    } else {
      ++it;
    }
  }
  if (dropped) RebuildTrees();
  decision.num_points = static_cast<int64_t>(world.size());
  if (trees_->total == 0) {
    decision.overlap_score = std::numeric_limits<double>::infinity();
  } else {
    std::vector<double> distances(world.size());
    for (size_t i = 0; i < world.size(); ++i) {
      const int b = DirectionBin(world[i], center, divider);
      double d = std::numeric_limits<double>::infinity();
      if (trees_->trees[static_cast<size_t>(b)]) {
        unsigned int index = 0;  // nanoflann 1.4's index type
        double sq = 0.0;
        trees_->trees[static_cast<size_t>(b)]->knnSearch(world[i].data(), 1, &index, &sq);
        d = std::sqrt(sq);
      }
      if (options_.depth_normalize) d /= std::abs(depth[i]) + 1e-9;
      if (std::isinf(d)) d = std::numeric_limits<double>::max();
      distances[i] = d;
    }
    const int64_t n = static_cast<int64_t>(distances.size());
    int64_t k = static_cast<int64_t>(std::ceil(options_.overlap_percentile / 100.0 * static_cast<double>(n))) - 1;
    k = std::clamp<int64_t>(k, 0, n - 1);
    std::nth_element(distances.begin(), distances.begin() + k, distances.end());
    decision.overlap_score = distances[static_cast<size_t>(k)];
  }
  decision.is_keyframe =
      decision.overlap_score > options_.overlap_threshold && median_confidence > options_.min_confidence;
  if (decision.is_keyframe) store();
  return decision;
}

double LowerMedian(std::vector<float> values) {
  SCAL3R_THROW_CHECK(!values.empty()) << "median of an empty list";
  const size_t k = (values.size() - 1) / 2;
  std::nth_element(values.begin(), values.begin() + static_cast<long>(k), values.end());
  return values[k];
}

}  // namespace scal3r
