// How a CUT3R stream writes its recurrent state after a frame (no libtorch here: the pipeline's and
// the CLI's options include it).
//
// kCut3r (default): the decoder's new state replaces the state (CUT3R, Scal3R).
// kTtt3r: TTT3R's training-free rule as the official Scal3R research revision ("State A",
// NVlabs/scal3r 890b222, model_update_type = "ttt3r") applies it: from the second view of the
// stream on (also on the overlap view after a reset), every state token s moves by its own weight
//   w[s] = sigmoid(signal[s] + bias),  state <- new_state * w + state * (1 - w),
// where the signal is, in mode kAttn, the mean of the state decoder's pre-softmax cross-attention
// logits over its layers, heads and the image keys (camera token and patches; the relative-pose
// query tokens are not keys), and in mode kDelta (1 - cos(new_state[s], state[s])) * scale. The
// pose memory keeps its full update; a frame that does not update the state (Discard) writes
// neither, and a reset still returns both to their initial values.
#pragma once

#include <string>

namespace scal3r {
namespace nn {

enum class StateUpdateRule { kCut3r, kTtt3r };
enum class Ttt3rMode { kAttn, kDelta };

struct StateUpdateOptions {
  StateUpdateRule rule = StateUpdateRule::kCut3r;
  Ttt3rMode mode = Ttt3rMode::kAttn;
  double bias = 0.0;    // added to the signal before the sigmoid (both modes)
  double scale = 10.0;  // kDelta: multiplies 1 - cos

  bool Check() const;  // finite bias and scale
  bool ttt3r() const { return rule == StateUpdateRule::kTtt3r; }
};

// "cut3r" / "ttt3r" and "attn" / "delta"; throw scal3r::Error naming other values.
StateUpdateRule StateUpdateRuleFromString(const std::string& name);
Ttt3rMode Ttt3rModeFromString(const std::string& name);
const char* ToString(StateUpdateRule rule);
const char* ToString(Ttt3rMode mode);
// "cut3r", or e.g. "ttt3r (attn, bias 0)" / "ttt3r (delta, scale 10, bias 0)".
std::string Describe(const StateUpdateOptions& options);

}  // namespace nn
}  // namespace scal3r
