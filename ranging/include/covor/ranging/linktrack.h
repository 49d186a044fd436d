// Nooploop LinkTrack modules: the binary NLink protocol's NodeFrame2, which a
// module sends when its output protocol is set to it (NAssistant). Pure:
// bytes in, RangeSamples out (docs/uwb_serial.md, "Nooploop LinkTrack").
//
// A frame, little-endian (from Nooploop's NLink protocol and its published
// unpacking code, nooploop-dev/nlink_unpack, BSD-3-Clause):
//   0      0x55 (header), 0x04 (function mark: NodeFrame2)
//   2      u16 frame length, the whole frame with its checksum
//   4      u8 role, u8 id (this module)
//   6      u32 system time [ms] (the modules' common clock)
//   10..117 the module's own position, velocity, IMU, voltage (not used here)
//   118    u8 valid node count n
//   119    n blocks of 13 bytes: u8 role, u8 id, i24 distance [mm], u8 fp_rssi
//          and u8 rx_rssi [-0.5 dBm], u32 system time of the ranging [ms], 2 reserved
//   119+13n u8 checksum: the sum of all bytes before it, modulo 256
// A peer of role anchor (1) is an anchor, one of role node (0) or tag (2) an
// agent, unless its id is among `anchor_ids` (a fixed module that reports
// the role node); the module id is the anchor or agent id. Other roles are
// ignored.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "covor/ranging/line_protocols.h"

namespace covor::ranging {

/// The NodeFrame2 decoder: finds frames in the byte stream (a frame cut by a
/// read is kept for the next), checks their length and checksum, and maps
/// the modules' clock to host time (DeviceClock). A frame that fails is
/// counted (garbled, bad_checksum) and the search goes on from the byte after
/// its header, so one bad byte costs one frame. Bytes between frames and
/// frames of other NLink kinds are `ignored` (a run of them counts once);
/// `lines` counts the NodeFrame2 frames found.
class LinkTrackDecoder final : public StreamDecoder {
 public:
  /// `anchor_ids`: modules that are anchors whatever role they report.
  explicit LinkTrackDecoder(DecoderConfig c, std::vector<std::uint32_t> anchor_ids = {}, DeviceClockConfig clock = {});
  void process(std::string_view bytes, double t_host, std::vector<RangeSample>& out, DecodeStats& stats) override;
  void reset() override;
  const DeviceClock* deviceClock() const override { return &clock_; }

  static constexpr std::size_t kFixedPart = 119;  ///< bytes before the node blocks
  static constexpr std::size_t kNodeBlock = 13;
  /// The longest frame: 255 nodes.
  static constexpr std::size_t kMaxFrame = kFixedPart + 255 * kNodeBlock + 1;

 private:
  /// One whole frame that passed its checks.
  void decodeFrame(const std::uint8_t* f, std::size_t n, double t_host, std::vector<RangeSample>& out,
                   DecodeStats& stats);

  DecoderConfig c_;
  std::vector<std::uint32_t> anchor_ids_;
  DeviceClock clock_;
  std::vector<std::uint8_t> buf_;
  bool in_junk_ = false;  ///< the bytes dropped last were not a frame (counted once per run)
};

/// One peer's range in a frame (for tests and simulated devices).
struct LinkTrackNode {
  std::uint8_t role = 1;  ///< 0 node, 1 anchor, 2 tag
  std::uint8_t id = 0;
  double distance_m = 0.0;
  double fp_dbm = -90.0, rx_dbm = -80.0;
  std::uint32_t system_time_ms = 0;
};
/// A NodeFrame2 frame of module `id` (role tag) at `system_time_ms`, with a
/// valid checksum and zero for the fields this decoder does not read.
std::string encodeLinkTrackFrame(std::uint8_t id, std::uint32_t system_time_ms, const std::vector<LinkTrackNode>& nodes);

}  // namespace covor::ranging
