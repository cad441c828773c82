// The renderer's geometry against analytic scenes and against itself across views: exact depth of
// a plane and a box, sky marking, reprojection of depth and colour between frames of the synthetic
// worlds, revisit pairs that really overlap, determinism.
#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

#include <gtest/gtest.h>

#include "scal3r/render/gl_renderer.h"
#include "scal3r/render/synth.h"
#include "scal3r/render/world.h"

namespace scal3r {
namespace render {
namespace {

Eigen::Matrix4d LookAlong(const Eigen::Vector3d& centre, double yaw, double pitch) {
  const Eigen::Vector3d f(std::cos(pitch) * std::cos(yaw), std::cos(pitch) * std::sin(yaw), std::sin(pitch));
  const Eigen::Vector3d r = f.cross(Eigen::Vector3d::UnitZ()).normalized();
  const Eigen::Vector3d d = f.cross(r);
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.block<3, 1>(0, 0) = r;
  T.block<3, 1>(0, 1) = d;
  T.block<3, 1>(0, 2) = f;
  T.block<3, 1>(0, 3) = centre;
  return T;
}

Intrinsics SmallCamera() {
  Intrinsics K;
  K.width = 160;
  K.height = 120;
  K.fx = 110.0;
  K.fy = 105.0;
  K.cx = 79.5 + 3.0;  // off-centre on purpose
  K.cy = 59.5 - 2.0;
  return K;
}

Eigen::Vector3d RayCam(const Intrinsics& K, double u, double v) { return {(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0}; }

TEST(RenderGeometry, PlaneDepthIsExact) {
  WorldOptions wo;
  wo.kind = "plane";
  wo.photo_textures = false;
  const World world = BuildWorld(wo);
  GlRenderer renderer(world.scene, RendererOptions{});
  const Intrinsics K = SmallCamera();
  for (const double yaw : {0.0, 0.35, -0.5}) {
    const Eigen::Matrix4d T = LookAlong(Eigen::Vector3d(0, 0.5, 1.0), yaw, 0.1);
    const RenderedFrame f = renderer.Render(K, T);
    double worst = 0;
    for (int v = 0; v < K.height; ++v) {
      for (int u = 0; u < K.width; ++u) {
        // The wall x = 5: x(z) = cx + z * (R row 0 . ray) = 5.
        const double slope = T.block<1, 3>(0, 0).dot(RayCam(K, u, v));
        const double expected = (5.0 - T(0, 3)) / slope;
        const float got = f.depth[static_cast<size_t>(v) * K.width + u];
        worst = std::max(worst, std::abs(got - expected) / expected);
      }
    }
    EXPECT_LT(worst, 1e-5) << "yaw " << yaw;
  }
}

// Ray against the box [3, 5] x [-1, 1] x [0, 2] and the ground z = 0 (|x|, |y| <= 50): the z of
// the first hit in the camera frame, and which surface (0 none, 1 ground, 2..7 box faces).
std::pair<double, int> CastBoxScene(const Eigen::Matrix4d& T, const Eigen::Vector3d& ray_cam) {
  const Eigen::Vector3d o = T.block<3, 1>(0, 3), d = T.topLeftCorner<3, 3>() * ray_cam;  // d scaled so that z_cam = t
  double best = std::numeric_limits<double>::infinity();
  int surface = 0;
  if (d.z() < 0) {
    const double t = -o.z() / d.z();
    const Eigen::Vector3d p = o + t * d;
    if (std::abs(p.x()) <= 50 && std::abs(p.y()) <= 50) {
      best = t;
      surface = 1;
    }
  }
  const Eigen::Vector3d lo(3, -1, 0), hi(5, 1, 2);
  double t0 = 0, t1 = std::numeric_limits<double>::infinity();
  int face = -1;
  for (int a = 0; a < 3; ++a) {
    if (std::abs(d[a]) < 1e-12) {
      if (o[a] < lo[a] || o[a] > hi[a]) t0 = std::numeric_limits<double>::infinity();
      continue;
    }
    double ta = (lo[a] - o[a]) / d[a], tb = (hi[a] - o[a]) / d[a];
    const int fa = 2 * a + (ta > tb ? 1 : 0);
    if (ta > tb) std::swap(ta, tb);
    if (ta > t0) {
      t0 = ta;
      face = fa;
    }
    t1 = std::min(t1, tb);
  }
  if (t0 <= t1 && t0 > 0 && t0 < best) {
    best = t0;
    surface = 2 + face;
  }
  return {surface == 0 ? -1.0 : best, surface};
}

TEST(RenderGeometry, BoxDepthMatchesRayCasting) {
  WorldOptions wo;
  wo.kind = "box";
  wo.photo_textures = false;
  const World world = BuildWorld(wo);
  GlRenderer renderer(world.scene, RendererOptions{});
  const Intrinsics K = SmallCamera();
  const Eigen::Matrix4d T = LookAlong(Eigen::Vector3d(0.2, 1.3, 1.4), -0.3, -0.05);
  const RenderedFrame f = renderer.Render(K, T);
  int compared = 0, sky = 0, bad = 0;
  for (int v = 1; v + 1 < K.height; ++v) {
    for (int u = 1; u + 1 < K.width; ++u) {
      const auto [expected, surface] = CastBoxScene(T, RayCam(K, u, v));
      bool interior = true;
      for (int dv = -1; dv <= 1; ++dv) {
        for (int du = -1; du <= 1; ++du) interior = interior && CastBoxScene(T, RayCam(K, u + du, v + dv)).second == surface;
      }
      if (!interior) continue;
      const float got = f.depth[static_cast<size_t>(v) * K.width + u];
      if (surface == 0) {
        ++sky;
        EXPECT_EQ(got, -1.0f) << "sky pixel (" << u << ", " << v << ")";
        continue;
      }
      ++compared;
      if (!(std::abs(got - expected) <= 1e-4 * expected)) ++bad;
    }
  }
  EXPECT_GT(compared, K.width * K.height / 2);
  EXPECT_GT(sky, 100);  // the horizon is in view
  EXPECT_EQ(bad, 0) << "of " << compared << " pixels";
}

SynthOptions CleanOptions(const std::string& world, uint64_t seed, int64_t frames) {
  SynthOptions o;
  o.world.kind = world;
  o.world.seed = seed;
  o.path.frames = frames;
  o.path.seed = seed;
  o.width = 160;
  o.height = 120;
  o.noise_sigma = 0;
  o.photometric_jitter = false;
  o.vignetting = false;
  return o;
}

struct Reprojection {
  int visible = 0;            // samples that land in view, unoccluded, on a planar neighbourhood
  int depth_ok = 0;           // ... whose depth agrees to 1e-4 relative
  double color_diff = 0;      // mean |rgb_i - rgb_j| over the visible samples (8-bit levels)
  double random_diff = 0;     // the same for unrelated pixel pairs (baseline)
  int inside = 0;             // samples that project inside frame j
  int agree_loose = 0;        // ... and agree in depth to 2 % (shared visible points)
  int samples = 0;
  std::vector<double> errors;  // relative depth errors of the visible samples
  double Quantile(double q) const {
    if (errors.empty()) return 0;
    std::vector<double> e = errors;
    std::sort(e.begin(), e.end());
    return e[static_cast<size_t>(q * (e.size() - 1))];
  }
};

Reprojection Reproject(const Intrinsics& K, const RenderedFrame& a, const Eigen::Matrix4d& Ta, const RenderedFrame& b,
                       const Eigen::Matrix4d& Tb, int samples, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> U(0, K.width - 1), V(0, K.height - 1);
  const Eigen::Matrix4d b_from_a = Tb.inverse() * Ta;
  Reprojection r;
  double color_sum = 0, random_sum = 0;
  auto depth_b = [&](int u, int v) { return b.depth[static_cast<size_t>(v) * K.width + u]; };
  for (int s = 0; s < samples; ++s) {
    const int u = U(rng), v = V(rng);
    const float d = a.depth[static_cast<size_t>(v) * K.width + u];
    if (!(d > 0)) continue;
    ++r.samples;
    const Eigen::Vector3d p = b_from_a.topLeftCorner<3, 3>() * (RayCam(K, u, v) * d) + b_from_a.topRightCorner<3, 1>();
    if (p.z() <= 0.05) continue;
    const double ub = K.fx * p.x() / p.z() + K.cx, vb = K.fy * p.y() / p.z() + K.cy;
    if (ub < 0 || vb < 0 || ub > K.width - 1.001 || vb > K.height - 1.001) continue;
    ++r.inside;
    const int u0 = static_cast<int>(ub), v0 = static_cast<int>(vb);
    const double fu = ub - u0, fv = vb - v0;
    const float d00 = depth_b(u0, v0), d10 = depth_b(u0 + 1, v0), d01 = depth_b(u0, v0 + 1), d11 = depth_b(u0 + 1, v0 + 1);
    const double nearest = depth_b(static_cast<int>(std::lround(ub)), static_cast<int>(std::lround(vb)));
    if (nearest > 0 && std::abs(nearest - p.z()) < 0.02 * p.z()) ++r.agree_loose;
    if (!(d00 > 0 && d10 > 0 && d01 > 0 && d11 > 0)) continue;
    // Inverse depth is affine in (u, v) on a plane: bilinear interpolation is exact there.
    const double i00 = 1 / d00, i10 = 1 / d10, i01 = 1 / d01, i11 = 1 / d11;
    if (std::abs(i00 + i11 - i10 - i01) > 1e-4 * i00) continue;  // not one plane
    // The 4 x 4 patch around the sample lies on one plane too (no curved mesh detail below the pixel
    // size): every second difference of the inverse depth along x and y vanishes.
    if (u0 < 1 || v0 < 1 || u0 + 2 >= K.width || v0 + 2 >= K.height) continue;
    bool planar = true;
    for (int a = -1; a <= 2 && planar; ++a) {
      for (int c = 0; c <= 1 && planar; ++c) {
        const float x0 = depth_b(u0 - 1 + c, v0 + a), x1 = depth_b(u0 + c, v0 + a), x2 = depth_b(u0 + 1 + c, v0 + a);
        const float y0 = depth_b(u0 + a, v0 - 1 + c), y1 = depth_b(u0 + a, v0 + c), y2 = depth_b(u0 + a, v0 + 1 + c);
        planar = x0 > 0 && x1 > 0 && x2 > 0 && y0 > 0 && y1 > 0 && y2 > 0 &&
                 std::abs(1 / x0 - 2 / x1 + 1 / x2) <= 1e-4 * i00 && std::abs(1 / y0 - 2 / y1 + 1 / y2) <= 1e-4 * i00;
      }
    }
    if (!planar) continue;
    const double inv = (1 - fv) * ((1 - fu) * i00 + fu * i10) + fv * ((1 - fu) * i01 + fu * i11);
    // Occluded in b. Decals (pictures 1 cm off the wall, rugs, zebra crossings) are real surfaces a
    // few millimetres in front of others: 1e-3 keeps them apart at indoor distances.
    if (std::abs(inv * p.z() - 1) > 1e-3) continue;
    ++r.visible;
    const double error = std::abs(1 / inv - p.z()) / p.z();
    r.errors.push_back(error);
    if (error <= 1e-4) ++r.depth_ok;
    double diff = 0, rdiff = 0;
    const int ur = U(rng), vr = V(rng);
    for (int c = 0; c < 3; ++c) {
      auto at = [&](const RenderedFrame& f, int x, int y) { return static_cast<double>(f.rgb[(static_cast<size_t>(y) * K.width + x) * 3 + c]); };
      const double cb = (1 - fv) * ((1 - fu) * at(b, u0, v0) + fu * at(b, u0 + 1, v0)) +
                        fv * ((1 - fu) * at(b, u0, v0 + 1) + fu * at(b, u0 + 1, v0 + 1));
      diff += std::abs(at(a, u, v) - cb) / 3;
      rdiff += std::abs(at(a, u, v) - at(b, ur, vr)) / 3;
    }
    color_sum += diff;
    random_sum += rdiff;
  }
  if (r.visible > 0) {
    r.color_diff = color_sum / r.visible;
    r.random_diff = random_sum / r.visible;
  }
  return r;
}

class WorldGeometry : public ::testing::TestWithParam<const char*> {};

TEST_P(WorldGeometry, DepthAndColourReprojectBetweenFrames) {
  SynthSequence s(CleanOptions(GetParam(), 7, 40));
  const Intrinsics& K = s.intrinsics();
  for (const auto& [i, j] : std::vector<std::pair<int, int>>{{0, 4}, {20, 23}, {30, 39}}) {
    const RenderedFrame a = s.RenderClean(i), b = s.RenderClean(j);
    const Reprojection r = Reproject(K, a, s.path().world_from_cam(i), b, s.path().world_from_cam(j), 8000, 17u + i);
    EXPECT_GT(r.visible, 500) << GetParam() << " frames " << i << ", " << j;
    EXPECT_LT(r.Quantile(0.5), 1e-5);
    EXPECT_GE(r.depth_ok, static_cast<int>(0.99 * r.visible))
        << GetParam() << " frames " << i << ", " << j << ": relative depth error median " << r.Quantile(0.5) << ", p99 "
        << r.Quantile(0.99) << ", max " << r.Quantile(1.0);
    EXPECT_LT(r.color_diff, 6.0) << GetParam() << " frames " << i << ", " << j;
    EXPECT_GT(r.random_diff, 3.0 * r.color_diff) << GetParam() << " frames " << i << ", " << j;
  }
}

TEST_P(WorldGeometry, RevisitPairsOverlap) {
  SynthOptions o = CleanOptions(GetParam(), 3, 0);
  o.path.frames = std::string(GetParam()) == "indoor" ? 3000 : 1200;  // more than one lap
  SynthSequence s(o);
  const auto& pairs = s.revisits();
  ASSERT_GT(pairs.size(), 50u) << GetParam();
  const size_t step = pairs.size() / 8;
  int checked = 0;
  for (size_t k = 0; k < pairs.size(); k += step) {
    const auto [i, j] = pairs[k];
    EXPECT_GE(j - i, 10);
    const RenderedFrame a = s.RenderClean(i), b = s.RenderClean(j);
    const Reprojection r = Reproject(s.intrinsics(), a, s.path().world_from_cam(i), b, s.path().world_from_cam(j), 3000, 5u);
    ASSERT_GT(r.samples, 0);
    EXPECT_GT(static_cast<double>(r.agree_loose) / r.samples, 0.3) << GetParam() << " revisit " << i << " " << j;
    ++checked;
  }
  EXPECT_GE(checked, 8);
  // Frames far apart in space do not overlap (the measure can fail).
  const RenderedFrame a = s.RenderClean(0);
  const int64_t half = static_cast<int64_t>(0.5 * s.path().lap_length_m() / s.path().speed_mps() * s.path().fps());
  const RenderedFrame b = s.RenderClean(half);
  const Reprojection far = Reproject(s.intrinsics(), a, s.path().world_from_cam(0), b, s.path().world_from_cam(half), 3000, 5u);
  EXPECT_LT(static_cast<double>(far.agree_loose) / far.samples, 0.1) << GetParam();
}

TEST_P(WorldGeometry, PathsKeepClearOfObstacles) {
  for (uint64_t seed = 0; seed < 6; ++seed) {
    SynthOptions o = CleanOptions(GetParam(), seed, 2000);
    const World world = BuildWorld(o.world);
    ASSERT_GT(world.obstacles.size(), 10u);
    for (const auto& [name, route] : world.routes) {
      CameraPathOptions po = o.path;
      po.route = name;
      const CameraPath path(world, po);  // throws on a collision
      double closest = 1e9;
      for (int64_t i = 0; i < path.size(); ++i) {
        const Eigen::Vector2d p = path.world_from_cam(i).block<2, 1>(0, 3);
        for (const auto& box : world.obstacles) closest = std::min(closest, DistanceToBox(box, p));
      }
      EXPECT_GE(closest, world.clearance_m) << GetParam() << " seed " << seed << " route " << name;
      // Smooth motion: no jumps between frames.
      for (int64_t i = 1; i < path.size(); ++i) {
        const double step = (path.world_from_cam(i).block<3, 1>(0, 3) - path.world_from_cam(i - 1).block<3, 1>(0, 3)).norm();
        ASSERT_LT(step, 1.3 * path.speed_mps() / path.fps()) << "frame " << i;
      }
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Worlds, WorldGeometry, ::testing::Values("indoor", "outdoor"));

TEST(RenderDeterminism, SameSeedSameFramesOtherSeedOtherFrames) {
  SynthOptions o;
  o.world.kind = "outdoor";
  o.world.seed = 11;
  o.path.frames = 12;
  o.width = 128;
  o.height = 96;
  SynthSequence a(o), b(o);
  const SynthFrame fa = a.Render(9), fb = b.Render(9);
  EXPECT_EQ(fa.image.pixels, fb.image.pixels);
  EXPECT_EQ(fa.depth, fb.depth);
  EXPECT_EQ(a.Render(9).image.pixels, fa.image.pixels);  // rendering again gives the same bytes
  o.world.seed = 12;
  SynthSequence c(o);
  EXPECT_NE(c.Render(9).image.pixels, fa.image.pixels);
  EXPECT_NE(a.Render(8).image.pixels, fa.image.pixels);
}

TEST(RenderEffects, NoiseHasTheRequestedSigmaAndEffectsSwitchOff) {
  SynthOptions o = CleanOptions("indoor", 2, 5);
  o.noise_sigma = 2.0;
  SynthSequence s(o);
  const SynthFrame noisy = s.Render(3);
  const RenderedFrame clean = s.RenderClean(3);
  double sum = 0, sum2 = 0;
  int n = 0;
  for (size_t p = 0; p < clean.rgb.size(); ++p) {
    if (clean.rgb[p] < 10 || clean.rgb[p] > 245) continue;  // away from clipping
    const double d = static_cast<double>(noisy.image.pixels[p]) - clean.rgb[p];
    sum += d;
    sum2 += d * d;
    ++n;
  }
  ASSERT_GT(n, 1000);
  const double mean = sum / n, sigma = std::sqrt(sum2 / n - mean * mean);
  EXPECT_NEAR(mean, 0.0, 0.1);
  EXPECT_NEAR(sigma, std::sqrt(4.0 + 1.0 / 12.0), 0.15);  // noise plus rounding to 8 bits
  EXPECT_EQ(noisy.depth, clean.depth);                    // depth is never disturbed
  // All effects off: the frame equals the clean render.
  o.noise_sigma = 0;
  SynthSequence plain(o);
  EXPECT_EQ(plain.Render(3).image.pixels, plain.RenderClean(3).rgb);
  // Jitter and vignetting change the image, not the depth.
  o.photometric_jitter = true;
  o.vignetting = true;
  SynthSequence jittered(o);
  const SynthFrame j = jittered.Render(3);
  EXPECT_NE(j.image.pixels, clean.rgb);
  EXPECT_EQ(j.depth, clean.depth);
  // Motion blur: renders over the half frame interval before the frame, averaged; the depth is the
  // frame's own.
  o.photometric_jitter = false;
  o.vignetting = false;
  o.motion_blur_samples = 4;
  SynthSequence blurred(o);
  const SynthFrame b = blurred.Render(3);
  EXPECT_EQ(b.depth, clean.depth);
  double diff = 0;
  for (size_t p = 0; p < clean.rgb.size(); ++p) diff += std::abs(static_cast<double>(b.image.pixels[p]) - clean.rgb[p]);
  diff /= static_cast<double>(clean.rgb.size());
  EXPECT_GT(diff, 0.2);   // moving camera: the average differs from the sharp frame
  EXPECT_LT(diff, 20.0);  // ... but it is the same view
}

}  // namespace
}  // namespace render
}  // namespace scal3r
