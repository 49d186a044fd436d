#include "covor/agent/range_report.h"

#include <spdlog/fmt/fmt.h>

namespace covor::agent {
namespace {
// "agent" or "anchor": the kind of a range, as the range log (docs/uwb_serial.md) names it.
const char* kindName(fusion::FactorKind k) { return k == fusion::FactorKind::kAnchorRange ? "anchor" : "agent"; }
}  // namespace

std::string linkName(const fusion::LinkResiduals& l) {
  return l.kind == fusion::FactorKind::kAnchorRange ? fmt::format("agent {}, anchor {}", l.a, l.b)
                                                    : fmt::format("agents {}-{}", l.a, l.b);
}

std::string linkTable(const std::vector<fusion::LinkResiduals>& links) {
  std::string s = fmt::format("{:<20} {:>7} {:>6} {:>9} {:>8} {:>10} {:>9} {:>14}\n", "link", "ranges", "gated",
                              "mean [m]", "std [m]", "median [m]", "bias [m]", "RMS normalised");
  for (const auto& l : links)
    s += fmt::format("{:<20} {:>7} {:>6} {:>+9.3f} {:>8.3f} {:>+10.3f} {:>+9.3f} {:>14.2f}\n", linkName(l), l.ranges,
                     l.gated, l.mean, l.std_dev, l.median, l.bias, l.rms_normalised);
  return s;
}

nlohmann::json linkJson(const std::vector<fusion::LinkResiduals>& links) {
  nlohmann::json j = nlohmann::json::array();
  for (const auto& l : links)
    j.push_back({{"link", linkName(l)},
                 {"kind", kindName(l.kind)},
                 {"a", l.a},
                 {"b", l.b},
                 {"ranges", l.ranges},
                 {"gated", l.gated},
                 {"mean_m", l.mean},
                 {"std_m", l.std_dev},
                 {"median_m", l.median},
                 {"bias_m", l.bias},
                 {"rms_normalised", l.rms_normalised}});
  return j;
}

std::string rangeCsv(const std::vector<fusion::RangeResidual>& residuals) {
  std::string s = "t,kind,a,b,range,predicted,bias,sigma,innovation,normalised,gated\n";
  for (const auto& r : residuals)
    s += fmt::format("{:.6f},{},{},{},{:.4f},{:.4f},{:.4f},{:.4f},{:+.4f},{:+.3f},{}\n", r.t,
                     kindName(r.kind), r.a, r.b, r.Z, r.predicted,
                     r.bias, r.sigma, r.innovation(), r.normalised(), r.gated ? 1 : 0);
  return s;
}

}  // namespace covor::agent
