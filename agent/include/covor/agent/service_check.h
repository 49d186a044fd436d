// What covor-agent.service's sandbox lets the agent reach, for `covor-agent
// --check` on the unit's configuration. The unit (config/covor-agent.service.in)
// runs the agent as a dynamic user (DynamicUser=yes: no file's owner, in no
// group but its own and SupplementaryGroups), hides the home directories
// (ProtectHome=yes), gives it a /tmp of its own (PrivateTmp=yes) and makes the
// whole file system read-only (ProtectSystem=strict) but its StateDirectory.
// A file that a start by hand reads (as root, or as its owner) may therefore
// be out of the service's reach: this says which, and why, before a start
// under systemd fails on it. It reads file modes (stat), nothing else.
#pragma once

#include <string>
#include <vector>

#include "covor/agent/agent_config.h"

namespace covor::agent {

/// The unit's sandbox, as config/covor-agent.service.in sets it.
struct ServiceSandbox {
  std::vector<std::string> hidden = {"/home", "/root", "/run/user"};  ///< ProtectHome=yes
  std::vector<std::string> private_tmp = {"/tmp", "/var/tmp"};        ///< PrivateTmp=yes
  std::string state_dir = "/var/lib/covor";                           ///< StateDirectory=covor: all it may write
  std::vector<std::string> groups = {"dialout", "video"};             ///< SupplementaryGroups=
  std::string working_dir = "/";  ///< systemd's default WorkingDirectory: where relative paths start
};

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

}  // namespace covor::agent
