#include "scal3r/nn/state_update.h"

#include <cmath>
#include <limits>
#include <sstream>

#include "scal3r/util/logging.h"

namespace scal3r {
namespace nn {

bool StateUpdateOptions::Check() const {
  // NaN fails these as well.
  SCAL3R_CHECK_OPTION_LT(std::abs(bias), std::numeric_limits<double>::infinity());
  SCAL3R_CHECK_OPTION_LT(std::abs(scale), std::numeric_limits<double>::infinity());
  return true;
}

StateUpdateRule StateUpdateRuleFromString(const std::string& name) {
  if (name == "cut3r") return StateUpdateRule::kCut3r;
  if (name == "ttt3r") return StateUpdateRule::kTtt3r;
  SCAL3R_THROW() << "unknown state update '" << name << "' (cut3r, ttt3r)";
}

Ttt3rMode Ttt3rModeFromString(const std::string& name) {
  if (name == "attn") return Ttt3rMode::kAttn;
  if (name == "delta") return Ttt3rMode::kDelta;
  SCAL3R_THROW() << "unknown TTT3R mode '" << name << "' (attn, delta)";
}

const char* ToString(StateUpdateRule rule) { return rule == StateUpdateRule::kTtt3r ? "ttt3r" : "cut3r"; }
const char* ToString(Ttt3rMode mode) { return mode == Ttt3rMode::kDelta ? "delta" : "attn"; }

std::string Describe(const StateUpdateOptions& o) {
  if (!o.ttt3r()) return "cut3r";
  std::ostringstream s;
  s << "ttt3r (" << ToString(o.mode);
  if (o.mode == Ttt3rMode::kDelta) s << ", scale " << o.scale;
  s << ", bias " << o.bias << ")";
  return s.str();
}

}  // namespace nn
}  // namespace scal3r
