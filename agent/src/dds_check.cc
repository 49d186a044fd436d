#include "covor/agent/dds_check.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <optional>
#include <sstream>

#include <spdlog/logger.h>
#include <spdlog/sinks/ostream_sink.h>

#include "covor/agent/credential_dates.h"
#include "covor/agent/dds_log.h"
#include "covor/net/cyclone_config.h"

namespace covor::agent {

namespace {
// Cyclone's messages in one line, without the full stops some end with.
std::string joined(const std::vector<std::string>& messages) {
  std::string said;
  for (std::string m : messages) {
    while (!m.empty() && (m.back() == '.' || m.back() == ' ')) m.pop_back();
    if (m.empty()) continue;
    said += (said.empty() ? "" : "; ") + m;
  }
  return said;
}
}  // namespace

DdsTrial collectDdsMessages(const std::function<bool()>& attempt) {
  std::ostringstream said;
  auto sink = std::make_shared<spdlog::sinks::ostream_sink_mt>(said);
  sink->set_pattern("%v");
  DdsTrial t;
  {
    const DdsLogRoute route(std::make_shared<spdlog::logger>("dds", sink), 0.0);
    t.opened = attempt();
  }
  std::istringstream lines(said.str());
  for (std::string l; std::getline(lines, l);)
    if (!l.empty()) t.messages.push_back(l);
  return t;
}

DdsCheck checkDdsDomains(const AgentConfig& c, const DdsTrialFn& trial) {
  DdsCheck out;
  std::vector<std::pair<std::uint32_t, std::string>> tried;
  for (const auto& d : ddsDomains(c)) {
    const std::pair<std::uint32_t, std::string> key{d.domain_id, d.xml};
    if (std::find(tried.begin(), tried.end(), key) != tried.end()) continue;
    tried.push_back(key);
    DdsTrial t = trial(d.domain_id, d.xml);
    // The trial traces to /dev/null (net::tryDomain), so the trace file is
    // judged here: Cyclone opens it for writing when the domain is created.
    const auto texts = cycloneTexts(d.xml);
    const auto trace = net::cycloneTraceFile(texts, d.domain_id);
    const auto target = trace ? traceTarget(*trace) : std::nullopt;
    // Cyclone expands ${VAR} in the values (cyclonedds.${CYCLONEDDS_PID}.log):
    // such a file is judged by its directory, unless that has variables too.
    const bool variable = trace && trace->find('$') != std::string::npos;
    if (target && t.opened && ::access(target->path.c_str(), target->directory ? W_OK | X_OK : W_OK) != 0) {
      t.opened = false;
      t.messages.push_back(*trace + ": cannot open for writing");
    }
    const std::string said = joined(t.messages);
    const bool refused = std::any_of(t.messages.begin(), t.messages.end(), net::cycloneConfigRefusal);
    std::string from = d.key;  // where the configuration comes from
    if (d.key == "/dds_config") {
      from = !c.dds_config.empty() ? "/dds_config" : c.dds_network ? "/dds_network" : "the loopback default";
      if (!c.dds_config_extra.empty()) from += " and /dds_config_extra";
      if (d.who != std::string("the swarm's")) from = "the swarm's configuration: " + from;
    }
    std::string line = "dds: " + d.who + " domain " + std::to_string(d.domain_id) + " (" + from + "): ";
    // The swarm's configuration on another domain: of its <Domain> elements,
    // those for the swarm's id do not apply there.
    const bool defaults = !net::cycloneConfigApplies(net::cycloneDomainIds(texts), d.domain_id);
    if (t.opened) {
      line += "Cyclone opens it on this host";
      if (defaults) line += ", on its defaults: none of the configuration's <Domain> elements is for this domain";
      if (trace)
        line += ", tracing to " + *trace +
                (!variable  ? ""
                 : target   ? " (a name that Cyclone makes: its directory judged)"
                            : " (its directory's variables not judged here)");
      if (!said.empty()) line += ", and says: " + said;
    } else if (refused) {
      line += "Cyclone refuses the configuration: " + said + ": every start fails (exit 2)";
      out.start_fails = true;
    } else {
      line += "Cyclone cannot open it on this host now" + (said.empty() ? std::string() : ": " + said) +
              ": a start fails until it can (exit 1, and systemd restarts it)";
    }
    out.text += line + "\n";
  }
  return out;
}

DdsCheck checkDdsSecurity(const AgentConfig& c, const SecureTrialFn& trial) {
  DdsCheck out;
  if (!c.dds_security.enabled()) return out;
  if (const auto* absent = absentCredential(c)) {  // --check runs outside the service that loads it
    out.text = "security: the credentials not tried: " + absent->file + " is there only inside the service\n";
    return out;
  }
  const DdsTrial t = trial(c.domain_id, c.dds_security);
  const std::string said = joined(t.messages);
  if (t.opened) {
    out.text = "security: DDS Security takes the credentials on domain " + std::to_string(c.domain_id) +
               " (certificate, key, permissions and governance" + (c.dds_security.crl.empty() ? "" : ", CRL") +
               (said.empty() ? ")" : "), and says: " + said) + "\n";
  } else {
    out.text = "security: DDS Security refuses the credentials on domain " + std::to_string(c.domain_id) +
               (said.empty() ? std::string() : ": " + said) +
               ": every start fails while they are refused (exit 1; docs/security.md)\n";
    out.start_fails = true;
  }
  return out;
}

std::string credentialValidity(const AgentConfig& c, std::int64_t now_s, int warn_days) {
  if (!c.dds_security.enabled() || absentCredential(c)) return "";
  const auto parts = credentialValidities(c.dds_security);
  std::string unread, ends;
  const auto* first = firstToEnd(parts);
  for (const auto& p : parts)
    if (!p.second.not_after && p.first != "the CRL's next update") unread += (unread.empty() ? "" : ", ") + p.first;
  for (const auto& p : parts)
    if (p.second.not_after && &p != first)
      ends += (ends.empty() ? "" : ", ") + p.first + " " + utcDate(*p.second.not_after);
  const std::string others = ends.empty() ? "" : " (the others: " + ends + ")";
  std::string out;
  for (const auto& p : parts)
    if (p.second.not_before && *p.second.not_before > now_s)
      out += "security: " + p.first + " is valid only from " + utcDate(*p.second.not_before) +
             ": until this robot's clock is past it, the plugins refuse the credentials (is the clock set?)\n";
  if (first) {
    const std::int64_t end = *first->second.not_after;
    const double days = static_cast<double>(end - now_s) / 86400.0;
    if (end <= now_s)
      out += "security: " + first->first + " ended on " + utcDate(end) +
             ": the plugins refuse the credentials, or peers refuse the handshake, until it is renewed" + others + "\n";
    else if (days < warn_days)
      out += "security: " + first->first + " ends on " + utcDate(end) + ", in " +
             std::to_string(static_cast<long>(std::floor(days))) +
             " days: renew it before then, or every start fails after it" + others + "\n";
    else
      out += "security: valid until " + utcDate(end) + " (" + first->first + ", in " +
             std::to_string(static_cast<long>(std::floor(days))) + " days" + (ends.empty() ? "" : "; " + ends) + ")\n";
  }
  if (!unread.empty()) out += "security: no validity read from " + unread + "\n";
  return out;
}

}  // namespace covor::agent
