#include "covor/agent/dds_check.h"

#include <algorithm>

#include "covor/net/cyclone_config.h"

namespace covor::agent {

DdsCheck checkDdsDomains(const AgentConfig& c, const DdsTrialFn& trial) {
  DdsCheck out;
  std::vector<std::pair<std::uint32_t, std::string>> tried;
  for (const auto& d : ddsDomains(c)) {
    const std::pair<std::uint32_t, std::string> key{d.domain_id, d.xml};
    if (std::find(tried.begin(), tried.end(), key) != tried.end()) continue;
    tried.push_back(key);
    const DdsTrial t = trial(d.domain_id, d.xml);
    std::string said;
    bool refused = false;
    for (std::string m : t.messages) {
      while (!m.empty() && (m.back() == '.' || m.back() == ' ')) m.pop_back();  // Cyclone ends some with '.'
      if (m.empty()) continue;
      said += (said.empty() ? "" : "; ") + m;
      refused = refused || net::cycloneConfigRefusal(m);
    }
    std::string from = d.key;  // where the configuration comes from
    if (d.key == "/dds_config") {
      from = !c.dds_config.empty() ? "/dds_config" : c.dds_network ? "/dds_network" : "the loopback default";
      if (!c.dds_config_extra.empty()) from += " and /dds_config_extra";
      if (d.who != std::string("the swarm's")) from = "the swarm's configuration: " + from;
    }
    std::string line = "dds: " + d.who + " domain " + std::to_string(d.domain_id) + " (" + from + "): ";
    if (t.opened) {
      line += "Cyclone opens it on this host";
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

}  // namespace covor::agent
