// Range sources behind one interface: the ranging thread calls poll() in a
// loop; every source returns within the timeout (a stalled device never
// blocks the thread forever).
#pragma once

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "covor/ranging/line_protocols.h"
#include "covor/ranging/range_sample.h"

namespace covor::ranging {

/// A range pipe's rows: their arrival minus their stamp [s] over the rows
/// taken, the writer's delay. No measurement arrives before it is made, so a
/// row stamped after its arrival (`ahead`, by more than 1 ms) says that the
/// writer's clock or its stamps are ahead of this host's, and that its ranges
/// are placed that much late (one over 1 s ahead is rejected, `future`).
struct ArrivalLag {
  static constexpr double kAheadTolerance = 1e-3;  ///< [s] the stamps' rounding
  std::uint64_t n = 0;
  double min_s = 0.0, max_s = 0.0, sum_s = 0.0;
  std::uint64_t ahead = 0;
  /// One row that arrived at `t_arrival`, placed at `t_sample` (one clock).
  void add(double t_arrival, double t_sample) {
    const double lag = t_arrival - t_sample;
    min_s = n == 0 ? lag : std::min(min_s, lag);
    max_s = n == 0 ? lag : std::max(max_s, lag);
    sum_s += lag;
    ++n;
    if (lag < -kAheadTolerance) ++ahead;
  }
  double mean_s() const { return n == 0 ? 0.0 : sum_s / static_cast<double>(n); }
};

struct SourceStats {
  DecodeStats decode;
  std::uint64_t reopens = 0;      ///< successful (re)opens of a device
  std::uint64_t open_failures = 0;
  std::uint64_t disconnects = 0;
  bool connected = false;  ///< a device is open now (a live source)
  /// Why the device is not open now (the last open failure or disconnect); empty while it is.
  std::string error;
  /// A device that stamps its samples: its clock's rate error against the
  /// host's [ppm], once fitted (DeviceClock).
  std::optional<double> device_skew_ppm;
  /// Host time minus device time at the latest sample [s], once mapped.
  std::optional<double> device_offset_s;
  /// A range pipe whose rows carry their own stamps (not stamped on arrival).
  ArrivalLag arrival_lag;
};

class RangeSource {
 public:
  virtual ~RangeSource() = default;
  /// Appends the samples available within `timeout` to `out`; returns how many.
  virtual std::size_t poll(std::chrono::milliseconds timeout, std::vector<RangeSample>& out) = 0;
  /// True when a finite source (a replayed log) has nothing more to give.
  virtual bool finished() const { return false; }
  virtual const SourceStats& stats() const = 0;
};

/// Replays samples in time order: a simulated stream (from the UWB model
/// along ground-truth trajectories) or a recorded log.
class ReplaySource : public RangeSource {
 public:
  explicit ReplaySource(std::vector<RangeSample> samples = {});
  /// Emits every sample with t <= until (all remaining when until is +inf).
  std::size_t pollUntil(double until, std::vector<RangeSample>& out);
  std::size_t poll(std::chrono::milliseconds timeout, std::vector<RangeSample>& out) override;
  bool finished() const override { return next_ >= samples_.size(); }
  const SourceStats& stats() const override { return stats_; }
  const std::vector<RangeSample>& all() const { return samples_; }

 protected:
  std::vector<RangeSample> samples_;
  std::size_t next_ = 0;
  SourceStats stats_;
};

/// CSV log replay (format in docs/uwb_serial.md):
///   # comment
///   t,agent,kind,peer,range,sigma[,rx_power_dbm,fp_power_dbm]
/// kind is "agent" or "anchor". Bad rows are counted and skipped, never fatal.
/// Opening a missing file throws std::runtime_error.
class CsvReplaySource final : public ReplaySource {
 public:
  explicit CsvReplaySource(const std::string& path, double max_range = 200.0);
};

/// A live source's samples out[from..] in time order: one stamped more than
/// `slack` [s] before the last one given (`last_t`, updated) is dropped and
/// counted in `dropped` (and no longer in stats.samples); a smaller step back
/// is clamped to it.
void keepInTimeOrder(std::vector<RangeSample>& out, std::size_t from, double& last_t, std::uint64_t& dropped,
                     DecodeStats& stats, double slack = 1e-3);

/// Parses one CSV row; false for a malformed row.
bool parseCsvRow(const std::string& line, RangeSample* s);
std::string formatCsvRow(const RangeSample& s);
void writeCsv(const std::string& path, const std::vector<RangeSample>& samples);

}  // namespace covor::ranging
