// Helpers for tests that compare checkpoints with the fixtures' expected.json.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

namespace scal3r {
namespace testing {

// A fixture key path (strings and list indices) as our '/'-joined checkpoint key.
inline std::string JoinKeyPath(const nlohmann::json& key_path) {
  std::string key;
  for (const auto& part : key_path) {
    if (!key.empty()) key += "/";
    key += part.is_string() ? part.get<std::string>() : std::to_string(part.get<int64_t>());
  }
  return key;
}

}  // namespace testing
}  // namespace scal3r
