#include "covor/agent/output_files.h"

#include <cerrno>
#include <cstring>
#include <exception>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <system_error>

namespace covor::agent {

std::optional<std::string> replaceFile(const std::string& path,
                                       const std::function<void(const std::string& tmp)>& write) {
  namespace fs = std::filesystem;
  const std::string tmp = path + ".tmp";
  std::error_code ec;
  const fs::path dir = fs::path(path).parent_path();
  if (!dir.empty()) {
    fs::create_directories(dir, ec);
    if (ec) return "cannot create " + dir.string() + ": " + ec.message();
  }
  std::string failure;
  try {
    write(tmp);
  } catch (const std::exception& e) {
    failure = e.what();
  }
  if (failure.empty()) {
    fs::rename(tmp, path, ec);
    if (!ec) return std::nullopt;
    failure = "cannot rename " + tmp + " to " + path + ": " + ec.message();
  }
  fs::remove(tmp, ec);  // what a full disk let through: give the space back
  return failure;
}

std::optional<std::string> replaceFileWith(const std::string& path, const std::string& content) {
  return replaceFile(path, [&content](const std::string& tmp) {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    if (!f) throw std::runtime_error("cannot write " + tmp + ": " + std::strerror(errno));
    f << content;
    f.flush();
    if (!f) throw std::runtime_error("cannot write " + tmp + ": " + std::strerror(errno));
    f.close();
    if (f.fail()) throw std::runtime_error("cannot write " + tmp + ": " + std::strerror(errno));
  });
}

OutputHealth::Change OutputHealth::process(const std::optional<std::string>& failure) {
  if (failure) {
    ++failures_;
    const bool was_ok = error_.empty();
    error_ = failure->empty() ? "failed" : *failure;
    return was_ok ? Change::kFailing : Change::kNone;
  }
  const bool was_failing = !error_.empty();
  error_.clear();
  return was_failing ? Change::kRecovered : Change::kNone;
}

}  // namespace covor::agent
