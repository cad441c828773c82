// Small string helpers shared by the loaders, readers and command lines.
#pragma once

#include <cstdlib>
#include <sstream>
#include <cstdio>
#include <string>
#include <vector>

namespace scal3r {

// One number as printf's `format` (a single double conversion, e.g. "%.3f") prints it.
inline std::string FormatNumber(const char* format, double value) {
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), format, value);
  return buffer;
}

inline bool StartsWith(const std::string& s, const std::string& prefix) {
  return s.size() >= prefix.size() && s.compare(0, prefix.size(), prefix) == 0;
}

inline bool EndsWith(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

// "a,b,,c" -> {"a", "b", "", "c"} (empty items kept; a trailing separator adds none).
inline std::vector<std::string> SplitString(const std::string& s, char separator) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, separator)) out.push_back(item);
  return out;
}

// {"a", "b"}, ", " -> "a, b".
inline std::string JoinStrings(const std::vector<std::string>& items, const std::string& separator) {
  std::string out;
  for (size_t i = 0; i < items.size(); ++i) out += (i > 0 ? separator : "") + items[i];
  return out;
}

// A decimal int of at most 9 digits, nothing else (no sign, no spaces). False for anything else.
inline bool ParseInt(const std::string& s, int* value) {
  if (s.empty() || s.size() > 9) return false;
  for (const char c : s) {
    if (c < '0' || c > '9') return false;
  }
  *value = std::atoi(s.c_str());
  return true;
}

// "512x384" -> width 512, height 384: digits, 'x', digits, nothing else. False for anything else.
inline bool ParseWxH(const std::string& s, int* width, int* height) {
  const size_t x = s.find('x');
  if (x == std::string::npos || x == 0 || x + 1 == s.size() || x > 9 || s.size() - x - 1 > 9) return false;
  for (size_t i = 0; i < s.size(); ++i) {
    if (i != x && (s[i] < '0' || s[i] > '9')) return false;
  }
  *width = std::atoi(s.substr(0, x).c_str());
  *height = std::atoi(s.substr(x + 1).c_str());
  return true;
}

}  // namespace scal3r
