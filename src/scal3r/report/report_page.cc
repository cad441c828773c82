#include "scal3r/report/report_page.h"

#include <cstdint>
#include <cstring>

// three.js and its OrbitControls, embedded by report_assets.S when the build found libjs-three.
#ifdef SCAL3R_REPORT_THREE_JS
extern "C" const char scal3r_three_js_start[];
extern "C" const char scal3r_three_js_end[];
extern "C" const char scal3r_orbit_controls_js_start[];
extern "C" const char scal3r_orbit_controls_js_end[];
#endif

namespace scal3r {

std::string Base64(const void* data, size_t size) {
  static const char* table = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  const auto* p = static_cast<const uint8_t*>(data);
  std::string out;
  out.reserve((size + 2) / 3 * 4);
  for (size_t i = 0; i < size; i += 3) {
    const uint32_t n = (uint32_t(p[i]) << 16) | (i + 1 < size ? uint32_t(p[i + 1]) << 8 : 0) |
                       (i + 2 < size ? uint32_t(p[i + 2]) : 0);
    out += table[(n >> 18) & 63];
    out += table[(n >> 12) & 63];
    out += i + 1 < size ? table[(n >> 6) & 63] : '=';
    out += i + 2 < size ? table[n & 63] : '=';
  }
  return out;
}

std::string Base64Decode(const std::string& text) {
  static const std::string table = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string bytes;
  uint32_t acc = 0;
  int bits = 0;
  for (const char c : text) {
    const size_t v = table.find(c);
    if (v == std::string::npos) break;
    acc = (acc << 6) | static_cast<uint32_t>(v);
    bits += 6;
    if (bits >= 8) {
      bits -= 8;
      bytes += static_cast<char>((acc >> bits) & 0xff);
    }
  }
  return bytes;
}

std::vector<float> Base64DecodeFloats(const std::string& text) {
  const std::string bytes = Base64Decode(text);
  std::vector<float> out(bytes.size() / sizeof(float));
  std::memcpy(out.data(), bytes.data(), out.size() * sizeof(float));
  return out;
}

const char* ReportStyle() {
  return R"CSS(
body { font-family: system-ui, sans-serif; margin: 24px; color: #222; background: #fafafa; }
h1 { font-size: 22px; margin-bottom: 4px; } h2 { font-size: 17px; margin-top: 28px; }
.note { color: #666; font-size: 13px; }
table { border-collapse: collapse; font-size: 13px; margin: 8px 0; }
td, th { border: 1px solid #ddd; padding: 3px 8px; text-align: left; } th { background: #f0f0f0; }
.plots { display: flex; flex-wrap: wrap; gap: 12px; }
svg.plot { border: 1px solid #ddd; }
svg .title { font-size: 13px; font-weight: 600; } svg .tick { font-size: 10px; fill: #555; }
svg .label { font-size: 11px; fill: #333; } svg .legend { font-size: 11px; }
svg .grid { stroke: #eee; } svg .frame { fill: none; stroke: #999; }
#viewer { width: 100%; max-width: 1100px; height: 620px; background: #1e1e24; border: 1px solid #ccc; }
details { margin-top: 8px; }
)CSS";
}

std::string EmbeddedThreeJsScripts() {
#ifdef SCAL3R_REPORT_THREE_JS
  return "<script>" + std::string(scal3r_three_js_start, scal3r_three_js_end) + "</script><script>" +
         std::string(scal3r_orbit_controls_js_start, scal3r_orbit_controls_js_end) + "</script>";
#else
  return std::string();
#endif
}

}  // namespace scal3r
