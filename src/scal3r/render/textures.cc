#include "scal3r/render/textures.h"

#include <algorithm>
#include <cmath>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "scal3r/render/random.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace render {
namespace {

struct Rgb {
  float r, g, b;
};

Rgb Mix(const Rgb& a, const Rgb& b, float t) { return {a.r + (b.r - a.r) * t, a.g + (b.g - a.g) * t, a.b + (b.b - a.b) * t}; }
Rgb Scale(const Rgb& a, float s) { return {a.r * s, a.g * s, a.b * s}; }

Rgb Hsv(float h, float s, float v) {
  h = h - std::floor(h);
  const float i = std::floor(h * 6.0f), f = h * 6.0f - i;
  const float p = v * (1 - s), q = v * (1 - s * f), t = v * (1 - s * (1 - f));
  switch (static_cast<int>(i) % 6) {
    case 0: return {v, t, p};
    case 1: return {q, v, p};
    case 2: return {p, v, t};
    case 3: return {p, q, v};
    case 4: return {t, p, v};
    default: return {v, p, q};
  }
}

// Tileable value noise: a lattice of `period` cells over [0, 1), smooth interpolation.
class ValueNoise {
 public:
  ValueNoise(uint64_t seed, int period) : period_(period), values_(static_cast<size_t>(period) * period) {
    SplitMix64 rng(seed);
    for (float& v : values_) v = static_cast<float>(rng.Uniform());
  }
  float operator()(float u, float v) const {  // u, v in texture units (wrap at 1)
    const float x = u * period_, y = v * period_;
    const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
    const float fx = Smooth(x - x0), fy = Smooth(y - y0);
    const float a = At(x0, y0), b = At(x0 + 1, y0), c = At(x0, y0 + 1), d = At(x0 + 1, y0 + 1);
    return (a + (b - a) * fx) + ((c + (d - c) * fx) - (a + (b - a) * fx)) * fy;
  }

 private:
  static float Smooth(float t) { return t * t * (3 - 2 * t); }
  float At(int x, int y) const {
    x = ((x % period_) + period_) % period_;
    y = ((y % period_) + period_) % period_;
    return values_[static_cast<size_t>(y) * period_ + x];
  }
  int period_;
  std::vector<float> values_;
};

// Fractal noise in [0, 1] from octaves of value noise with doubling periods.
class Fbm {
 public:
  Fbm(uint64_t seed, int base_period, int octaves) {
    for (int o = 0; o < octaves; ++o) layers_.emplace_back(seed * 1315423911ull + static_cast<uint64_t>(o), base_period << o);
  }
  float operator()(float u, float v) const {
    float sum = 0, amp = 0.5f, norm = 0;
    for (const ValueNoise& n : layers_) {
      sum += amp * n(u, v);
      norm += amp;
      amp *= 0.5f;
    }
    return sum / norm;
  }

 private:
  std::vector<ValueNoise> layers_;
};

uint8_t ToByte(float x) { return static_cast<uint8_t>(std::clamp(std::lround(x * 255.0f), 0L, 255L)); }

}  // namespace

Texture MakeProceduralTexture(ProceduralTexture kind, int size, uint64_t seed, float hue) {
  Texture t;
  t.rgb.resize(static_cast<size_t>(size) * size * 3);
  SplitMix64 rng(seed ^ (static_cast<uint64_t>(kind) * 0x9E3779B97F4A7C15ull));
  const Fbm fine(rng.Next(), 16, 4), coarse(rng.Next(), 4, 3), grain(rng.Next(), 64, 2);
  // Per-texture colour choices.
  const float jitter = static_cast<float>(rng.Uniform());
  const float window_cols = static_cast<float>(3 + rng.Below(4)), window_rows = static_cast<float>(3 + rng.Below(3));
  const float plank_count = static_cast<float>(4 + rng.Below(5));
  const int tile_count = 4 + static_cast<int>(rng.Below(5));
  auto cell_random = [&](int a, int b) {
    SplitMix64 r(seed * 31 + static_cast<uint64_t>(a) * 7919 + static_cast<uint64_t>(b) * 104729);
    return static_cast<float>(r.Uniform());
  };
  const char* names[] = {"brick", "plaster", "wood_floor", "wood", "tiles", "carpet", "fabric", "concrete", "asphalt",
                         "road", "crossing", "paving", "grass", "facade", "roof", "metal", "leaves", "bark", "ceiling",
                         "lamp"};
  t.name = names[static_cast<int>(kind)];
  for (int y = 0; y < size; ++y) {
    for (int x = 0; x < size; ++x) {
      const float u = (x + 0.5f) / size, v = (y + 0.5f) / size;
      const float n = fine(u, v), c = coarse(u, v), g = grain(u, v);
      Rgb out{0.5f, 0.5f, 0.5f};
      switch (kind) {
        case ProceduralTexture::kBrick: {
          const int rows = 8, cols = 4;
          const float ry = v * rows;
          const int row = static_cast<int>(ry);
          const float rx = u * cols + (row % 2 ? 0.5f : 0.0f);
          const int col = static_cast<int>(std::floor(rx));
          const float fx = rx - col, fy = ry - row;
          const bool mortar = fx < 0.04f || fx > 0.96f || fy < 0.08f || fy > 0.92f;
          const Rgb base = Hsv(0.02f + 0.05f * hue, 0.55f + 0.2f * cell_random(col % cols, row), 0.55f + 0.25f * cell_random(row, col % cols));
          out = mortar ? Rgb{0.72f, 0.7f, 0.66f} : Scale(base, 0.8f + 0.4f * n);
          break;
        }
        case ProceduralTexture::kPlaster:
          out = Scale(Hsv(hue, 0.12f + 0.1f * jitter, 0.85f), 0.88f + 0.2f * n + 0.05f * c);
          break;
        case ProceduralTexture::kWoodFloor:
        case ProceduralTexture::kWood: {
          const float planks = kind == ProceduralTexture::kWoodFloor ? plank_count : 2.0f;
          const int plank = static_cast<int>(u * planks);
          const float fu = u * planks - plank;
          const float offset = cell_random(plank, 3);
          const float ring = 0.5f + 0.5f * std::sin((v + offset) * 40.0f + 6.0f * c + 3.0f * plank);
          const Rgb light = Hsv(0.07f + 0.02f * hue, 0.55f, 0.62f + 0.15f * cell_random(plank, 1));
          out = Scale(Mix(light, Scale(light, 0.65f), ring * 0.6f + 0.3f * g), (fu < 0.03f || fu > 0.97f) ? 0.45f : 1.0f);
          break;
        }
        case ProceduralTexture::kTiles:
        case ProceduralTexture::kPaving:
        case ProceduralTexture::kCeiling: {
          const int count = kind == ProceduralTexture::kCeiling ? 4 : tile_count;
          const float fu = u * count - std::floor(u * count), fv = v * count - std::floor(v * count);
          const bool grout = fu < 0.03f || fu > 0.97f || fv < 0.03f || fv > 0.97f;
          const float cell = cell_random(static_cast<int>(u * count), static_cast<int>(v * count));
          Rgb base = kind == ProceduralTexture::kTiles    ? Hsv(hue, 0.25f, 0.75f + 0.15f * cell)
                     : kind == ProceduralTexture::kPaving ? Hsv(0.08f, 0.08f, 0.55f + 0.15f * cell)
                                                          : Rgb{0.9f, 0.9f, 0.88f};
          out = grout ? Scale(base, 0.55f) : Scale(base, 0.9f + 0.2f * n);
          break;
        }
        case ProceduralTexture::kCarpet:
          out = Scale(Hsv(hue, 0.45f, 0.45f), 0.75f + 0.5f * g * n);
          break;
        case ProceduralTexture::kFabric: {
          const float weave = 0.5f + 0.5f * std::sin(u * size * 1.2f) * std::sin(v * size * 1.2f);
          out = Scale(Hsv(hue, 0.5f, 0.55f), 0.8f + 0.15f * weave + 0.15f * n);
          break;
        }
        case ProceduralTexture::kConcrete:
          out = Scale(Rgb{0.62f, 0.61f, 0.58f}, 0.8f + 0.3f * n + 0.1f * c);
          break;
        case ProceduralTexture::kAsphalt:
        case ProceduralTexture::kRoad:
        case ProceduralTexture::kCrossing: {
          out = Scale(Rgb{0.26f, 0.26f, 0.27f}, 0.75f + 0.5f * g + 0.2f * n);
          // Road: u across the road (0..1 = one road width), v along it; dashed centre line and
          // solid edge lines. Crossing: zebra stripes across.
          if (kind == ProceduralTexture::kRoad) {
            const bool centre = std::abs(u - 0.5f) < 0.012f && std::fmod(v * 4.0f, 1.0f) < 0.5f;
            const bool edge = std::abs(u - 0.06f) < 0.01f || std::abs(u - 0.94f) < 0.01f;
            if (centre || edge) out = Scale(Rgb{0.9f, 0.88f, 0.8f}, 0.85f + 0.2f * n);
          } else if (kind == ProceduralTexture::kCrossing) {
            if (std::fmod(u * 8.0f, 1.0f) < 0.5f && v > 0.1f && v < 0.9f) out = Scale(Rgb{0.88f, 0.88f, 0.85f}, 0.9f + 0.15f * n);
          }
          break;
        }
        case ProceduralTexture::kGrass:
          out = Scale(Hsv(0.25f + 0.05f * hue, 0.6f, 0.45f), 0.6f + 0.5f * g + 0.3f * c);
          break;
        case ProceduralTexture::kFacade: {
          // One storey of one bay per texture repeat in v; window_cols windows across.
          const float fu = u * window_cols - std::floor(u * window_cols), fv = v * window_rows - std::floor(v * window_rows);
          const bool window = fu > 0.2f && fu < 0.8f && fv > 0.25f && fv < 0.8f;
          const bool frame = window && (fu < 0.24f || fu > 0.76f || fv < 0.29f || fv > 0.76f);
          const Rgb wall = Scale(Hsv(hue, 0.25f + 0.25f * jitter, 0.7f), 0.85f + 0.25f * n);
          const float lit = cell_random(static_cast<int>(u * window_cols), static_cast<int>(v * window_rows));
          const Rgb glass = Mix(Rgb{0.15f, 0.2f, 0.28f}, Rgb{0.55f, 0.62f, 0.7f}, 0.3f * lit + 0.4f * (1 - fv));
          out = frame ? Rgb{0.85f, 0.85f, 0.82f} : window ? glass : wall;
          break;
        }
        case ProceduralTexture::kRoof:
          out = Scale(Rgb{0.4f, 0.38f, 0.36f}, 0.7f + 0.4f * n);
          break;
        case ProceduralTexture::kMetal:
          out = Scale(Hsv(hue, 0.1f, 0.6f), 0.85f + 0.15f * std::sin(v * 90.0f) * g + 0.1f * n);
          break;
        case ProceduralTexture::kLeaves:
          out = Scale(Hsv(0.28f + 0.06f * hue, 0.7f, 0.35f), 0.5f + 0.9f * n * g);
          break;
        case ProceduralTexture::kBark:
          out = Scale(Rgb{0.35f, 0.26f, 0.18f}, 0.6f + 0.5f * grain(u * 0.2f, v));
          break;
        case ProceduralTexture::kLamp:
          out = Rgb{1.0f, 0.97f, 0.9f};
          break;
      }
      uint8_t* p = &t.rgb[(static_cast<size_t>(y) * size + x) * 3];
      p[0] = ToByte(out.r);
      p[1] = ToByte(out.g);
      p[2] = ToByte(out.b);
    }
  }
  return t;
}

std::vector<std::filesystem::path> FindPhotoTextures(const std::filesystem::path& dir, int64_t max_bytes) {
  std::vector<std::filesystem::path> found;
  std::error_code ec;
  if (!std::filesystem::is_directory(dir, ec)) return found;
  for (auto it = std::filesystem::recursive_directory_iterator(dir, ec); !ec && it != std::filesystem::recursive_directory_iterator();
       it.increment(ec)) {
    if (!it->is_regular_file()) continue;
    std::string ext = it->path().extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char ch) { return std::tolower(ch); });
    // JPEG only: some of the package's PNGs carry an sRGB profile libpng warns about on every read.
    if ((ext == ".jpg" || ext == ".jpeg") && static_cast<int64_t>(it->file_size()) <= max_bytes) {
      found.push_back(it->path());
    }
  }
  std::sort(found.begin(), found.end());
  return found;
}

Texture LoadPhotoTexture(const std::filesystem::path& path, int size) {
  cv::Mat bgr = cv::imread(path.string(), cv::IMREAD_REDUCED_COLOR_2);
  SCAL3R_THROW_CHECK(!bgr.empty()) << path.string() << ": cannot read the texture photograph";
  const int side = std::min(bgr.cols, bgr.rows);
  cv::Mat square = bgr(cv::Rect((bgr.cols - side) / 2, (bgr.rows - side) / 2, side, side));
  cv::Mat small, rgb;
  cv::resize(square, small, cv::Size(size, size), 0, 0, cv::INTER_AREA);
  cv::cvtColor(small, rgb, cv::COLOR_BGR2RGB);
  Texture t;
  t.name = "photo:" + path.string();
  t.rgb.assign(rgb.data, rgb.data + static_cast<size_t>(size) * size * 3);
  return t;
}

}  // namespace render
}  // namespace scal3r
