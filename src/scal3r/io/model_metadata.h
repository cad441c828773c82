// Settings a model file trained here carries in its safetensors metadata, read in one place:
// "scal3r_input" = "WxH" (the network input of a backbone trained by `scal3r train`; frames are
// resized and centre-cropped to it), "scal3r_loop_input" = the square descriptor input of a loop
// model trained by `scal3r train-loop`, "scal3r_loop_threshold" = its similarity threshold
// calibrated on held-out revisits, "scal3r_min_confidence" = the confidence threshold of keyframe
// selection and of the fused cloud for a backbone whose confidences are not on the reference's
// scale (the reference's 1.2). Files without them (official checkpoints) read as unset.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace scal3r {

struct ModelMetadata {
  int input_width = 0, input_height = 0;  // 0: unset
  int loop_input = 0;                     // 0: unset
  std::string loop_model;                 // "scal3r_loop_model": the train-loop preset ("" unset)
  std::optional<double> loop_threshold;
  std::optional<double> min_confidence;
};

// Throws scal3r::Error naming the file and key for a value that does not parse (or is not
// positive; a threshold outside [-1, 1]; a negative confidence), and for an unreadable file.
ModelMetadata ReadModelMetadata(const std::filesystem::path& path);
// The same for metadata in memory (before a file is written); `source` names it in errors.
ModelMetadata ParseModelMetadata(const std::vector<std::pair<std::string, std::string>>& metadata,
                                 const std::string& source);

}  // namespace scal3r
