#include "scal3r/util/logging.h"

#include <cstdio>
#include <cstdlib>
#include <cstring>

#include <spdlog/sinks/stdout_color_sinks.h>

namespace scal3r {

void InitLogging(int verbosity) {
  // Idempotent: a second call replaces the logger (and its level).
  auto sink = std::make_shared<spdlog::sinks::stderr_color_sink_mt>();
  auto logger = std::make_shared<spdlog::logger>("scal3r", sink);
  logger->set_pattern("[%^%l%$] %v");
  switch (verbosity) {
    case 0:
      logger->set_level(spdlog::level::warn);
      break;
    case 1:
      logger->set_level(spdlog::level::info);
      break;
    default:
      logger->set_level(spdlog::level::debug);
      break;
  }
  spdlog::set_default_logger(logger);
}

namespace internal {

const char* BaseName(const char* path) {
  const char* slash = std::strrchr(path, '/');
  return slash == nullptr ? path : slash + 1;
}

ErrorThrower::ErrorThrower(const char* file, int line, const char* condition) {
  stream_ << "[" << BaseName(file) << ":" << line << "] ";
  (void)condition;  // The message names the problem; the condition text is for SCAL3R_CHECK only.
}

ErrorThrower::~ErrorThrower() noexcept(false) { throw Error(stream_.str()); }

FatalLogger::FatalLogger(const char* file, int line, const char* condition) {
  stream_ << "[" << BaseName(file) << ":" << line << "] check failed: " << condition << " ";
}

FatalLogger::~FatalLogger() {
  // Straight to stderr: the process is about to end, whatever logger is installed.
  spdlog::default_logger()->flush();
  std::fprintf(stderr, "[critical] %s\n", stream_.str().c_str());
  std::fflush(stderr);
  std::abort();
}

}  // namespace internal
}  // namespace scal3r
