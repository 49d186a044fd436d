#include "covor/agent/output_files.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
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
    if (!f) throw std::runtime_error("cannot write " + tmp + ": " + std::system_category().message(errno));
    f << content;
    f.flush();
    if (!f) throw std::runtime_error("cannot write " + tmp + ": " + std::system_category().message(errno));
    f.close();
    if (f.fail()) throw std::runtime_error("cannot write " + tmp + ": " + std::system_category().message(errno));
  });
}

std::optional<std::string> unwritableDir(const std::string& dir) {
  namespace fs = std::filesystem;
  const auto permanent = [](int e) { return e == EROFS || e == EACCES || e == EPERM || e == ENOTDIR || e == EEXIST; };
  if (dir.empty()) return unwritableDir(".");
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) {
    if (permanent(ec.value())) return "cannot create " + dir + ": " + ec.message();
    return std::nullopt;
  }
  const std::string probe = (fs::path(dir) / ".covor-write-probe").string();
  const int fd = ::open(probe.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
  if (fd < 0) {
    const int e = errno;
    if (permanent(e)) return "cannot write in " + dir + ": " + std::system_category().message(e);
    return std::nullopt;
  }
  ::close(fd);
  ::unlink(probe.c_str());
  return std::nullopt;
}

namespace {
// The pid that a lock's holder wrote into it (empty when there is none).
std::string pidIn(int fd) {
  char buf[32] = {0};
  const ssize_t n = ::pread(fd, buf, sizeof buf - 1, 0);
  std::string pid = n > 0 ? std::string(buf, static_cast<std::size_t>(n)) : std::string();
  while (!pid.empty() && (pid.back() == '\n' || pid.back() == ' ')) pid.pop_back();
  return pid;
}
}  // namespace

InstanceLock::InstanceLock(const std::string& path) {
  fd_ = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd_ < 0)
    throw std::runtime_error("cannot open the lock " + path + ": " + std::system_category().message(errno));
  if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
    const int e = errno;
    const std::string who = pidIn(fd_);
    ::close(fd_);
    fd_ = -1;
    if (e == EWOULDBLOCK)
      throw std::runtime_error(path + " is held by another covor-agent" + (who.empty() ? "" : " (pid " + who + ")") +
                               ": one agent per output directory and journal");
    throw std::runtime_error("cannot lock " + path + ": " + std::system_category().message(e));
  }
  const std::string pid = std::to_string(::getpid()) + "\n";
  if (::ftruncate(fd_, 0) == 0) {
    const ssize_t w = ::pwrite(fd_, pid.data(), pid.size(), 0);
    (void)w;  // only for the message of a refused second agent
  }
}

std::optional<std::string> unwritableDirProbe(const std::string& dir) {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::path p = fs::absolute(dir.empty() ? fs::path(".") : fs::path(dir), ec);
  if (ec) return std::nullopt;
  while (!fs::exists(p, ec) && p.has_parent_path() && p != p.parent_path()) p = p.parent_path();
  if (!fs::is_directory(p, ec)) return p.string() + " is not a directory";
  if (::access(p.c_str(), W_OK | X_OK) != 0)
    return "cannot write in " + p.string() + ": " + std::system_category().message(errno);
  return std::nullopt;
}

std::optional<std::string> lockHolder(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return std::nullopt;
  std::optional<std::string> who;
  if (::flock(fd, LOCK_SH | LOCK_NB) != 0 && errno == EWOULDBLOCK) {
    const std::string pid = pidIn(fd);
    who = pid.empty() ? "?" : pid;
  }
  ::close(fd);  // releases a shared lock taken here
  return who;
}

InstanceLock::~InstanceLock() {
  if (fd_ >= 0) ::close(fd_);  // releases the lock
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
