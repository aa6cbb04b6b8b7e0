// Status values that cross module boundaries. A Status carries a code and a message
// that already names the file, episode, frame or field it is about.
#pragma once

#include <string>
#include <utility>
#include <variant>

namespace giftprep {

enum class StatusCode {
  kOk = 0,
  kInvalidInput,  // bad config, bad source data, bad command line: exit code 2
  // The configuration names what an episode lacks (a camera, an entity), found only once the
  // episode is read: the item fails, and make exits 2 because giftprep.yaml must change.
  kInvalidConfig,
  kNotFound,     // a file or record that must exist does not
  kIoError,      // the filesystem refused
  kLocked,       // another process holds the workspace
  kStageFailed,  // a stage reported failure for an episode
  kInternal,     // a bug
};

class [[nodiscard]] Status {
 public:
  Status() = default;
  Status(StatusCode code, std::string message) : code_(code), message_(std::move(message)) {}

  static Status Ok() { return {}; }
  bool ok() const { return code_ == StatusCode::kOk; }
  StatusCode code() const { return code_; }
  const std::string& message() const { return message_; }

  // Prefixes context ("episode lift/demo_0: ") while keeping the code.
  Status WithContext(const std::string& context) const {
    if (ok()) return *this;
    return {code_, context + ": " + message_};
  }
  void IgnoreError() const {}

 private:
  StatusCode code_ = StatusCode::kOk;
  std::string message_;
};

inline Status InvalidInput(std::string m) { return {StatusCode::kInvalidInput, std::move(m)}; }
inline Status InvalidConfig(std::string m) { return {StatusCode::kInvalidConfig, std::move(m)}; }
inline Status NotFound(std::string m) { return {StatusCode::kNotFound, std::move(m)}; }
inline Status IoError(std::string m) { return {StatusCode::kIoError, std::move(m)}; }
inline Status Internal(std::string m) { return {StatusCode::kInternal, std::move(m)}; }

// Process exit code for a status: 2 for bad input (the user must fix something), 3 for a lock
// held by someone else, 1 for everything else that failed.
inline int ExitCodeFor(const Status& s) {
  switch (s.code()) {
    case StatusCode::kOk:
      return 0;
    case StatusCode::kInvalidInput:
    case StatusCode::kInvalidConfig:
    case StatusCode::kNotFound:
      return 2;
    case StatusCode::kLocked:
      return 3;
    default:
      return 1;
  }
}

template <typename T>
class [[nodiscard]] StatusOr {
 public:
  StatusOr(T value) : v_(std::move(value)) {}         // NOLINT(google-explicit-constructor)
  StatusOr(Status status) : v_(std::move(status)) {}  // NOLINT(google-explicit-constructor)

  bool ok() const { return std::holds_alternative<T>(v_); }
  Status status() const { return ok() ? Status::Ok() : std::get<Status>(v_); }
  T& value() & { return std::get<T>(v_); }
  const T& value() const& { return std::get<T>(v_); }
  T&& value() && { return std::get<T>(std::move(v_)); }
  T* operator->() { return &value(); }
  const T* operator->() const { return &value(); }
  T& operator*() & { return value(); }
  const T& operator*() const& { return value(); }

 private:
  std::variant<Status, T> v_;
};

#define GP_CONCAT_INNER(a, b) a##b
#define GP_CONCAT(a, b) GP_CONCAT_INNER(a, b)

#define GP_RETURN_IF_ERROR(expr)             \
  do {                                       \
    ::giftprep::Status gp_status_ = (expr);  \
    if (!gp_status_.ok()) return gp_status_; \
  } while (0)

// NOLINTBEGIN(bugprone-macro-parentheses): `lhs` may be a declaration, it cannot be parenthesised.
#define GP_ASSIGN_OR_RETURN_IMPL(tmp, lhs, expr) \
  auto tmp = (expr);                             \
  if (!tmp.ok()) return tmp.status();            \
  lhs = std::move(tmp).value()

#define GP_ASSIGN_OR_RETURN(lhs, expr) \
  GP_ASSIGN_OR_RETURN_IMPL(GP_CONCAT(gp_statusor_, __LINE__), lhs, expr)
// NOLINTEND(bugprone-macro-parentheses)

}  // namespace giftprep
