// Nooploop LinkTrack modules: the binary NLink protocol's frames that carry
// ranges, whichever of them a module is set to send (NAssistant). Pure:
// bytes in, RangeSamples out (docs/uwb_serial.md, "Nooploop LinkTrack").
//
// The layouts, little-endian (from Nooploop's NLink protocol and its published
// unpacking code, nooploop-dev/nlink_unpack, BSD-3-Clause); each frame ends
// with a checksum, the sum of all bytes before it modulo 256:
// - NodeFrame2 (distributed ranging, with positions):
//     0 0x55 0x04, 2 u16 frame length, 4 u8 role, u8 id, 6 u32 system time [ms]
//     (the modules' common clock), 10..117 position, velocity, IMU, voltage
//     (not used), 118 u8 node count n, 119 n blocks of 13 bytes: u8 role, u8 id,
//     i24 distance [mm], u8 fp_rssi and u8 rx_rssi [-0.5 dBm], u32 system time
//     of the ranging [ms], 2 reserved.
// - NodeFrame3 (distributed ranging, ranges only):
//     0 0x55 0x05, 2 u16 frame length, 4 u8 role, u8 id, 6 u32 local time,
//     10 u32 system time [ms], 14 reserved, 18 u16 voltage, 20 u8 node count n,
//     21 n blocks of 7 bytes: u8 role, u8 id, i24 distance [mm], u8 fp_rssi,
//     u8 rx_rssi.
// - TagFrame0 (a tag of the anchor-based mode, LP), 128 bytes, no length:
//     0 0x55 0x01, 2 u8 id, u8 role, 4 position and velocity, 22 8 × i24
//     distance [mm] to anchors 0-7 (0: not ranged), 46..107 IMU and attitude,
//     108 u32 local time, 112 u32 system time [ms], 116..126 the rest.
// In the node frames, a peer of role anchor (1) is an anchor, one of role node
// (0) or tag (2) an agent, unless its id is among `anchor_ids` (a fixed module
// that reports the role node); the module id is the anchor or agent id. Other
// roles are ignored. In TagFrame0, distance i is to the anchor of id i.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "covor/ranging/line_protocols.h"

namespace covor::ranging {

/// The decoder of NodeFrame2, NodeFrame3 and TagFrame0: finds frames in the
/// byte stream (a frame cut by a read is kept for the next), checks their
/// length and checksum, and maps the modules' clock to host time
/// (DeviceClock). A frame that fails is counted (garbled, bad_checksum) and
/// the search goes on from the byte after its header, so one bad byte costs
/// one frame. Bytes between frames and frames of other NLink kinds are
/// `ignored` (a run of them counts once); `lines` counts the frames found.
class LinkTrackDecoder final : public StreamDecoder {
 public:
  /// `anchor_ids`: modules that are anchors whatever role they report.
  explicit LinkTrackDecoder(DecoderConfig c, std::vector<std::uint32_t> anchor_ids = {}, DeviceClockConfig clock = {});
  void process(std::string_view bytes, double t_host, std::vector<RangeSample>& out, DecodeStats& stats) override;
  void reset() override;
  const DeviceClock* deviceClock() const override { return &clock_; }

  static constexpr std::size_t kFixedPart = 119;  ///< NodeFrame2's bytes before the node blocks
  static constexpr std::size_t kNodeBlock = 13;   ///< NodeFrame2's bytes per node
  static constexpr std::size_t kTagFrame0Size = 128;

 private:
  /// One whole node frame (NodeFrame2 or 3) that passed its checks.
  void decodeNodeFrame(const std::uint8_t* f, double t_host, std::vector<RangeSample>& out, DecodeStats& stats);
  void decodeTagFrame0(const std::uint8_t* f, double t_host, std::vector<RangeSample>& out, DecodeStats& stats);
  /// A range at module time `ms`, or a rejection counted.
  void emit(bool anchor, std::uint32_t peer, std::int32_t distance_mm, std::uint32_t ms, double fp_dbm,
            double rx_dbm, double t_host, std::vector<RangeSample>& out, DecodeStats& stats);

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
