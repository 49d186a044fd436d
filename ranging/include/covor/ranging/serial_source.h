// A UWB device on a serial port (termios, raw 8N1, configurable baud).
// Unplugging is survived: on a hang-up or read error the port is closed and
// reopened with exponential back-off; poll() never blocks longer than asked.
#pragma once

#include <spdlog/logger.h>

#include <functional>
#include <memory>

#include "covor/ranging/range_source.h"

namespace covor::ranging {

/// RAII file descriptor of an open, configured serial port.
class SerialPort {
 public:
  /// Opens and configures; throws std::runtime_error with the reason.
  SerialPort(const std::string& path, int baud);
  ~SerialPort();
  SerialPort(const SerialPort&) = delete;
  SerialPort& operator=(const SerialPort&) = delete;
  int fd() const { return fd_; }
  /// Writes all bytes (e.g. the "lec\r" command); false on error.
  bool write(std::string_view bytes);

 private:
  int fd_ = -1;
};

struct SerialSourceConfig {
  std::string device = "/dev/ttyACM0";
  int baud = 115200;
  std::string protocol = "dwm1001";  ///< "dwm1001", "covor" or "linktrack"
  /// LinkTrack: module ids that are anchors whatever role they report.
  std::vector<std::uint32_t> anchor_ids;
  /// Sent after each open, e.g. "\r\r" then "lec\r" for the DWM1001 shell.
  std::string init_command;
  double backoff_initial_s = 0.1, backoff_max_s = 5.0;
  /// [s] the fixed delay from a measurement to its line's arrival, taken off
  /// every stamp: the device's ranging cycle and the line's time on the wire
  /// (as the camera's latency_s).
  double latency_s = 0.0;
  DecoderConfig decoder;
};

class SerialSource final : public RangeSource {
 public:
  using Clock = std::function<double()>;  ///< host time [s] (swarm clock)
  SerialSource(SerialSourceConfig config, Clock clock, std::shared_ptr<spdlog::logger> log);
  std::size_t poll(std::chrono::milliseconds timeout, std::vector<RangeSample>& out) override;
  const SourceStats& stats() const override { return stats_; }
  bool connected() const { return port_ != nullptr; }

 private:
  void tryOpen(double now);
  void disconnect(double now, const char* why);
  void logRateLimited(const char* what);
  static constexpr double kStampSlack = 1e-3;  ///< [s] a smaller step back is clamped, not dropped

  SerialSourceConfig config_;
  Clock clock_;
  std::shared_ptr<spdlog::logger> log_;
  std::unique_ptr<SerialPort> port_;
  std::unique_ptr<StreamDecoder> decoder_;
  SourceStats stats_;
  double next_open_ = 0.0, backoff_ = 0.0, last_log_ = -1e9;
  double last_t_ = -1e300;  ///< the latest stamp given
  std::uint64_t suppressed_ = 0, last_rejected_ = 0;
};

int baudConstant(int baud);  ///< termios speed_t for a baud rate; -1 if unsupported

}  // namespace covor::ranging
