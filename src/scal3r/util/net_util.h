// Small networking helpers.
#pragma once

namespace scal3r {

// A TCP port free on 127.0.0.1 now (bound to port 0, read back and released): for a process group
// on one machine, or a test's server or client. Throws scal3r::Error when none can be bound.
int FreeLoopbackPort();

}  // namespace scal3r
