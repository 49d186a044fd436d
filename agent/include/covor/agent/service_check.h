// What covor-agent.service's sandbox lets the agent reach, for `covor-agent
// --check` on the unit's configuration. The unit as shipped
// (config/covor-agent.service.in) runs the agent as a dynamic user
// (DynamicUser=yes: no file's owner, in no group but its own and
// SupplementaryGroups), hides the home directories (ProtectHome=yes), gives it
// a /tmp of its own (PrivateTmp=yes) and makes the whole file system
// read-only (ProtectSystem=strict) but its StateDirectory. Drop-ins may change
// any of that (ReadWritePaths=, User=, LoadCredential= …): the sandbox is
// taken from the unit as systemd loads it (service_unit.h). A file that a
// start by hand reads (as root, or as its owner) may be out of the service's
// reach: this says which, and why, before a start under systemd fails on it.
// It reads file modes (stat), nothing else.
#pragma once

#include <sys/types.h>

#include <optional>
#include <string>
#include <vector>

#include "covor/agent/agent_config.h"
#include "covor/agent/service_unit.h"

namespace covor::agent {

/// The unit's sandbox: its file system rules, the user it runs as, its
/// credentials.
struct ServiceSandbox {
  enum class Access {
    kHidden,      ///< not there for the service (ProtectHome=yes, InaccessiblePaths=)
    kTmpfs,       ///< an empty tmpfs over it (ProtectHome=tmpfs, TemporaryFileSystem=): hidden but for binds
    kPrivateTmp,  ///< the service's own, empty at its start (PrivateTmp=yes)
    kReadOnly,    ///< ProtectSystem=, ProtectHome=read-only, ReadOnlyPaths=
    kWritable,    ///< ReadWritePaths=, the API file systems: as the file modes allow
    kOwn,         ///< StateDirectory= and the like: made the service user's own by systemd
  };
  struct Rule {
    std::string path;
    Access access;
    std::string why;  ///< the setting, e.g. "ProtectHome=yes" or "ReadWritePaths= in <file>"
  };
  /// Hidden and private rules hold for everything below them; of the others,
  /// the deepest over a path decides (an own directory before another rule
  /// on the same path).
  std::vector<Rule> rules = {{"/", Access::kReadOnly, "ProtectSystem=strict"},
                             {"/dev", Access::kWritable, "an API file system"},
                             {"/proc", Access::kWritable, "an API file system"},
                             {"/sys", Access::kWritable, "an API file system"},
                             {"/home", Access::kHidden, "ProtectHome=yes"},
                             {"/root", Access::kHidden, "ProtectHome=yes"},
                             {"/run/user", Access::kHidden, "ProtectHome=yes"},
                             {"/tmp", Access::kPrivateTmp, "PrivateTmp=yes"},
                             {"/var/tmp", Access::kPrivateTmp, "PrivateTmp=yes"},
                             {"/var/lib/covor", Access::kOwn, "StateDirectory=covor"}};

  /// BindPaths= and BindReadOnlyPaths=: `source` on the host is what the
  /// service sees at `dest`, through a tmpfs over it but not through an
  /// inaccessible path.
  struct Bind {
    std::string source, dest;
    bool read_only = false;
    std::string why;  ///< "BindPaths= in <file>"
  };
  std::vector<Bind> binds;

  /// Whom it runs as.
  enum class User { kDynamic, kStatic, kRoot };
  User user = User::kDynamic;
  std::string user_name;  ///< kStatic: the user's name
  uid_t uid = 0;          ///< kStatic
  gid_t gid = 0;          ///< kStatic: the primary group
  std::vector<std::string> groups = {"dialout", "video"};  ///< SupplementaryGroups= (and kStatic's own)
  std::string working_dir = "/";  ///< WorkingDirectory=: where relative paths start
  bool private_devices = false;   ///< PrivateDevices=yes: no physical device in /dev
  /// Device access by the unit's cgroup: restricted when DevicePolicy= is
  /// strict or closed, or auto with any DeviceAllow= entry (ProtectClock=yes
  /// implies "char-rtc r"). A restricted device is then open to the service
  /// only by an entry of its path or of its driver's group in /proc/devices
  /// (char-ttyACM), or, but under strict, as one of the pseudo devices.
  struct DeviceEntry {
    std::string spec;   ///< a path, or char-GROUP / block-GROUP
    std::string perms;  ///< of r, w, m
    std::string why;    ///< "DeviceAllow= in <file>", "ProtectClock=yes"
  };
  std::vector<DeviceEntry> device_allow;
  std::string device_policy = "auto";

  /// A credential the unit hands over (LoadCredential=, SetCredential= …).
  struct Credential {
    std::string id;
    std::string setting;  ///< LoadCredential, LoadCredentialEncrypted, SetCredential, SetCredentialEncrypted
    std::string source;   ///< Load*: the path or name it is loaded from (the id when none is given)
    std::string file;     ///< the unit file that sets it
  };
  /// RestrictAddressFamilies=: the socket families the service may open
  /// (nullopt: any), and where that was set.
  std::optional<std::vector<std::string>> address_families;
  std::string address_families_file;
  bool restrict_realtime = false;  ///< RestrictRealtime=yes
  std::string unit = "covor-agent.service";
  std::vector<Credential> credentials;
  std::vector<std::string> imported;  ///< ImportCredential= globs
  /// Settings that change what the service sees but that this check does not
  /// follow (BindPaths=, RootDirectory= …): "<setting> in <file>".
  std::vector<std::string> not_judged;
  /// What fails every start of the unit, whatever the configuration (a User=
  /// that does not exist, an EnvironmentFile= that is missing): one line each.
  std::vector<std::string> problems;
  /// What the unit leaves to the manager, so that the check cannot know it
  /// (a variable in ExecStart= that the unit does not set): one line each.
  std::vector<std::string> notes;
};

/// The sandbox of `unit`, with the user and groups looked up in this host's
/// user database. What DynamicUser=yes implies (ProtectSystem=strict,
/// ProtectHome=read-only unless stricter, PrivateTmp=yes) is applied; an
/// ExecStart= with "+" runs without any of it, one with "!" as root.
ServiceSandbox sandboxOf(const ServiceUnit& unit);

/// The configuration that the unit's ExecStart= gives covor-agent (--config
/// or -c), absolute; nullopt when it names none.
std::optional<std::string> unitConfigPath(const ServiceUnit& unit);

/// One path that the agent uses.
struct ServicePath {
  enum class Need { kRead, kReadWrite, kWriteDir };
  std::string what;  ///< the configuration's key path, or "configuration"
  std::string path;
  Need need = Need::kRead;
};

/// The paths that a start of this configuration reads or writes: the
/// configuration file, the recorded inputs, Cyclone configurations given as
/// file:// URIs, DDS Security files (not the systemd credentials: the service
/// is handed those), the UWB device and a camera device (read and written),
/// the output directory and the journal's.
std::vector<ServicePath> servicePaths(const AgentConfig& c, const std::string& config_path);

/// What the sandbox keeps out of reach, one line each: "<what> <path>: <why>".
/// A relative path is the service's from working_dir: named when that is not
/// the file this process sees. Paths that do not exist are left to the other
/// checks.
std::vector<std::string> serviceProblems(const std::vector<ServicePath>& paths, const ServiceSandbox& box = {});

/// What the unit keeps from the configuration's Cyclone DDS set-ups (the
/// swarm's, and the pose output's, transforms' and odometry topic's): raw
/// Ethernet (raweth) without AF_PACKET among RestrictAddressFamilies=, a
/// real-time scheduling class under RestrictRealtime=yes. One line each,
/// "<key path>: <why>".
std::vector<std::string> ddsProblems(const AgentConfig& c, const ServiceSandbox& box);

/// How the unit hands over each systemd credential that the configuration
/// names (AgentConfig::systemd_credentials), one line each, and whether that
/// fails the start.
struct CredentialCheck {
  std::string text;
  bool start_fails = false;
};
std::vector<CredentialCheck> credentialChecks(const std::vector<AgentConfig::Credential>& named,
                                              const ServiceSandbox& box,
                                              const std::vector<std::string>& credstores = {
                                                  "/etc/credstore", "/run/credstore", "/usr/lib/credstore"});

/// Where --check looks for the unit, and what it was built to run.
struct ServiceSetup {
  std::string name = "covor-agent.service";
  std::vector<std::string> unit_path;  ///< systemd's load path (systemUnitPath())
  std::string installed_unit;          ///< where `cmake --install` puts the unit
  std::string installed_config;        ///< the configuration that unit runs as shipped
  std::vector<std::string> credstores = {"/etc/credstore", "/run/credstore", "/usr/lib/credstore"};
};

/// --check's "service:" lines for the configuration `config_path`, when it is
/// the one the unit runs (its ExecStart= --config, or installed_config when
/// the unit is not on the load path): which files make the unit, what its
/// sandbox keeps out of reach (serviceProblems), how it hands over the
/// credentials the configuration names (credentialChecks), and the settings
/// not followed. Empty for another configuration. start_fails: no start of
/// the unit can work (a credential it does not hand over, a User= that does
/// not exist, the unit masked).
struct ServiceReport {
  std::string text;
  bool start_fails = false;
};
ServiceReport serviceReport(const AgentConfig& c, const std::string& config_path, const ServiceSetup& setup);

}  // namespace covor::agent
