// The odometry's current segment, kept beside the journal so that a restart
// can continue it when the VO went on running (docs/external_odometry.md,
// "A restart"): `<output_dir>/odometry_segment.json`.
#pragma once

#include <optional>
#include <string>

#include "covor/vo/external_odometry.h"

namespace covor::agent {

/// The file's content: the segment and the mission's epoch.
std::string segmentJson(const vo::SegmentState& s, double epoch_unix);

/// The segment kept in `path` for the mission of `epoch_unix`, or nullopt and
/// `why`: "none kept", "of another mission", or "unreadable: ..." (not JSON,
/// a key missing, or no plausible pose: vo::plausibleSegment). Never throws.
std::optional<vo::SegmentState> readSegment(const std::string& path, double epoch_unix, std::string& why);

}  // namespace covor::agent
