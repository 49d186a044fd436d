#include "text_rows.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

namespace covor::vo::text {

std::runtime_error fileError(const std::string& path, std::size_t line, const std::string& what) {
  return std::runtime_error(path + ":" + std::to_string(line) + ": " + what);
}

double parseNumber(const std::string& path, std::size_t lineno, const std::string& token, const char* what) {
  char* end = nullptr;
  const double x = std::strtod(token.c_str(), &end);
  if (end == token.c_str() || *end != '\0')
    throw fileError(path, lineno, std::string("not ") + what + ": '" + token + "'");
  if (!std::isfinite(x)) throw fileError(path, lineno, std::string(what) + " that is not finite: '" + token + "'");
  return x;
}

std::vector<double> parseNumbers(const std::string& path, std::size_t lineno, std::string line) {
  const auto colon = line.find(':');
  if (colon != std::string::npos) line = line.substr(colon + 1);
  std::vector<double> v;
  std::istringstream is(line);
  std::string tok;
  while (is >> tok) v.push_back(parseNumber(path, lineno, tok));
  return v;
}

bool isBlankOrComment(const std::string& line) {
  const auto p = line.find_first_not_of(" \t\r");
  return p == std::string::npos || line[p] == '#';
}

std::filesystem::file_type fileType(const std::string& path) {
  std::error_code ec;
  const auto st = std::filesystem::status(path, ec);
  if (st.type() == std::filesystem::file_type::not_found) return st.type();
  if (ec) throw std::runtime_error(path + ": cannot reach it (" + ec.message() + ")");
  return st.type();
}

std::vector<std::filesystem::path> directoryEntries(const std::string& dir) {
  std::error_code ec;
  std::vector<std::filesystem::path> out;
  for (std::filesystem::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec))
    out.push_back(it->path());
  if (ec) throw std::runtime_error(dir + ": cannot read the directory (" + ec.message() + ")");
  return out;
}

void forEachLine(const std::string& path, const std::function<bool(std::size_t, const std::string&)>& line) {
  // A file or a pipe. A directory reads as nothing, and a device (/dev/zero)
  // as one endless line.
  std::error_code ec;
  const auto st = std::filesystem::status(path, ec);
  if (!ec && std::filesystem::is_directory(st)) throw std::runtime_error(path + ": a directory, not a file");
  if (!ec && (std::filesystem::is_character_file(st) || std::filesystem::is_block_file(st)))
    throw std::runtime_error(path + ": a device, not a file");
  std::ifstream f(path);
  if (!f) throw std::runtime_error(path + ": cannot open (" + std::generic_category().message(errno) + ")");
  std::string text;
  std::size_t n = 0;
  while (std::getline(f, text)) {
    ++n;
    if (isBlankOrComment(text)) continue;
    if (!text.empty() && text.back() == '\r') text.pop_back();
    if (!line(n, text)) return;
  }
  if (f.bad()) throw std::runtime_error(path + ": read error after line " + std::to_string(n));
}

void forEachRow(const std::string& path, bool commas_are_spaces,
                const std::function<bool(std::size_t, const std::vector<double>&)>& row) {
  forEachLine(path, [&](std::size_t n, std::string text) {
    if (commas_are_spaces) std::replace(text.begin(), text.end(), ',', ' ');
    return row(n, parseNumbers(path, n, text));
  });
}

void appendIncreasing(std::vector<double>& times, double t, const std::string& path, std::size_t lineno) {
  if (!std::isfinite(t)) throw fileError(path, lineno, "the time is not a finite number");
  if (!times.empty() && !(t > times.back())) throw fileError(path, lineno, "times must increase");
  times.push_back(t);
}

}  // namespace covor::vo::text
