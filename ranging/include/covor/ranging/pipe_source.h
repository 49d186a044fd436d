// Ranges from another program through a named pipe (FIFO): a UWB driver of
// any make, or a bridge from its ROS topic, writes the range log's rows
// (docs/uwb_serial.md, "A range pipe"), each stamped with the Unix time of
// its measurement.
#pragma once

#include <chrono>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <spdlog/logger.h>

#include "covor/ranging/line_protocols.h"
#include "covor/ranging/range_source.h"

namespace covor::ranging {

struct PipeSourceConfig {
  std::string path;          ///< the FIFO; created when it is not there
  std::uint32_t agent = 0;   ///< this robot: rows of another agent are rejected (foreign)
  double max_range = 200.0;  ///< [m]
  double latency_s = 0.0;    ///< taken off every stamp (as the serial device's)
  /// Stamp each row when it arrives, not with its own time (a driver that
  /// knows no time; latency_s then is the whole delay).
  bool stamp_on_arrival = false;
};

/// One row of the range log (`t,agent,kind,peer,range,sigma[,rx,fp]`) as a
/// pipe gives it: `t` is the measurement's Unix time [s], mapped to swarm time
/// by `unix_to_swarm`. Comments and empty lines are ignored; a row that does
/// not parse is garbled, one of another agent foreign, an impossible range
/// impossible, and one stamped more than 1 s after its arrival future.
class PipeRowDecoder final : public LineDecoder {
 public:
  PipeRowDecoder(PipeSourceConfig c, std::function<double(double)> unix_to_swarm);
  void process(std::string_view line, double t_host, std::vector<RangeSample>& out, DecodeStats& stats) override;

 private:
  PipeSourceConfig c_;
  std::function<double(double)> unix_to_swarm_;
};

/// Reads the FIFO without blocking longer than poll's timeout. A writer may
/// come and go: when the last one closes (`disconnects`), the pipe is opened
/// again for the next. Rows are released in time order: one stamped before
/// the last one given is dropped (`backwards`).
class PipeSource final : public RangeSource {
 public:
  using Clock = std::function<double()>;  ///< host time as swarm time [s]
  PipeSource(PipeSourceConfig config, Clock clock, std::function<double(double)> unix_to_swarm,
             std::shared_ptr<spdlog::logger> log);
  ~PipeSource() override;
  PipeSource(const PipeSource&) = delete;
  PipeSource& operator=(const PipeSource&) = delete;
  std::size_t poll(std::chrono::milliseconds timeout, std::vector<RangeSample>& out) override;
  const SourceStats& stats() const override { return stats_; }

 private:
  void tryOpen(double now);
  void close();
  void writerLeft(std::vector<RangeSample>& out);

  PipeSourceConfig config_;
  Clock clock_;
  std::shared_ptr<spdlog::logger> log_;
  LineStreamDecoder decoder_;
  SourceStats stats_;
  int fd_ = -1;
  bool heard_ = false;  ///< a writer has written since the pipe was opened
  double next_open_ = 0.0, backoff_ = 0.1;
  double last_t_ = -1e300;
  std::uint64_t last_rejected_ = 0;
  double last_log_ = -1e9;
};

/// Makes a FIFO at `path` (mode 0660) unless one is there; why not, when the
/// path is something else or cannot be made.
std::optional<std::string> ensureFifo(const std::string& path);

}  // namespace covor::ranging
