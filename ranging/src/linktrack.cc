#include "covor/ranging/linktrack.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

namespace covor::ranging {

namespace {
constexpr std::uint8_t kHeader = 0x55;
constexpr std::uint8_t kTagFrame0 = 0x01;
constexpr std::uint8_t kNodeFrame2 = 0x04;
constexpr std::uint8_t kNodeFrame3 = 0x05;

/// A node frame's layout: its length at byte 2, then `fixed` bytes up to
/// the node count's (the last of them), node blocks of `block` bytes, a checksum.
struct NodeLayout {
  std::size_t fixed;
  std::size_t block;
  std::size_t system_time_at;
  std::size_t minLength() const { return fixed + 1; }
  std::size_t maxLength() const { return fixed + 255 * block + 1; }
};
constexpr NodeLayout kNode2{119, 13, 6};
constexpr NodeLayout kNode3{21, 7, 10};

std::uint32_t u16(const std::uint8_t* p) { return static_cast<std::uint32_t>(p[0] | p[1] << 8); }
std::uint32_t u32(const std::uint8_t* p) {
  return static_cast<std::uint32_t>(p[0]) | static_cast<std::uint32_t>(p[1]) << 8 |
         static_cast<std::uint32_t>(p[2]) << 16 | static_cast<std::uint32_t>(p[3]) << 24;
}
/// A signed 24-bit little-endian integer.
std::int32_t i24(const std::uint8_t* p) {
  const std::uint32_t u = static_cast<std::uint32_t>(p[0]) | static_cast<std::uint32_t>(p[1]) << 8 |
                          static_cast<std::uint32_t>(p[2]) << 16;
  return static_cast<std::int32_t>(u & 0x800000u ? u | 0xff000000u : u);
}
std::uint8_t checksum(const std::uint8_t* p, std::size_t n) {
  std::uint8_t sum = 0;
  for (std::size_t i = 0; i < n; ++i) sum = static_cast<std::uint8_t>(sum + p[i]);
  return sum;
}
}  // namespace

LinkTrackDecoder::LinkTrackDecoder(DecoderConfig c, std::vector<std::uint32_t> anchor_ids, DeviceClockConfig clock)
    : c_(c), anchor_ids_(std::move(anchor_ids)), clock_(withResetJump(clock, c.reset_jump)) {}

void LinkTrackDecoder::reset() {
  buf_.clear();
  in_junk_ = false;
}

void LinkTrackDecoder::process(std::string_view bytes, double t_host, std::vector<RangeSample>& out,
                               DecodeStats& stats) {
  buf_.insert(buf_.end(), bytes.begin(), bytes.end());
  std::size_t at = 0;  // the first byte not yet consumed
  const auto skip = [&](std::size_t n) {  // bytes that are no frame of ours
    if (!in_junk_) ++stats.ignored;
    in_junk_ = true;
    at += n;
  };
  while (at < buf_.size()) {
    const std::uint8_t* p = buf_.data() + at;
    const std::size_t left = buf_.size() - at;
    if (p[0] != kHeader) {
      const auto next = std::find(buf_.begin() + static_cast<std::ptrdiff_t>(at), buf_.end(), kHeader);
      skip(static_cast<std::size_t>(next - (buf_.begin() + static_cast<std::ptrdiff_t>(at))));
      continue;
    }
    if (left < 2) break;
    if (p[1] == kTagFrame0) {  // fixed size, no length field
      if (left < kTagFrame0Size) break;
      ++stats.lines;
      in_junk_ = false;
      if (checksum(p, kTagFrame0Size - 1) != p[kTagFrame0Size - 1]) {
        ++stats.bad_checksum;
        at += 1;
        continue;
      }
      decodeTagFrame0(p, t_host, out, stats);
      at += kTagFrame0Size;
      continue;
    }
    if (p[1] != kNodeFrame2 && p[1] != kNodeFrame3) {  // another NLink frame (or a 0x55 in one): look on
      skip(1);
      continue;
    }
    const NodeLayout& l = p[1] == kNodeFrame2 ? kNode2 : kNode3;
    if (left < 4) break;
    const std::size_t n = u16(p + 2);
    if (n < l.minLength() || n > l.maxLength() || (n - l.minLength()) % l.block != 0) {
      ++stats.lines;
      ++stats.garbled;
      in_junk_ = false;
      at += 1;  // a header by chance, or a length that is off: resynchronise
      continue;
    }
    if (left < n) break;  // the rest of the frame comes with the next read
    ++stats.lines;
    in_junk_ = false;
    if (checksum(p, n - 1) != p[n - 1]) {
      ++stats.bad_checksum;
      at += 1;
      continue;
    }
    if (l.minLength() + l.block * p[l.fixed - 1] != n) {  // the node count disagrees with the length
      ++stats.garbled;
      at += 1;
      continue;
    }
    decodeNodeFrame(p, t_host, out, stats);
    at += n;
  }
  buf_.erase(buf_.begin(), buf_.begin() + static_cast<std::ptrdiff_t>(at));
}

void LinkTrackDecoder::emit(bool anchor, std::uint32_t peer, std::int32_t distance_mm, std::uint32_t ms,
                            double fp_dbm, double rx_dbm, double t_host, std::vector<RangeSample>& out,
                            DecodeStats& stats) {
  const double range = distance_mm * 1e-3;
  if (!plausibleRange(range, c_.max_range)) {
    ++stats.impossible;
    return;
  }
  const auto t = mapDeviceTime(clock_, ms * 1e-3, t_host, stats);
  if (!t) return;
  RangeSample s;
  s.agent = c_.agent;
  s.peer_kind = anchor ? RangeSample::PeerKind::kAnchor : RangeSample::PeerKind::kAgent;
  s.peer = peer;
  s.t = *t;
  s.range = range;
  s.sigma = c_.sigma;
  s.fp_power_dbm = fp_dbm;
  s.rx_power_dbm = rx_dbm;
  out.push_back(s);
  ++stats.samples;
}

void LinkTrackDecoder::decodeNodeFrame(const std::uint8_t* f, double t_host, std::vector<RangeSample>& out,
                                       DecodeStats& stats) {
  const bool frame2 = f[1] == kNodeFrame2;
  const NodeLayout& l = frame2 ? kNode2 : kNode3;
  const std::uint32_t frame_ms = u32(f + l.system_time_at);
  const std::size_t count = f[l.fixed - 1];
  for (std::size_t i = 0; i < count; ++i) {
    const std::uint8_t* b = f + l.fixed + i * l.block;
    const std::uint8_t role = b[0];
    if (role != 0 && role != 1 && role != 2) {  // a console, a data-transfer node or a monitor
      ++stats.ignored;
      continue;
    }
    // NodeFrame2's ranging time when the block carries one up to 1 s before
    // the frame's (20 ms in Nooploop's published frame), else the frame's.
    std::uint32_t ms = frame_ms;
    if (frame2) {
      const std::uint32_t node_ms = u32(b + 7);
      if (node_ms <= frame_ms && frame_ms - node_ms <= 1000) ms = node_ms;
    }
    const bool anchor = role == 1 || std::find(anchor_ids_.begin(), anchor_ids_.end(), b[1]) != anchor_ids_.end();
    emit(anchor, b[1], i24(b + 2), ms, b[5] * -0.5, b[6] * -0.5, t_host, out, stats);
  }
}

void LinkTrackDecoder::decodeTagFrame0(const std::uint8_t* f, double t_host, std::vector<RangeSample>& out,
                                       DecodeStats& stats) {
  constexpr std::size_t kDistances = 22, kSystemTime = 112;
  const double nan = std::numeric_limits<double>::quiet_NaN();  // no powers in this frame
  for (std::uint32_t i = 0; i < 8; ++i) {
    const std::int32_t mm = i24(f + kDistances + 3 * std::size_t{i});
    if (mm == 0) continue;  // anchor i not ranged
    emit(true, i, mm, u32(f + kSystemTime), nan, nan, t_host, out, stats);
  }
}

std::string encodeLinkTrackFrame(std::uint8_t id, std::uint32_t system_time_ms, const std::vector<LinkTrackNode>& nodes) {
  const std::size_t count = std::min<std::size_t>(nodes.size(), 255);
  const std::size_t n = LinkTrackDecoder::kFixedPart + count * LinkTrackDecoder::kNodeBlock + 1;
  std::vector<std::uint8_t> f(n, 0);
  const auto put = [&f](std::size_t at, std::uint32_t v, int bytes) {
    for (int k = 0; k < bytes; ++k) f[at + static_cast<std::size_t>(k)] = static_cast<std::uint8_t>(v >> (8 * k));
  };
  f[0] = kHeader;
  f[1] = kNodeFrame2;
  put(2, static_cast<std::uint32_t>(n), 2);
  f[4] = 2;  // a tag
  f[5] = id;
  put(6, system_time_ms, 4);
  f[118] = static_cast<std::uint8_t>(count);
  for (std::size_t i = 0; i < count; ++i) {
    const auto& d = nodes[i];
    const std::size_t b = LinkTrackDecoder::kFixedPart + i * LinkTrackDecoder::kNodeBlock;
    f[b] = d.role;
    f[b + 1] = d.id;
    put(b + 2, static_cast<std::uint32_t>(static_cast<std::int32_t>(std::lround(d.distance_m * 1e3))) & 0xffffffu, 3);
    f[b + 5] = static_cast<std::uint8_t>(std::clamp(std::lround(d.fp_dbm * -2.0), 0L, 255L));
    f[b + 6] = static_cast<std::uint8_t>(std::clamp(std::lround(d.rx_dbm * -2.0), 0L, 255L));
    put(b + 7, d.system_time_ms, 4);
  }
  f[n - 1] = checksum(f.data(), n - 1);
  return std::string(f.begin(), f.end());
}

}  // namespace covor::ranging
