// ID aliases shared by all modules. A raw int is never an ID.
#pragma once

#include <cstdint>

namespace scal3r {

using frame_t = int64_t;     // index of an input frame (view index, duplicates included)
using keyframe_t = int64_t;  // id of a keyframe in the keyframe store
using node_t = int64_t;      // id of a pose-graph node
using edge_t = int64_t;      // id of a pose-graph edge

}  // namespace scal3r
