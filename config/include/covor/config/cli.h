// Command-line values of the tools (covor-agent, covor-replay, covor-pose-echo,
// covor-odom-publish, covor-swarm-report, covor-lias-fuse, covor-vo): each
// tool names the option in its own message.
#pragma once

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <optional>

namespace covor::config {

/// The whole of `text` as a finite number, or nullopt ("2x", "", "nan",
/// "1e400").
inline std::optional<double> parseNumber(const char* text) {
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(text, &end);
  if (end == text || *end != '\0' || errno == ERANGE || !std::isfinite(v)) return std::nullopt;
  return v;
}

/// parseNumber within [lo, hi], and with `whole` a whole number (a count, a
/// seed); nullopt otherwise.
inline std::optional<double> parseNumberIn(const char* text, double lo, double hi, bool whole = false) {
  const auto v = parseNumber(text);
  if (!v || !(*v >= lo && *v <= hi) || (whole && *v != std::floor(*v))) return std::nullopt;
  return v;
}

}  // namespace covor::config
