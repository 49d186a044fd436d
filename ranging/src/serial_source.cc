#include "covor/ranging/serial_source.h"

#include <fcntl.h>
#include <poll.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <stdexcept>
#include <system_error>

namespace covor::ranging {

namespace {
// strerror is not thread-safe; the serial thread runs beside others.
std::string errnoText() { return std::system_category().message(errno); }
}  // namespace

int baudConstant(int baud) {
  switch (baud) {
    case 9600: return B9600;
    case 19200: return B19200;
    case 38400: return B38400;
    case 57600: return B57600;
    case 115200: return B115200;
    case 230400: return B230400;
    case 460800: return B460800;
    case 921600: return B921600;
    default: return -1;
  }
}

SerialPort::SerialPort(const std::string& path, int baud) {
  const int speed = baudConstant(baud);
  if (speed < 0) throw std::runtime_error("unsupported baud rate " + std::to_string(baud));
  fd_ = ::open(path.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
  if (fd_ < 0) throw std::runtime_error(path + ": " + errnoText());
  termios tio{};
  if (::tcgetattr(fd_, &tio) != 0) {
    const std::string why = errnoText();
    ::close(fd_);
    fd_ = -1;
    throw std::runtime_error(path + ": not a terminal (" + why + ")");
  }
  ::cfmakeraw(&tio);
  tio.c_cflag |= CLOCAL | CREAD;
  tio.c_cflag &= ~static_cast<tcflag_t>(CRTSCTS | CSTOPB | PARENB);
  tio.c_cc[VMIN] = 0;
  tio.c_cc[VTIME] = 0;
  ::cfsetispeed(&tio, static_cast<speed_t>(speed));
  ::cfsetospeed(&tio, static_cast<speed_t>(speed));
  if (::tcsetattr(fd_, TCSANOW, &tio) != 0) {
    const std::string why = errnoText();
    ::close(fd_);
    fd_ = -1;
    throw std::runtime_error(path + ": cannot configure (" + why + ")");
  }
  // What the kernel buffered before the open is stale: its receive times
  // would stamp old measurements as new.
  ::tcflush(fd_, TCIFLUSH);
}

SerialPort::~SerialPort() {
  if (fd_ >= 0) ::close(fd_);
}

bool SerialPort::write(std::string_view bytes) {
  while (!bytes.empty()) {
    const ssize_t n = ::write(fd_, bytes.data(), bytes.size());
    if (n < 0) {
      if (errno == EINTR) continue;
      if (errno == EAGAIN) {
        pollfd p{fd_, POLLOUT, 0};
        if (::poll(&p, 1, 100) <= 0) return false;
        continue;
      }
      return false;
    }
    bytes.remove_prefix(static_cast<std::size_t>(n));
  }
  return true;
}

SerialSource::SerialSource(SerialSourceConfig config, Clock clock, std::shared_ptr<spdlog::logger> log)
    : config_(std::move(config)),
      clock_(std::move(clock)),
      log_(std::move(log)),
      decoder_(makeStreamDecoder(config_.protocol, config_.decoder, config_.anchor_ids)),
      backoff_(config_.backoff_initial_s) {}

void SerialSource::tryOpen(double now) {
  if (now < next_open_) return;
  try {
    port_ = std::make_unique<SerialPort>(config_.device, config_.baud);
    ++stats_.reopens;
    stats_.connected = true;
    stats_.error.clear();
    backoff_ = config_.backoff_initial_s;
    decoder_->reset();
    if (!config_.init_command.empty()) port_->write(config_.init_command);
    if (log_) log_->info("opened {} at {} baud ({})", config_.device, config_.baud, config_.protocol);
  } catch (const std::exception& e) {
    ++stats_.open_failures;
    stats_.error = e.what();
    next_open_ = now + backoff_;
    backoff_ = std::min(2.0 * backoff_, config_.backoff_max_s);
    if (log_ && stats_.open_failures % 20 == 1) log_->warn("cannot open UWB device: {}", e.what());
  }
}

void SerialSource::disconnect(double now, const char* why) {
  port_.reset();
  ++stats_.disconnects;
  stats_.connected = false;
  stats_.error = config_.device + ": " + why;
  next_open_ = now + backoff_;
  if (log_) log_->warn("UWB device {} lost ({}); reopening with back-off", config_.device, why);
}

void SerialSource::logRateLimited(const char* what) {
  const double now = clock_();
  if (now - last_log_ < 1.0) {
    ++suppressed_;
    return;
  }
  if (log_) {
    log_->warn("{} (rejected so far: garbled {}, checksum {}, impossible {}, backwards {}, too long {}, "
               "before an earlier stamp {}; {} similar lines suppressed)",
               what, stats_.decode.garbled, stats_.decode.bad_checksum, stats_.decode.impossible,
               stats_.decode.backwards, stats_.decode.too_long, stats_.decode.clock_back, suppressed_);
  }
  suppressed_ = 0;
  last_log_ = now;
}

std::size_t SerialSource::poll(std::chrono::milliseconds timeout, std::vector<RangeSample>& out) {
  const double now = clock_();
  if (!port_) {
    tryOpen(now);
    if (!port_) {
      // Sleep at most until the next open attempt or the timeout.
      const double wait = std::max(0.0, std::min(next_open_ - now, static_cast<double>(timeout.count()) * 1e-3));
      ::usleep(static_cast<useconds_t>(wait * 1e6));
      return 0;
    }
  }
  pollfd p{port_->fd(), POLLIN, 0};
  const int r = ::poll(&p, 1, static_cast<int>(timeout.count()));
  if (r < 0) return 0;  // EINTR: try again next call
  if (r == 0) return 0;
  if ((p.revents & (POLLHUP | POLLERR | POLLNVAL)) && !(p.revents & POLLIN)) {
    disconnect(now, "hang-up");
    return 0;
  }
  char buf[4096];
  const ssize_t n = ::read(port_->fd(), buf, sizeof buf);
  if (n < 0) {
    if (errno == EAGAIN || errno == EINTR) return 0;
    disconnect(now, errnoText().c_str());
    return 0;
  }
  if (n == 0) {
    disconnect(now, "end of file");
    return 0;
  }
  const std::size_t before = out.size();
  const double t = clock_();
  const std::uint64_t resets = stats_.decode.device_resets, steps = stats_.decode.host_clock_steps;
  decoder_->process(std::string_view(buf, static_cast<std::size_t>(n)), t, out, stats_.decode);
  for (std::size_t i = before; i < out.size(); ++i) out[i].t -= config_.latency_s;
  // A host clock set back would stamp new measurements as older ones, which
  // the graph would place at the robot's earlier positions.
  keepInTimeOrder(out, before, last_t_, stats_.decode.clock_back, stats_.decode, kStampSlack);
  if (const DeviceClock* dc = decoder_->deviceClock(); dc && dc->started()) {
    stats_.device_offset_s = dc->offsetAt(dc->lastDeviceTime());
    if (dc->skewFitted()) stats_.device_skew_ppm = dc->skew() * 1e6;
  }
  if (log_ && stats_.decode.device_resets != resets) log_->info("UWB device restarted: its clock is mapped anew");
  if (log_ && stats_.decode.host_clock_steps != steps)
    log_->warn("the host clock was stepped (the UWB device's clock shows it): the stamps follow it, and any before "
               "the last one given are dropped until the clock has passed it");
  if (stats_.decode.rejected() != last_rejected_) {
    last_rejected_ = stats_.decode.rejected();
    logRateLimited("rejected UWB device data");
  }
  return out.size() - before;
}

}  // namespace covor::ranging
