#include "covor/ranging/pipe_source.h"

#include <fcntl.h>
#include <poll.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <system_error>
#include <utility>

namespace covor::ranging {

namespace {
std::string errnoText() { return std::system_category().message(errno); }
}  // namespace

PipeRowDecoder::PipeRowDecoder(PipeSourceConfig c, std::function<double(double)> unix_to_swarm)
    : c_(std::move(c)), unix_to_swarm_(std::move(unix_to_swarm)) {}

void PipeRowDecoder::process(std::string_view raw, double t_host, std::vector<RangeSample>& out,
                             DecodeStats& stats) {
  const std::string_view line = trimLine(raw);
  if (line.empty() || line.front() == '#') {
    ++stats.ignored;
    return;
  }
  RangeSample s;
  if (!parseCsvRow(std::string(line), &s)) {
    ++stats.garbled;
    return;
  }
  if (s.agent != c_.agent) {
    ++stats.foreign;
    return;
  }
  if (!plausibleRange(s.range, c_.max_range)) {
    ++stats.impossible;
    return;
  }
  const double t = c_.stamp_on_arrival ? t_host : unix_to_swarm_(s.t);
  if (!std::isfinite(t)) {
    ++stats.garbled;
    return;
  }
  if (t > t_host + 1.0) {  // a driver's clock ahead of this host's, or a wrong unit
    ++stats.future;
    return;
  }
  s.t = t;
  out.push_back(s);
  ++stats.samples;
}

std::optional<std::string> ensureFifo(const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) == 0) {
    if (S_ISFIFO(st.st_mode)) return std::nullopt;
    return path + ": not a named pipe (FIFO); remove it, or point \"ranging/pipe\" elsewhere";
  }
  if (errno != ENOENT) return path + ": " + errnoText();
  if (::mkfifo(path.c_str(), 0660) != 0) {
    if (errno == EEXIST) return std::nullopt;  // made by another meanwhile
    return path + ": cannot make a named pipe: " + errnoText();
  }
  ::chmod(path.c_str(), 0660);  // whatever the umask: a writer of the agent's group may write
  return std::nullopt;
}

PipeSource::PipeSource(PipeSourceConfig config, Clock clock, std::function<double(double)> unix_to_swarm,
                       std::shared_ptr<spdlog::logger> log)
    : config_(config),
      clock_(std::move(clock)),
      log_(std::move(log)),
      decoder_(std::make_unique<PipeRowDecoder>(std::move(config), std::move(unix_to_swarm))) {}

PipeSource::~PipeSource() { close(); }

void PipeSource::close() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

void PipeSource::tryOpen(double now) {
  if (now < next_open_) return;
  std::optional<std::string> why = ensureFifo(config_.path);
  if (!why) {
    // Non-blocking: the open succeeds with no writer, and poll waits for one.
    fd_ = ::open(config_.path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC);
    if (fd_ < 0) why = config_.path + ": " + errnoText();
  }
  if (why) {
    ++stats_.open_failures;
    stats_.error = *why;
    next_open_ = now + backoff_;
    backoff_ = std::min(2.0 * backoff_, 5.0);
    if (log_ && stats_.open_failures % 20 == 1) log_->warn("range pipe: {}", *why);
    return;
  }
  ++stats_.reopens;
  backoff_ = 0.1;
  decoder_.reset();
  if (stats_.reopens == 1 && log_) log_->info("range pipe {}: open, waiting for a writer", config_.path);
  stats_.error = "no writer";
}

void PipeSource::writerLeft(std::vector<RangeSample>& out) {
  decoder_.finish(clock_(), out, stats_.decode);  // a last row without its newline
  if (heard_) {
    ++stats_.disconnects;
    if (log_) log_->info("range pipe {}: the writer closed it; waiting for the next", config_.path);
  }
  heard_ = false;
  stats_.connected = false;
  stats_.error = "no writer";
  // Opened again, poll waits for the next writer (a pipe whose writer left
  // would report a hang-up at once, for ever).
  close();
  tryOpen(clock_());
}

std::size_t PipeSource::poll(std::chrono::milliseconds timeout, std::vector<RangeSample>& out) {
  if (fd_ < 0) {
    const double now = clock_();
    tryOpen(now);
    if (fd_ < 0) {
      const double wait = std::max(0.0, std::min(next_open_ - now, static_cast<double>(timeout.count()) * 1e-3));
      ::usleep(static_cast<useconds_t>(wait * 1e6));
      return 0;
    }
  }
  pollfd p{fd_, POLLIN, 0};
  const int r = ::poll(&p, 1, static_cast<int>(timeout.count()));
  if (r <= 0) return 0;  // nothing, or EINTR: next call
  const std::size_t before = out.size();
  const double t = clock_();
  char buf[4096];
  const ssize_t n = (p.revents & POLLIN) ? ::read(fd_, buf, sizeof buf) : 0;
  if (n < 0) {
    if (errno == EAGAIN || errno == EINTR) return 0;
    stats_.error = config_.path + ": " + errnoText();
    close();
    return 0;
  }
  if (n == 0) {
    writerLeft(out);  // a hang-up, or the end of the writer's stream
  } else {
    heard_ = true;
    stats_.connected = true;
    stats_.error.clear();
    decoder_.process(std::string_view(buf, static_cast<std::size_t>(n)), t, out, stats_.decode);
  }
  // The latency taken off, in time order.
  for (std::size_t i = before; i < out.size(); ++i) out[i].t -= config_.latency_s;
  keepInTimeOrder(out, before, last_t_, stats_.decode.backwards, stats_.decode);
  if (!config_.stamp_on_arrival) {
    const std::uint64_t ahead_before = stats_.arrival_lag.ahead;
    for (std::size_t i = before; i < out.size(); ++i) stats_.arrival_lag.add(t, out[i].t);
    if (ahead_before == 0 && stats_.arrival_lag.ahead > 0 && log_)
      log_->warn("range pipe {}: a row stamped {:.3f} s after it arrived: the writer's clock or its stamps are ahead "
                 "of this host's, and its ranges are placed that much late (status.json: uwb/stamped_ahead)",
                 config_.path, -stats_.arrival_lag.min_s);
  }
  // At most one line a second; a rejection held back is in the next one.
  if (stats_.decode.rejected() != last_rejected_ && t - last_log_ >= 1.0 && log_) {
    const auto& d = stats_.decode;
    log_->warn("range pipe {}: rejected rows so far: not a row {}, of another agent {}, impossible {}, stamped after "
               "their arrival {}, back in time {}, too long {}",
               config_.path, d.garbled, d.foreign, d.impossible, d.future, d.backwards, d.too_long);
    last_log_ = t;
    last_rejected_ = stats_.decode.rejected();
  }
  return out.size() - before;
}

}  // namespace covor::ranging
