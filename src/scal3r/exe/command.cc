#include "scal3r/exe/command.h"

#include <exception>

#include "scal3r/util/logging.h"

namespace scal3r {

int RunGuarded(const std::function<int()>& body) {
  try {
    return body();
  } catch (const Error& e) {
    spdlog::error("{}", e.what());
    return kExitBadInput;
  } catch (const std::exception& e) {
    spdlog::critical("internal error: {}", e.what());
    return kExitFailure;
  }
}

}  // namespace scal3r
