// Pure decoders of UWB device output: bytes -> lines -> RangeSamples, and the
// interface of every device protocol, line or binary (StreamDecoder).
//
// Protocols (docs/uwb_serial.md):
//  * DWM1001 (Decawave/Qorvo PANS firmware) UART shell, `lec` output:
//      DIST,<n>,AN0,<id>,<x>,<y>,<z>,<d>,AN1,...,POS,<x>,<y>,<z>,<qf>
//    and `les` output:
//      <id>[<x>,<y>,<z>]=<d> <id>[...]=<d> ... le_us=<us> est[<x>,<y>,<z>,<qf>]
//    <id> is the anchor's 16-bit short id in hex; it is the anchor id of the sample.
//  * CoVOR line protocol for custom firmware (NMEA-like, XOR checksum):
//      $CVR,<t_ms>,<A|N>,<peer>,<range_m>[,<rx_dbm>,<fp_dbm>]*<HH>
//    A = peer is an agent, N = peer is an anchor (node).
//  * Nooploop LinkTrack, the binary NodeFrame2, NodeFrame3 or TagFrame0 (ranging/linktrack.h).
#pragma once

#include <cstdint>
#include <memory>
#include <cmath>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "covor/ranging/device_clock.h"
#include "covor/ranging/range_sample.h"

namespace covor::ranging {

struct DecodeStats {
  std::uint64_t lines = 0;
  std::uint64_t samples = 0;
  std::uint64_t ignored = 0;         ///< prompts, echoes, other shell output
  std::uint64_t garbled = 0;         ///< a line of the protocol that does not parse
  std::uint64_t bad_checksum = 0;
  std::uint64_t impossible = 0;      ///< negative, NaN or beyond max range
  std::uint64_t backwards = 0;       ///< device time went backwards (sample dropped)
  std::uint64_t device_resets = 0;   ///< large backwards jump taken as a device restart
  std::uint64_t too_long = 0;        ///< line longer than the limit, dropped
  /// Stamped before a sample already given: the host clock was set back (dropped
  /// until the clock has passed the last stamp, as the live camera does).
  std::uint64_t clock_back = 0;
  std::uint64_t host_clock_steps = 0;  ///< host clock steps the device's clock showed (not a rejection)
  std::uint64_t foreign = 0;  ///< a range pipe's row of another agent than this robot
  std::uint64_t future = 0;   ///< a range pipe's row stamped more than 1 s after it arrived
  std::uint64_t rejected() const {
    return garbled + bad_checksum + impossible + backwards + too_long + clock_back + foreign + future;
  }
};

/// Splits a byte stream into lines (\n or \r\n; \r alone also ends a line, as
/// the DWM1001 shell sends), keeping a partial line across calls. Lines
/// longer than max_len are dropped and counted.
class LineSplitter {
 public:
  explicit LineSplitter(std::size_t max_len = 1024) : max_len_(max_len) {}
  /// Appends complete lines to `out`.
  void process(std::string_view bytes, std::vector<std::string>& out, DecodeStats& stats);
  void reset() {
    partial_.clear();
    overflow_ = false;
  }

 private:
  std::size_t max_len_;
  std::string partial_;
  bool overflow_ = false;
};

struct DecoderConfig {
  std::uint32_t agent = 0;    ///< the measuring agent (this robot)
  double max_range = 200.0;   ///< [m]
  double sigma = 0.1;         ///< sigma put in the samples [m]
  /// A device time that goes back more than this [s] is a device restart.
  double reset_jump = 10.0;
};

/// Decodes one protocol's lines. `t_host` is the host's receive time [s],
/// used as the sample time when the protocol carries none.
class LineDecoder {
 public:
  virtual ~LineDecoder() = default;
  virtual void process(std::string_view line, double t_host, std::vector<RangeSample>& out,
                       DecodeStats& stats) = 0;
  /// The device clock's mapping, for a protocol whose device stamps its samples.
  virtual const DeviceClock* deviceClock() const { return nullptr; }
};

/// A line without the spaces, tabs and carriage returns around it.
std::string_view trimLine(std::string_view s);
/// A range a device could have measured: finite, above 0 and at most `max_range` [m].
inline bool plausibleRange(double range, double max_range) {
  return std::isfinite(range) && range > 0.0 && range <= max_range;
}

/// A device time [s] mapped to host time by `clock`, its events counted in
/// `stats`; nullopt (counted `backwards`) when it cannot be.
std::optional<double> mapDeviceTime(DeviceClock& clock, double t_dev, double t_host, DecodeStats& stats);
/// `clock` with its reset jump set to the decoder's.
DeviceClockConfig withResetJump(DeviceClockConfig clock, double reset_jump);

class Dwm1001Decoder final : public LineDecoder {
 public:
  explicit Dwm1001Decoder(DecoderConfig c) : c_(c) {}
  void process(std::string_view line, double t_host, std::vector<RangeSample>& out,
               DecodeStats& stats) override;

 private:
  DecoderConfig c_;
};

/// Its samples' device times are mapped to host time by a DeviceClock: the
/// least delay, the device clock's rate error, restarts and host clock steps.
class CovorLineDecoder final : public LineDecoder {
 public:
  explicit CovorLineDecoder(DecoderConfig c, DeviceClockConfig clock = {});
  void process(std::string_view line, double t_host, std::vector<RangeSample>& out,
               DecodeStats& stats) override;
  const DeviceClock* deviceClock() const override { return &clock_; }

 private:
  DecoderConfig c_;
  DeviceClock clock_;
};

/// A line protocol's decoder: "dwm1001" or "covor".
std::unique_ptr<LineDecoder> makeDecoder(const std::string& protocol, DecoderConfig c);

/// What a serial port's reader feeds: the bytes of each read, as they come.
class StreamDecoder {
 public:
  virtual ~StreamDecoder() = default;
  /// Appends the samples that the bytes complete; `t_host` is their arrival.
  virtual void process(std::string_view bytes, double t_host, std::vector<RangeSample>& out,
                       DecodeStats& stats) = 0;
  /// The port was opened again: a partial line or frame is dropped.
  virtual void reset() = 0;
  /// The stream ended (a pipe's writer closed it): what it held, if it can
  /// stand alone (a last line without its end; not a partial frame).
  virtual void finish(double /*t_host*/, std::vector<RangeSample>& /*out*/, DecodeStats& /*stats*/) {}
  virtual const DeviceClock* deviceClock() const { return nullptr; }
};

/// A line protocol on a byte stream: a LineSplitter, then its LineDecoder.
class LineStreamDecoder final : public StreamDecoder {
 public:
  explicit LineStreamDecoder(std::unique_ptr<LineDecoder> lines, std::size_t max_line = 1024)
      : decoder_(std::move(lines)), splitter_(max_line) {}
  void process(std::string_view bytes, double t_host, std::vector<RangeSample>& out,
               DecodeStats& stats) override;
  void reset() override { splitter_.reset(); }
  void finish(double t_host, std::vector<RangeSample>& out, DecodeStats& stats) override {
    process("\n", t_host, out, stats);
  }
  const DeviceClock* deviceClock() const override { return decoder_->deviceClock(); }

 private:
  std::unique_ptr<LineDecoder> decoder_;
  LineSplitter splitter_;
  std::vector<std::string> lines_;
};

/// "dwm1001", "covor" (lines) or "linktrack" (ranging/linktrack.h, with the
/// modules that are anchors whatever role they report).
std::unique_ptr<StreamDecoder> makeStreamDecoder(const std::string& protocol, DecoderConfig c,
                                                 const std::vector<std::uint32_t>& anchor_ids = {});

/// Formats a CoVOR protocol line with its checksum (for tests and simulators).
std::string formatCovorLine(double t_ms, bool peer_is_anchor, std::uint32_t peer, double range_m,
                            double rx_dbm, double fp_dbm);

}  // namespace covor::ranging
