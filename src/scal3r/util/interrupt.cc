#include "scal3r/util/interrupt.h"

#include <signal.h>

#include <atomic>
#include <csignal>

namespace scal3r {
namespace {

std::atomic<bool> g_interrupted{false};

void OnSignal(int signal_number) {
  g_interrupted.store(true);
  // The next one ends the process.
  std::signal(signal_number, SIG_DFL);
  std::signal(signal_number == SIGINT ? SIGTERM : SIGINT, SIG_DFL);
}

}  // namespace

void InstallInterruptHandler() {
  struct sigaction action = {};
  action.sa_handler = OnSignal;
  sigemptyset(&action.sa_mask);
  action.sa_flags = SA_RESTART;
  sigaction(SIGINT, &action, nullptr);
  sigaction(SIGTERM, &action, nullptr);
}

bool InterruptRequested() { return g_interrupted.load(); }

void ClearInterrupt() {
  g_interrupted.store(false);
  InstallInterruptHandler();
}

}  // namespace scal3r
