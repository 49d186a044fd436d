// The ranges of a solved graph, for a person and for tools
// (fusion/range_residuals.h): a table per link, the same as JSON, and every
// range as CSV. covor-journal solve and covor-replay write them.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "covor/fusion/range_residuals.h"

namespace covor::agent {

/// "agents 1-2" or "agent 1, anchor 0".
std::string linkName(const fusion::LinkResiduals& l);
/// One line per link, with a header: ranges, gated, the innovations' mean,
/// standard deviation and median, the estimated bias, the normalised RMS.
std::string linkTable(const std::vector<fusion::LinkResiduals>& links);
/// [{"link", "kind": "agent"|"anchor", "a", "b", "ranges", "gated", "mean_m",
/// "std_m", "median_m", "bias_m", "rms_normalised"}, ...]
nlohmann::json linkJson(const std::vector<fusion::LinkResiduals>& links);
/// The CSV text: t,kind,a,b,range,predicted,bias,sigma,innovation,normalised,gated
/// (kind "agent" or "anchor", as in the range log of docs/uwb_serial.md).
std::string rangeCsv(const std::vector<fusion::RangeResidual>& residuals);

}  // namespace covor::agent
