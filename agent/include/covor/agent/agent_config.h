// covor-agent configuration (JSON), validated at start; errors name the key
// path. Samples: config/swarm_sim_agent.json, config/rover.json.
#pragma once

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "covor/agent/scenario.h"
#include "covor/config/json_config.h"
#include "covor/fusion/solver.h"
#include "covor/net/dds.h"
#include "covor/net/ros_odometry.h"
#include "covor/ranging/pipe_source.h"
#include "covor/ranging/serial_source.h"
#include "covor/vo/camera.h"
#include "covor/vo/external_odometry.h"

namespace covor::agent {

struct AgentConfig {
  fusion::AgentId agent_id = 1;
  std::uint32_t domain_id = 0;
  /// Cyclone's configuration (XML, or file:///path.xml); empty = dds_network, or the loopback default.
  std::string dds_config;
  /// Cyclone configuration layered over the one above (an XML fragment
  /// `<CycloneDDS><Domain id="any">...</Domain></CycloneDDS>`; its settings
  /// win): tracing, socket buffers, or a loss drill (docs/messages.md).
  std::string dds_config_extra;
  /// The robot's network ("dds_network": interface, peers or multicast); none = loopback only.
  std::optional<net::NetworkConfig> dds_network;
  int dds_participants = 20;  ///< MaxAutoParticipantIndex of the default configuration
  bool dds_multicast = false;  ///< loopback multicast (only where lo has multicast enabled)
  /// DDS Security credentials ("dds_security"; docs/security.md); none = an open swarm.
  net::SecurityFiles dds_security;
  /// Files of dds_security under /run/credentials/ that were not there when
  /// the configuration was read: systemd credentials (LoadCredential=), which
  /// exist only inside the service that loads them. --check says so; a start
  /// without them is refused (missingCredential).
  struct Credential {
    std::string key;   ///< the key path, e.g. "agent.json:/dds_security/private_key"
    std::string file;  ///< /run/credentials/<unit>/<name>
  };
  std::vector<Credential> systemd_credentials;
  std::string output_dir = "out/agent";
  double rate = 1.0;         ///< swarm time per wall time
  double epoch_unix = 0.0;   ///< wall time [s since 1970] of swarm time 0; 0 = at start
  double output_period_s = 2.0;
  double status_period_s = 2.0;
  /// A peer that has sent nothing for this long [wall s] is reported out of
  /// reach (logged, status.json "peers"); more than status_period_s.
  double peer_silence_s = 10.0;
  double flush_period_s = 0.3;  ///< how often batched DDS writes are sent
  /// The radio's rate [kbit/s] for a narrow radio: the own samples go out at
  /// net::kRadioShare of it, the rest wait in order (net/radio_budget.h,
  /// docs/messages.md "Outages"); 0 = no budget.
  double radio_kbit_s = 0.0;
  /// DDS's sparse timing (net::narrowRadioConfig: heartbeats every 4 s, NACKs
  /// after 1 s, repeated acknowledgements held 2 s) instead of Cyclone's LAN
  /// timing: for a narrow radio, and for a large swarm, where every reader's
  /// acknowledgements to every writer outweigh the samples (docs/bandwidth.md).
  /// "dds_timing": "lan" or "sparse"; by default sparse exactly when
  /// radio_kbit_s is set.
  bool sparse_dds_timing = false;
  /// A peer's swarm clock further than this from ours [swarm s] is warned of
  /// (status.json "clocks"; docs/clocks.md): 0.02 s is 0.2 m at 10 m/s.
  double max_clock_offset_s = 0.02;
  /// The solve after the last sample: "canonical" (FusionSolver::solveCanonical:
  /// bit-identical across replicas with the same measurements, whatever order
  /// they arrived in) or "warm" (from the incremental estimate; cheaper, and
  /// after another delivery order possibly a neighbouring optimum).
  std::string final_solve = "canonical";
  /// After the own sources end, the agent waits for its peers to be
  /// complete: it leaves once nothing has progressed for linger_s (no peer
  /// measurement taken, no peer newly done or complete, no repair asked of
  /// it), or linger_max_s after its sources ended while the swarm still
  /// progresses (agent/linger.h).
  double linger_s = 30.0;
  double linger_max_s = 600.0;
  /// The measurement journal (agent/journal.h, docs/journal.md): what the
  /// graph accepted, kept on disk so that a restart loses nothing.
  struct Journal {
    bool enabled = true;
    std::string path;            ///< empty: <output_dir>/journal.covor (after --out)
    double sync_period_s = 1.0;  ///< fdatasync at most this often (written every fusion cycle)
    double retry_period_s = 1.0; ///< after a failed write (a full disk), try again this often
    double max_pending_mb = 16;  ///< held in memory while writes fail; beyond, counted as lost
    /// Journals of earlier missions kept beside it (a new mission sets the
    /// last one aside as <path>.epoch-<epoch>); the oldest beyond are removed.
    int keep_missions = 10;
  } journal;
  /// The fused pose for the robot's own consumers (docs/pose_output.md):
  /// geometry_msgs/msg/PoseWithCovarianceStamped in ROS 2's DDS mapping.
  struct PoseOutput {
    bool enabled = false;
    std::uint32_t domain_id = 0;   ///< default: the swarm's domain_id
    std::string topic;             ///< ROS 2 name; default "/covor/agent_<id>/pose"
    std::string frame_id = "covor_g";
    double covariance_period_s = 1.0;  ///< the covariance is recomputed at most this often
    /// Cyclone configuration of its participant (XML or file:// URI, e.g. the
    /// CYCLONEDDS_URI the consumers use); empty: the swarm's. On the swarm's
    /// domain the swarm's configuration holds whatever this says.
    std::string dds_config;
  } pose_output;

  /// The odometry frame's transform into G on ROS 2's /tf, as map -> odom
  /// (docs/external_odometry.md, "The transform"): with "ros2" odometry of a
  /// metric VO or VIO only (a monocular VO's frame has a scale that a
  /// transform cannot carry).
  struct TfOutput {
    bool enabled = false;
    std::uint32_t domain_id = 0;           ///< default: pose_output's when it is on, else the swarm's
    std::string parent_frame = "covor_g";  ///< header.frame_id
    std::string child_frame;               ///< default: the odometry messages' frame_id
    double period_s = 0.05;                ///< at most this often
    std::string dds_config;                ///< its participant's (another domain only)
  } tf_output;

  /// The settings in effect as the file gave them, defaults included
  /// (parseAgentConfig's EffectiveConfig): the start writes them, with the
  /// epoch, rate and output directory it runs with, as <output_dir>/config.json.
  std::shared_ptr<const config::Json> effective;

  // Swarm description: from the scenario (simulation), or explicit (rover).
  bool use_scenario = true;
  std::string gt_path, times_path;
  /// The ground truth as the configuration read it (with scenario.vo_poses):
  /// the start builds the scenario from these, not from the files again.
  std::shared_ptr<const vo::Trajectory> scenario_gt;
  ScenarioConfig scenario;
  std::vector<fusion::AgentSetup> agents;  ///< explicit swarm
  std::vector<fusion::Anchor> anchors;

  std::string odometry_source = "simulated";  ///< simulated | trajectory | images | video | camera | ros2
  std::string trajectory_path;                ///< for "trajectory": KITTI/TUM VO poses of this agent
  std::shared_ptr<const vo::Trajectory> trajectory_poses;  ///< those poses, as the configuration read them
  std::string images_kitti;                   ///< for "images": a KITTI odometry folder (built-in VO)
  bool images_stereo = false;
  std::string video_path;                     ///< for "video": a video file (built-in VO)
  vo::LiveCameraConfig camera;                ///< for "camera": the device (built-in VO)
  vo::CameraCalibration calibration;          ///< for "video" and "camera"
  /// For "ros2": another VO or VIO's poses on a ROS 2 topic (docs/external_odometry.md).
  struct Ros2Odometry {
    std::string topic;                          ///< absolute ROS 2 name
    std::string type = "nav_msgs/msg/Odometry";  ///< or geometry_msgs/msg/PoseStamped, ...PoseWithCovarianceStamped
    std::uint32_t domain_id = 0;                ///< default: the swarm's domain_id
    std::string dds_config;                     ///< its participant's (another domain only)
    bool stamp_on_arrival = false;              ///< "stamp": "arrival" instead of "header"
    double latency_s = 0.0;                     ///< with "arrival": subtracted from the arrival time
    /// Where its publisher must run: "this" (this host), "any", or a host
    /// name or machine id (a VO on another computer of the robot). Others'
    /// poses are rejected (other_host): another robot's VO on a shared domain.
    std::string publisher_host = "this";
    vo::ExternalOdometryConfig odometry;        ///< keyframes, noise, segments
  } ros2;
  std::string ranging_source = "simulated";   ///< simulated | csv | serial | pipe | none
  std::string csv_path;
  ranging::SerialSourceConfig serial;
  ranging::PipeSourceConfig pipe;  ///< "pipe": another program's rows (docs/uwb_serial.md, "A range pipe")
  /// "ranging/nlos": a device range's weight from its power fields (serial, csv).
  ranging::NlosWeighting nlos;

  fusion::GraphConfig graph;
  fusion::SolverConfig solver;
};

/// Parses and validates; throws config::ConfigError naming the key path.
/// With `effective`, notes there every setting taken, at its key path with
/// its value, defaults included (docs/configuration.md; covor-agent
/// --print-config): a file of it parses to the same configuration.
AgentConfig parseAgentConfig(const std::string& file, config::EffectiveConfig* effective = nullptr);

/// The fusion's settings in effect ("fusion": graph and solver, defaults
/// included) as canonical JSON: part of the swarm fingerprint.
std::string fusionSettings(const AgentConfig& c);

/// What a configuration sets up, in a few lines (covor-agent --check).
std::string describe(const AgentConfig& c);
/// The swarm participant's Cyclone configuration: dds_config, or dds_network,
/// or the loopback default; then DDS's sparse timing if it is on, then
/// dds_config_extra (Cyclone merges the comma-separated list, later ones winning).
std::string ddsXml(const AgentConfig& c);
/// A DDS domain that a start opens, and the Cyclone configuration it opens it
/// with: the swarm's (ddsXml), then those of the pose output, the transforms
/// and the odometry topic when they are on (their own dds_config, or the
/// swarm's).
struct DdsDomain {
  std::string key;  ///< the key path of the configuration ("/dds_config" for the swarm's)
  std::string who;  ///< "the swarm's", "the pose output's" …
  std::uint32_t domain_id = 0;
  std::string xml;
};
std::vector<DdsDomain> ddsDomains(const AgentConfig& c);
/// The XML texts of a Cyclone configuration list (net::cycloneConfigParts),
/// its files read (up to 4 MiB each; one that cannot be read is left out: the
/// configuration's load has refused it already).
std::vector<std::string> cycloneTexts(const std::string& list);
/// What a Cyclone trace file (net::cycloneTraceFile) asks of the file
/// system, which Cyclone opens for writing when the domain is created (it
/// fails to open when it cannot): the file itself when it is there (written
/// over), else its directory (a file created in it). A name whose last part
/// holds variables that Cyclone expands (cyclonedds.${CYCLONEDDS_PID}.log)
/// is a new file each time: its directory. nullopt for "stdout" and
/// "stderr", and for a directory whose name holds variables (not judged).
struct TraceTarget {
  std::string path;
  bool directory = false;  ///< path is the directory the file is created in
};
std::optional<TraceTarget> traceTarget(const std::string& trace);
/// How often the swarm participant announces itself (SPDP) [s], as ddsXml
/// sets it: dds_network's announce_period_s, else 30 s on a narrow radio,
/// else 5 s (net::kAnnouncePeriodS); 0 with
/// a whole dds_config, which says for itself (dds_config_extra may override
/// any of them).
double announcePeriod(const AgentConfig& c);
/// The host that a "ros2" odometry's publisher must run on (publisher_host:
/// "this" is this host's name and machine id, from /etc/machine-id; a value of
/// 32 hex digits is a machine id, any other a host name; "any": none).
/// `machine_id_file` is where this host's machine id is read from.
net::RequiredHost requiredPublisherHost(const AgentConfig::Ros2Odometry& rc,
                                        const std::string& machine_id_file = "/etc/machine-id");
/// A pose of the "ros2" odometry as ExternalOdometry takes it: stamped `t`
/// and taken at `t_received` on the caller's clock, from its publisher, which
/// runs on `host` (nullopt: not known yet) and must run on `required` (a
/// publisher that does not say where it runs, or says only what cannot be
/// compared with `required`, is taken).
vo::PoseReading ros2Reading(const net::RosPose& m, double t, double t_received,
                            const std::optional<net::PublisherHost>& host, const net::RequiredHost& required);
/// Where the journal is (journal/path, or <output_dir>/journal.covor).
std::string journalPath(const AgentConfig& c);
/// Whether `path` names a systemd credential (/run/credentials/<unit>/<name>);
/// the unit's name when it does.
std::optional<std::string> credentialUnit(const std::string& path);
/// The first systemd credential of the configuration that is not there now
/// (outside its service); nullptr when every one is there.
const AgentConfig::Credential* absentCredential(const AgentConfig& c);
/// The configuration error that a start throws for absentCredential, naming
/// the key. None when every one is there.
std::optional<config::ConfigError> missingCredential(const AgentConfig& c);
/// The scenario's ground truth: as the configuration read it, or read from
/// gt_path and times_path (a configuration made in code). Throws
/// std::runtime_error when that read fails.
std::shared_ptr<const vo::Trajectory> scenarioTruth(const AgentConfig& c);
/// The odometry source "trajectory"'s poses, the same way (trajectory_poses,
/// or trajectory_path read).
std::shared_ptr<const vo::Trajectory> odometryTrajectory(const AgentConfig& c);
/// The swarm's set-up as an agent derives it from its configuration: the
/// configuration's agents and anchors, or, with a simulated scenario, the
/// scenario's (and the scenario, whose events are the simulated sources and
/// hold the ground truth). The daemon, `--check` and `covor-journal` take it
/// from here, so that they agree on it (and on the journal's fingerprint).
/// Throws std::runtime_error when the scenario's ground truth cannot be read.
struct SwarmLayout {
  std::vector<fusion::AgentSetup> setups;
  std::vector<fusion::Anchor> anchors;
  std::optional<Scenario> scenario;  ///< when use_scenario
  std::shared_ptr<const vo::Trajectory> truth;  ///< the scenario's ground truth (scenarioTruth)
};
SwarmLayout swarmLayout(const AgentConfig& c);
/// The lock that one agent at a time holds on its output directory.
std::string outputLockPath(const AgentConfig& c);
/// What determines an agent's measurements beyond the swarm's set-up (its
/// sources, the scenario): part of the journal's fingerprint. A live camera's
/// device name is not (USB cameras re-enumerate: /dev/video0 after one boot
/// is /dev/video2 after the next).
std::string journalDataTag(const AgentConfig& c);

/// The simulated VO's noise from a "vo" object (keys sigma_rot [3], sigma_trans_frac,
/// sigma_log_scale, sigma_log_scale_stereo; see docs/vo_model.md); absent keys keep `base`.
/// Throws config::ConfigError naming the key path.
vo::SimulatedVoConfig parseVoNoise(const config::Node& n, vo::SimulatedVoConfig base);

}  // namespace covor::agent
