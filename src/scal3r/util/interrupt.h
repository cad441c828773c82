// A graceful stop on SIGINT / SIGTERM: the first signal only sets a flag that long loops poll
// (`scal3r run` finishes the frame, then writes its final outputs); the handlers are then reset,
// so a second signal ends the process as usual.
#pragma once

namespace scal3r {

// Installs the handlers (idempotent). Call from a command's entry point, not from library code.
void InstallInterruptHandler();

// Whether a SIGINT / SIGTERM arrived since the handler was installed (or ClearInterrupt).
bool InterruptRequested();

// Forgets an earlier request (tests) and installs the handlers again.
void ClearInterrupt();

}  // namespace scal3r
