#include "covor/net/dds.h"

#include <cassert>
#include <cctype>
#include <cmath>
#include <cstring>
#include <string>
#include <utility>

#include "covor/net/cyclone_config.h"

namespace covor::net {

namespace {
bool allOf(const std::string& s, const char* extra) {
  for (const char c : s)
    if (!std::isalnum(static_cast<unsigned char>(c)) && std::strchr(extra, c) == nullptr) return false;
  return true;
}
// What every configuration shares after <Discovery>'s peers: the announce
// period, writes batched per network-thread iteration (dds_write_flush),
// and acknowledgements delayed a little so that they coalesce.
std::string timing(double announce_period_s) {
  return "<SPDPInterval>" + std::to_string(std::lround(announce_period_s * 1000.0)) +
         " ms</SPDPInterval><LeaseDuration>60 s</LeaseDuration></Discovery>"
         "<Internal><WriteBatch>true</WriteBatch><HeartbeatInterval min=\"200 ms\" minsched=\"200 ms\" "
         "max=\"5 s\">1 s</HeartbeatInterval><AckDelay>100 ms</AckDelay></Internal>"
         "</Domain></CycloneDDS>";
}
}  // namespace

double announcePeriod(const NetworkConfig& n) {
  return n.announce_period_s > 0.0 ? n.announce_period_s : kAnnouncePeriodS;
}

double announceKbitS(const NetworkConfig& n, double period_s) {
  assert(period_s > 0);
  const double datagrams =
      n.multicast ? 1.0 : static_cast<double>(n.max_participants + 1) * static_cast<double>(n.peers.size());
  return datagrams * kAnnouncementWireBytes * 8.0 / period_s / 1000.0;
}

std::optional<NetworkConfigError> checkNetworkConfig(const NetworkConfig& n) {
  if (n.interface.empty() || n.interface.size() > 15 || !allOf(n.interface, "_.-"))
    return NetworkConfigError{"interface", "'" + n.interface +
                                               "' is not a network interface name (1-15 characters: letters, "
                                               "digits, _ . -)"};
  for (std::size_t i = 0; i < n.peers.size(); ++i) {
    const std::string& p = n.peers[i];
    if (p.empty() || p.size() > 253 || !allOf(p, "_.:-[]"))
      return NetworkConfigError{"peers/" + std::to_string(i), "'" + p + "' is not an IPv4 or IPv6 address or a host name"};
  }
  if (n.peers.empty() && !n.multicast)
    return NetworkConfigError{"peers", "no peers: list the other robots' addresses, or set multicast"};
  if (n.max_participants < 2 || n.max_participants > 120)
    return NetworkConfigError{"max_participants", "expected 2 to 120"};
  if (!(n.announce_period_s == 0.0 || (n.announce_period_s >= 1.0 && n.announce_period_s <= kMaxAnnouncePeriodS)))
    return NetworkConfigError{"announce_period_s",
                              "expected 1 to " + std::to_string(static_cast<int>(kMaxAnnouncePeriodS)) +
                                  " s (at most half the DDS lease of " +
                                  std::to_string(static_cast<int>(2 * kMaxAnnouncePeriodS)) +
                                  " s), or 0 for the default"};
  return std::nullopt;
}

std::string networkConfig(const NetworkConfig& n) {
  assert(!checkNetworkConfig(n));
  std::string x = "<CycloneDDS><Domain id=\"any\"><General><Interfaces><NetworkInterface name=\"" + n.interface +
                  "\"" + (n.multicast ? " multicast=\"true\"" : "") + "/></Interfaces><AllowMulticast>" +
                  (n.multicast ? "true" : "false") + "</AllowMulticast></General><Discovery>";
  if (!n.peers.empty()) {
    x += "<Peers>";
    for (const auto& p : n.peers) x += "<Peer address=\"" + p + "\"/>";
    x += "</Peers>";
  }
  if (!n.multicast)
    x += "<ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>" + std::to_string(n.max_participants) +
         "</MaxAutoParticipantIndex>";
  return x + timing(announcePeriod(n));
}

std::string narrowRadioConfig() {
  return "<CycloneDDS><Domain id=\"any\"><Internal><HeartbeatInterval min=\"1 s\" minsched=\"1 s\" max=\"8 s\">4 s"
         "</HeartbeatInterval><AckDelay>2 s</AckDelay><NackDelay>1 s</NackDelay></Internal></Domain></CycloneDDS>";
}

std::string loopbackConfig(int max_participants, bool multicast, double announce_period_s) {
  // Unicast discovery sends each SPDP announcement to every possible
  // participant port, so the index limit is kept to what the swarm needs.
  NetworkConfig n;
  n.interface = "lo";
  n.multicast = multicast;
  if (!multicast) n.peers = {"127.0.0.1"};
  n.max_participants = max_participants;
  n.announce_period_s = announce_period_s;
  return networkConfig(n);
}

void shutdownDds() { dds_delete(DDS_CYCLONEDDS_HANDLE); }

Qos::Qos() : q_(dds_create_qos()) {
  dds_qset_reliability(q_, DDS_RELIABILITY_RELIABLE, DDS_SECS(10));
  dds_qset_durability(q_, DDS_DURABILITY_TRANSIENT_LOCAL);
  dds_qset_history(q_, DDS_HISTORY_KEEP_LAST, 1);
  dds_qset_resource_limits(q_, DDS_LENGTH_UNLIMITED, DDS_LENGTH_UNLIMITED, DDS_LENGTH_UNLIMITED);
  dds_qset_destination_order(q_, DDS_DESTINATIONORDER_BY_SOURCE_TIMESTAMP);
}

Qos::Qos(const std::string& partition) : Qos() { dds_qset_partition1(q_, partition.c_str()); }

std::unique_ptr<Qos> Qos::ros(int depth, bool reliable) {
  auto q = std::make_unique<Qos>();
  dds_qset_reliability(q->q_, reliable ? DDS_RELIABILITY_RELIABLE : DDS_RELIABILITY_BEST_EFFORT, DDS_MSECS(100));
  dds_qset_durability(q->q_, DDS_DURABILITY_VOLATILE);
  dds_qset_history(q->q_, DDS_HISTORY_KEEP_LAST, depth);
  dds_qset_destination_order(q->q_, DDS_DESTINATIONORDER_BY_RECEPTION_TIMESTAMP);
  // Plain CDR (XCDR1) only: what every ROS 2 middleware writes. A reader that
  // took XCDR2 too would match a program that writes ROS 2's types as
  // appendable in XCDR2, whose every sample Cyclone then cannot deserialize;
  // refused, that writer shows as an incompatible data representation.
  const dds_data_representation_id_t xcdr1 = DDS_DATA_REPRESENTATION_XCDR1;
  dds_qset_data_representation(q->q_, 1, &xcdr1);
  return q;
}

Qos::~Qos() { dds_delete_qos(q_); }

namespace {
// The participant QoS that loads the DDS Security plugins with `security`'s
// files; nullptr when it is not enabled. The caller deletes it.
dds_qos_t* securityQos(const SecurityFiles& security) {
  if (!security.enabled()) return nullptr;
  dds_qos_t* qos = dds_create_qos();
  const std::string lib = COVOR_DDS_SECURITY_DIR;
  const std::pair<const char*, std::string> props[] = {
      {"dds.sec.auth.library.path", lib + "/libdds_security_auth.so"},
      {"dds.sec.auth.library.init", "init_authentication"},
      {"dds.sec.auth.library.finalize", "finalize_authentication"},
      {"dds.sec.crypto.library.path", lib + "/libdds_security_crypto.so"},
      {"dds.sec.crypto.library.init", "init_crypto"},
      {"dds.sec.crypto.library.finalize", "finalize_crypto"},
      {"dds.sec.access.library.path", lib + "/libdds_security_ac.so"},
      {"dds.sec.access.library.init", "init_access_control"},
      {"dds.sec.access.library.finalize", "finalize_access_control"},
      {"dds.sec.auth.identity_ca", "file:" + security.identity_ca},
      {"dds.sec.auth.identity_certificate", "file:" + security.identity_certificate},
      {"dds.sec.auth.private_key", "file:" + security.private_key},
      {"dds.sec.access.permissions_ca", "file:" + security.permissions_ca},
      {"dds.sec.access.governance", "file:" + security.governance},
      {"dds.sec.access.permissions", "file:" + security.permissions},
  };
  for (const auto& [name, value] : props) dds_qset_prop(qos, name, value.c_str());
  if (!security.crl.empty())
    dds_qset_prop(qos, "org.eclipse.cyclonedds.sec.auth.crl", ("file:" + security.crl).c_str());
  return qos;
}
}  // namespace

dds_return_t tryDomain(std::uint32_t domain_id, const std::string& xml_config) {
  // Cyclone opens a configuration's trace file (Tracing/OutputFile) for
  // writing when the domain is created, truncating it: the trial traces to
  // /dev/null instead.
  const std::string no_trace = cycloneWithoutTrace(xml_config);
  const dds_entity_t d = dds_create_domain(domain_id, no_trace.c_str());
  if (d < 0) return d;
  dds_delete(d);
  return DDS_RETCODE_OK;
}

dds_return_t trySecureParticipant(std::uint32_t domain_id, const SecurityFiles& security) {
  // Loopback only, no multicast, no peers and no participant index: the
  // participant's announcements have no address to go to.
  const std::string isolated =
      "<CycloneDDS><Domain id=\"any\"><General><Interfaces><NetworkInterface name=\"lo\"/></Interfaces>"
      "<AllowMulticast>false</AllowMulticast></General><Discovery><ParticipantIndex>none</ParticipantIndex>"
      "</Discovery><Tracing><OutputFile>/dev/null</OutputFile></Tracing></Domain></CycloneDDS>";
  const dds_entity_t d = dds_create_domain(domain_id, isolated.c_str());
  if (d < 0) return d;
  dds_qos_t* qos = securityQos(security);
  const dds_entity_t pp = dds_create_participant(domain_id, qos, nullptr);
  if (qos != nullptr) dds_delete_qos(qos);
  dds_delete(d);
  return pp < 0 ? pp : DDS_RETCODE_OK;
}

Participant::Participant(std::uint32_t domain_id, const std::string& xml_config, const SecurityFiles& security)
    : domain_(domain_id) {
  // The domain may already exist in this process (several agents in one
  // test); then its configuration is the one already in force.
  const dds_entity_t d = dds_create_domain(domain_id, xml_config.c_str());
  if (d < 0 && d != DDS_RETCODE_PRECONDITION_NOT_MET)
    throw DdsError("cannot create DDS domain " + std::to_string(domain_id), d);
  dds_qos_t* qos = securityQos(security);
  const dds_entity_t pp = dds_create_participant(domain_id, qos, nullptr);
  if (qos != nullptr) dds_delete_qos(qos);
  if (pp < 0)
    throw DdsError(security.enabled() ? "cannot create a secure DDS participant (credentials refused? "
                                        "Cyclone's log says why)"
                                      : "cannot create DDS participant",
                   pp);
  pp_ = Entity(pp);
}

Topic::Topic(const Participant& p, const dds_topic_descriptor_t* desc, const std::string& name)
    : name_(name) {
  const dds_entity_t t = dds_create_topic(p.get(), desc, name.c_str(), nullptr, nullptr);
  if (t < 0) throw DdsError("cannot create topic " + name, t);
  t_ = Entity(t);
}

Writer::Writer(const Participant& p, const Topic& t, const Qos& q) {
  const dds_entity_t w = dds_create_writer(p.get(), t.get(), q.get(), nullptr);
  if (w < 0) throw DdsError("cannot create writer for " + t.name(), w);
  w_ = Entity(w);
}

void Writer::flush() { dds_write_flush(w_.get()); }

bool Writer::write(const void* sample) {
  const dds_return_t rc = dds_write(w_.get(), sample);
  if (rc != DDS_RETCODE_OK) {
    ++failures_;
    last_error_ = rc;
    return false;
  }
  return true;
}

std::string Writer::lastError() const { return last_error_ == DDS_RETCODE_OK ? "" : dds_strretcode(last_error_); }

Reader::Reader(const Participant& p, const Topic& t, const Qos& q) {
  const dds_entity_t r = dds_create_reader(p.get(), t.get(), q.get(), nullptr);
  if (r < 0) throw DdsError("cannot create reader for " + t.name(), r);
  r_ = Entity(r);
  const dds_entity_t c = dds_create_readcondition(r, DDS_ANY_STATE);
  if (c < 0) throw DdsError("cannot create read condition for " + t.name(), c);
  cond_ = Entity(c);
}

WaitSet::WaitSet(const Participant& p) {
  const dds_entity_t ws = dds_create_waitset(p.get());
  if (ws < 0) throw DdsError("cannot create waitset", ws);
  ws_ = Entity(ws);
  const dds_entity_t g = dds_create_guardcondition(p.get());
  if (g < 0) throw DdsError("cannot create guard condition", g);
  guard_ = Entity(g);
  dds_waitset_attach(ws, g, 0);
}

void WaitSet::attach(const Reader& r) {
  const dds_return_t rc = dds_waitset_attach(ws_.get(), r.condition(), r.get());
  if (rc < 0) throw DdsError("cannot attach reader to waitset", rc);
}

bool WaitSet::wait(double timeout_s) {
  dds_attach_t xs[16];
  const dds_return_t n = dds_waitset_wait(ws_.get(), xs, 16, static_cast<dds_duration_t>(timeout_s * 1e9));
  dds_set_guardcondition(guard_.get(), false);
  return n > 0;
}

void WaitSet::wake() { dds_set_guardcondition(guard_.get(), true); }

}  // namespace covor::net
