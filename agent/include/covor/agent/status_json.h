// The sections of a daemon's status.json (docs/deployment.md, README "What it
// does"), each a pure function of what it reports: the daemon gathers the
// pieces under their locks and writes the file, tests call these directly.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "covor/agent/replica.h"
#include "covor/agent/swarm_link.h"
#include "covor/fusion/solver.h"
#include "covor/fusion/swarm_graph.h"
#include "covor/ranging/range_source.h"
#include "covor/vo/external_odometry.h"

namespace covor::vo {
struct LiveCameraStats;
}

namespace covor::agent {

struct AgentConfig;
class JournalWriter;
struct JournalLoad;

/// {"<agent>": keyframes held, ...}
nlohmann::json keyframesJson(const fusion::SwarmGraph& g);
/// {"keyframes", "inter_ranges", "anchor_ranges", "duplicates", "gated",
/// "pending", "rejected": {"<reason>": n, ...}}: only the reasons that
/// rejected something are named.
nlohmann::json countersJson(const fusion::SwarmGraph& g);
/// {"<peer>": ...}: what the replica holds of each peer (its statuses), how it
/// is heard (a peer never heard from appears too), and what its hello said.
nlohmann::json peersJson(const Replica& rep, const LinkLedger::Snapshot& traffic);
/// {"scale_observed": {"<agent>": bool}, "updates", "solves", ...}
nlohmann::json fusionJson(const fusion::FusionSolver& solver, const FusionTally& tally,
                          const fusion::SwarmGraph& g);

/// What the journal holds and did (status.json "journal").
struct JournalReport {
  std::size_t restored = 0;           ///< measurements it held at the start
  std::size_t restored_statuses = 0;  ///< and done peers' statuses
  Replica::Restored restore;          ///< how the start solved them
};
nlohmann::json journalJson(const JournalWriter& w, const JournalLoad& load, const JournalReport& r);

/// "uwb": the decoder's counts, the ranges weighted down as likely NLOS, and
/// for a serial device its connection.
nlohmann::json uwbJson(const AgentConfig& cfg, const ranging::SourceStats& s, std::uint64_t likely_nlos);
/// "camera": a live camera's frames, drops and failures.
nlohmann::json cameraJson(const AgentConfig& cfg, const vo::LiveCameraStats& s, std::uint64_t dropped,
                          int tracking_losses);

/// What the odometry thread saw of a ROS 2 topic.
struct RosOdometryStats {
  vo::ExternalOdometryStats ext;
  std::uint64_t messages = 0;
  std::uint32_t publishers = 0;
  std::uint32_t refused_publishers = 0;  ///< matches DDS refused for a QoS (net::RefusedPublisher)
  std::uint64_t lost = 0;
  std::optional<double> last_pose_t;  ///< swarm time when the last pose was taken
};
/// "odometry" of the "ros2" source; `now` is the swarm time (for the last pose's age).
nlohmann::json rosOdometryJson(const AgentConfig& cfg, const RosOdometryStats& s, const std::string& dds_topic,
                               double now);

/// "clocks": each peer's clock against ours (docs/clocks.md). A peer is
/// beyond the limit only when certainly so (net::ClockEstimate::beyond).
nlohmann::json clocksJson(const LinkLedger::Snapshot& traffic, double max_clock_offset_s);
/// "traffic", "radio", "malformed_messages", "repair_requests_new" and
/// "foreign_id_samples", as one object to merge into the status.
nlohmann::json trafficJson(const LinkLedger::Snapshot& traffic);

}  // namespace covor::agent
