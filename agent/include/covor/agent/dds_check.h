// Whether Cyclone DDS takes each configuration that a start opens a DDS domain
// with (`covor-agent --check`): the domain is created and deleted again, on
// this host, as the start would create it, and what Cyclone logs meanwhile is
// what it says of the configuration. Cyclone's log sink is the process's:
// the caller opens the domain and collects its messages (DdsTrialFn), so that
// the lines can be tested without DDS.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "covor/agent/agent_config.h"
#include "covor/agent/credential_dates.h"

namespace covor::agent {

/// One domain opened and deleted: whether it opened, and Cyclone's error and
/// warning messages meanwhile.
struct DdsTrial {
  bool opened = false;
  std::vector<std::string> messages;
};
using DdsTrialFn = std::function<DdsTrial(std::uint32_t domain_id, const std::string& xml)>;

/// What `attempt` returns (whether it opened), and what Cyclone logs while it
/// runs, one message each: the body of a trial. It holds Cyclone's
/// process-wide log sink (a DdsLogRoute) meanwhile, so it is for where no
/// other route is in place: --check before its probe, and tests.
DdsTrial collectDdsMessages(const std::function<bool()>& attempt);

/// "dds:" lines, one per configuration (each once, by the first domain that
/// takes it). start_fails: Cyclone refuses one (net::cycloneConfigRefusal),
/// so that every start fails (exit 2). A domain that does not open for
/// another reason (an interface that is not there) is said, but may open
/// later on this host: a start then fails with exit 1 and systemd restarts it.
struct DdsCheck {
  std::string text;
  bool start_fails = false;
};
DdsCheck checkDdsDomains(const AgentConfig& c, const DdsTrialFn& trial);

/// A secured participant created and deleted on the swarm's domain, as the
/// security plugins take or refuse the configuration's credentials (the
/// certificate against the identity CA and the CRL, the key, the
/// permissions and governance against the permissions CA, the subject and
/// the domain in the permissions, their validity now).
using SecureTrialFn = std::function<DdsTrial(std::uint32_t domain_id, const net::SecurityFiles& security)>;

/// The "security:" line of a secured swarm (empty when it is not secured):
/// what the plugins say of the credentials. Not tried while a systemd
/// credential is missing (--check runs outside the service). start_fails:
/// they are refused, so that every start fails until they are replaced (or,
/// for credentials not yet valid, until the clock is right).
DdsCheck checkDdsSecurity(const AgentConfig& c, const SecureTrialFn& trial);

/// The "security:" line on how long the credentials stay valid at `now_s`
/// [s since the epoch]: the identity certificate, the two CAs, the
/// permissions' <validity> and the CRL's next update, the earliest end
/// first (credential_dates.h). Within `warn_days` of it, or past it, or
/// before a start of validity (a clock that is not set yet), it says so.
/// Empty when the swarm is not secured or a systemd credential is missing.
std::string credentialValidity(const AgentConfig& c, std::int64_t now_s, int warn_days = kCredentialWarnDays);

}  // namespace covor::agent
