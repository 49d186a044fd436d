// Reading a text file whole, bounded: private to covor_agent (the unit and
// environment files, Cyclone configurations, credentials).
#pragma once

#include <filesystem>
#include <optional>
#include <string>

namespace covor::agent {

/// A regular file's text, up to 4 MiB whatever size it claims (/proc files
/// say 0; a device or a pipe could be read for ever); nullopt with `why`
/// ("not a regular file", the errno text, "larger than 4 MiB") otherwise.
std::optional<std::string> slurp(const std::filesystem::path& p, std::string& why);

}  // namespace covor::agent
