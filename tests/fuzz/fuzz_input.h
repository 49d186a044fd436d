// Reading fuzz bytes as values: plausible ones most of the time, extreme and
// non-finite ones (or raw bit patterns) now and then.
#pragma once

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>

namespace covor::fuzz {

class FuzzInput {
 public:
  FuzzInput(const std::uint8_t* data, std::size_t size) : p_(data), n_(size) {}
  bool done() const { return i_ >= n_; }
  std::uint8_t u8() { return i_ < n_ ? p_[i_++] : 0; }
  std::uint32_t u32() {
    std::uint32_t v = 0;
    for (int k = 0; k < 4; ++k) v = (v << 8) | u8();
    return v;
  }
  /// In [0, 1].
  double unit() { return static_cast<double>((u8() << 8) | u8()) / 65535.0; }
  double rawDouble() {
    std::uint64_t bits = 0;
    for (int k = 0; k < 8; ++k) bits = (bits << 8) | u8();
    double d;
    std::memcpy(&d, &bits, sizeof d);
    return d;
  }
  /// `normal` for most bytes, else an extreme or non-finite value.
  double pick(double normal) {
    const std::uint8_t b = u8();
    if (b < 232) return normal;
    constexpr double kInf = std::numeric_limits<double>::infinity();
    switch (b - 232) {
      case 0: return std::numeric_limits<double>::quiet_NaN();
      case 1: return kInf;
      case 2: return -kInf;
      case 3: return 0.0;
      case 4: return -0.0;
      case 5: return std::numeric_limits<double>::denorm_min();
      case 6: return 1e-300;
      case 7: return 1e300;
      case 8: return -1e300;
      case 9: return std::numeric_limits<double>::max();
      case 10: return std::numeric_limits<double>::lowest();
      case 11: return 1e15;
      case 12: return -1e15;
      case 13: return 1e10;
      case 14: return -1.0;
      case 15: return 700.0;
      case 16: return -700.0;
      case 17: return normal * 1e6;
      case 18: return normal * 1e-6;
      case 19: return -normal;
      case 20: return normal + 1e-12;
      default: return rawDouble();
    }
  }

 private:
  const std::uint8_t* p_;
  std::size_t n_;
  std::size_t i_ = 0;
};

}  // namespace covor::fuzz
