// Logging and the error tiers of the project (see ../shared STYLE.md section 4).
//
// 1. SCAL3R_CHECK(cond) << "..."       broken invariant inside the library: logs file:line, aborts.
//    SCAL3R_DCHECK(cond)                the same, compiled out in release builds (hot loops).
// 2. SCAL3R_THROW_CHECK(cond) << "..." bad input from outside (files, options, shapes): throws
//    scal3r::Error whose message starts with "[file.cc:line] " and carries the offending value.
//    SCAL3R_THROW() << "..."            the same without a condition.
// 3. Expected outcomes of online processing are values (status enums, result structs), not errors.
// 4. Only exe/ turns errors into exit codes.
//
// Logging goes through spdlog's default logger, which InitLogging() points at stderr so that stdout
// stays free for tables and machine-readable output.
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>

#include <spdlog/spdlog.h>

namespace scal3r {

// The exception thrown for bad input from outside the library. The CLI maps it to exit code 2.
class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message) : std::runtime_error(message) {}
};

// Sets up the default logger (stderr, "[level] message"). verbosity: 0 = warnings and errors,
// 1 = info (default), 2 = debug.
void InitLogging(int verbosity = 1);

namespace internal {

// Returns the file name without its directories ("src/scal3r/io/x.cc" -> "x.cc").
const char* BaseName(const char* path);

// Collects a message with operator<< and throws scal3r::Error when the full expression ends.
class ErrorThrower {
 public:
  ErrorThrower(const char* file, int line, const char* condition);
  ErrorThrower(const ErrorThrower&) = delete;
  ErrorThrower& operator=(const ErrorThrower&) = delete;
  [[noreturn]] ~ErrorThrower() noexcept(false);

  template <typename T>
  ErrorThrower& operator<<(const T& value) {
    stream_ << value;
    return *this;
  }

 private:
  std::ostringstream stream_;
};

// Collects a message with operator<<, logs it with file:line and aborts when the expression ends.
class FatalLogger {
 public:
  FatalLogger(const char* file, int line, const char* condition);
  FatalLogger(const FatalLogger&) = delete;
  FatalLogger& operator=(const FatalLogger&) = delete;
  [[noreturn]] ~FatalLogger();

  template <typename T>
  FatalLogger& operator<<(const T& value) {
    stream_ << value;
    return *this;
  }

 private:
  std::ostringstream stream_;
};

// Logs "name op bound (got value)" for a violated option constraint; used by SCAL3R_CHECK_OPTION_*.
template <typename A, typename B>
bool CheckOption(bool ok, const char* name, const char* op, const A& value, const B& bound,
                 const char* file, int line) {
  if (!ok) {
    std::ostringstream s;
    s << "[" << BaseName(file) << ":" << line << "] invalid option: " << name << " " << op << " "
      << bound << " does not hold (got " << value << ")";
    spdlog::error("{}", s.str());
  }
  return ok;
}

}  // namespace internal
}  // namespace scal3r

#define SCAL3R_THROW_CHECK(condition) \
  if (condition) {                    \
  } else                              \
    ::scal3r::internal::ErrorThrower(__FILE__, __LINE__, #condition)

#define SCAL3R_THROW() ::scal3r::internal::ErrorThrower(__FILE__, __LINE__, nullptr)

#define SCAL3R_CHECK(condition) \
  if (condition) {              \
  } else                        \
    ::scal3r::internal::FatalLogger(__FILE__, __LINE__, #condition)

#ifdef NDEBUG
#define SCAL3R_DCHECK(condition) \
  if (true) {                    \
  } else                         \
    ::scal3r::internal::FatalLogger(__FILE__, __LINE__, #condition)
#else
#define SCAL3R_DCHECK(condition) SCAL3R_CHECK(condition)
#endif

// Option checks for XxxOptions::Check(): each returns false from the enclosing function after
// logging which constraint failed and the value it got.
#define SCAL3R_CHECK_OPTION_OP(name, op, bound)                                                 \
  if (!::scal3r::internal::CheckOption(((name)op(bound)), #name, #op, (name), (bound), __FILE__, \
                                       __LINE__)) {                                             \
    return false;                                                                               \
  }
#define SCAL3R_CHECK_OPTION_GT(name, bound) SCAL3R_CHECK_OPTION_OP(name, >, bound)
#define SCAL3R_CHECK_OPTION_GE(name, bound) SCAL3R_CHECK_OPTION_OP(name, >=, bound)
#define SCAL3R_CHECK_OPTION_LT(name, bound) SCAL3R_CHECK_OPTION_OP(name, <, bound)
#define SCAL3R_CHECK_OPTION_LE(name, bound) SCAL3R_CHECK_OPTION_OP(name, <=, bound)
