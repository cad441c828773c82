// The error of a multi-process run caused by another process (dist/process_group.h), without
// libtorch: the CLI maps it to exit code 1.
#pragma once

#include <stdexcept>

namespace scal3r {
namespace dist {

// A collective, rendezvous or store call failed because of another process (it died, hangs, or
// ended with an error) or the network; not bad input.
class GroupError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace dist
}  // namespace scal3r
