#include "text_file.h"

#include <cerrno>
#include <fstream>
#include <system_error>

namespace covor::agent {

namespace fs = std::filesystem;

std::optional<std::string> slurp(const fs::path& p, std::string& why) {
  constexpr std::size_t kMaxBytes = 4u << 20;
  std::error_code ec;
  const auto st = fs::status(p, ec);
  if (!ec && fs::exists(st) && !fs::is_regular_file(st)) {
    why = "not a regular file";
    return std::nullopt;
  }
  std::ifstream in(p, std::ios::binary);
  if (!in) {
    why = std::system_category().message(errno);
    return std::nullopt;
  }
  // Read up to the limit whatever size the file claims (/proc files say 0).
  std::string text(kMaxBytes + 1, '\0');
  in.read(text.data(), static_cast<std::streamsize>(text.size()));
  if (in.bad()) {
    why = "read error";
    return std::nullopt;
  }
  text.resize(static_cast<std::size_t>(in.gcount()));
  if (text.size() > kMaxBytes) {
    why = "larger than 4 MiB";
    return std::nullopt;
  }
  return text;
}

}  // namespace covor::agent
