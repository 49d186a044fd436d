// A thin RAII layer over the Cyclone DDS C API (Debian ships no C++ binding).
#pragma once

#include <dds/dds.h>

#include <array>
#include <atomic>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace covor::net {

class DdsError : public std::runtime_error {
 public:
  DdsError(const std::string& what, dds_return_t rc)
      : std::runtime_error(what + ": " + dds_strretcode(rc)), rc_(rc) {}
  dds_return_t code() const { return rc_; }

 private:
  dds_return_t rc_;
};

/// Loopback-only configuration, up to `max_participants` participants on the
/// host. Unicast by default; with `multicast` (a loopback that has multicast
/// enabled, e.g. in the swarm simulation's own network namespace) discovery
/// and data go once to all readers instead of once per peer. The announce
/// period as NetworkConfig's (0: kAnnouncePeriodS).
std::string loopbackConfig(int max_participants = 50, bool multicast = false, double announce_period_s = 0.0);

/// A robot's network: the interface the swarm's radio is on, and either the
/// peers' addresses (unicast discovery) or multicast on that interface.
struct NetworkConfig {
  std::string interface;           ///< e.g. "wlan0"
  std::vector<std::string> peers;  ///< addresses or host names ("10.0.0.2", "rover3.local")
  bool multicast = false;
  int max_participants = 20;  ///< MaxAutoParticipantIndex (unicast discovery): per host
  /// How often the participant announces itself (SPDP) [s]; 0 for the
  /// default, kAnnouncePeriodS.
  double announce_period_s = 0.0;
};
/// How often a participant announces itself (SPDP) [s] unless told. An
/// announcement is not repeated when it is lost, and Cyclone's default of
/// 30 s had a robot whose first announcements a lossy radio dropped found
/// 30-60 s late (at 40 % loss, in one run of six after its peers had given up
/// on it: docs/messages.md, "Discovery"). With multicast an announcement is
/// one datagram (about 300 B); with unicast it goes to max_participants + 1
/// ports of every peer address.
constexpr double kAnnouncePeriodS = 5.0;
/// On a narrow radio (radio_kbit_s), where the announcements' bytes count.
constexpr double kNarrowRadioAnnouncePeriodS = 30.0;
/// The longest announce period that can be set: half the DDS lease (60 s),
/// so that a participant is announced at least twice within its lease.
constexpr double kMaxAnnouncePeriodS = 30.0;
/// `n.announce_period_s`, or kAnnouncePeriodS.
double announcePeriod(const NetworkConfig& n);
/// One SPDP announcement on the wire [B]: about 300 B of DATA with the RTPS,
/// INFO and IP/UDP headers (rtps-census, docs/bandwidth.md).
constexpr double kAnnouncementWireBytes = 360.0;
/// What the announcements of `n` send every `period_s` [kbit/s]: one datagram
/// with multicast, max_participants + 1 to every peer address with unicast
/// (where a peer's kernel answers each port that no participant holds with
/// an ICMP "port unreachable" of about the same size, not counted here).
double announceKbitS(const NetworkConfig& n, double period_s);
/// max_participants on a narrow radio unless given: each SPDP announcement
/// goes to max_participants + 1 ports of every peer (about 300 B each), every
/// 30 s and a few times at the start.
constexpr int kNarrowRadioMaxParticipants = 4;
/// The Cyclone configuration for `n`, with the same timing and batching as
/// loopbackConfig. `n` must be valid (checkNetworkConfig).
std::string networkConfig(const NetworkConfig& n);

/// A Cyclone fragment for a narrow radio (radio_kbit_s; docs/messages.md,
/// "Outages"), layered over the configuration in force: heartbeats every 4 s
/// instead of 1 s, a reader's NACK 1 s after the heartbeat that shows a gap,
/// and an identical acknowledgement not repeated within 2 s. On a radio whose
/// queue holds samples for seconds, the defaults NACK a lost sample again at
/// every heartbeat before its retransmission can arrive, and each NACK sends
/// it once more.
std::string narrowRadioConfig();
/// With narrowRadioConfig, the longest DDS waits before it sends a lost
/// sample again [s, wall]: the writer's next heartbeat (4 s) and the
/// reader's NACK delay (1 s). A repair asked sooner than that asks for what
/// DDS is about to send anyway.
constexpr double kSparseRecoveryS = 5.0;
/// Why `n` cannot be used: the field ("interface", "peers", "peers/<i>",
/// "max_participants", "announce_period_s") and the reason; nullopt when it
/// can. An interface
/// name of 1-15 characters of [A-Za-z0-9_.-], peers of [A-Za-z0-9_.:-] and
/// [] (nothing XML would read as markup), at least one peer unless multicast,
/// an announce period of 0 (the default) or 1 s to kMaxAnnouncePeriodS.
struct NetworkConfigError {
  std::string field, reason;
};
std::optional<NetworkConfigError> checkNetworkConfig(const NetworkConfig& n);

/// Creates the DDS domain `domain_id` with `xml_config` and deletes it again,
/// as a start would create it (no participant: nothing is sent). What Cyclone
/// returned: DDS_RETCODE_OK when it starts with that configuration on this
/// host; otherwise its log has said why (an unknown element, a file it cannot
/// open, an interface that is not there). Its trace file (Tracing/OutputFile)
/// is not touched: the trial traces to /dev/null. For `covor-agent --check`.
dds_return_t tryDomain(std::uint32_t domain_id, const std::string& xml_config);

struct SecurityFiles;

/// The largest domain id that DDS Security takes here: Cyclone 0.10's access
/// control does not parse a governance or permissions document whose
/// domains name 231 or 232 (measured: "Can not parse governance file").
inline constexpr std::uint32_t kMaxSecureDomainId = 230;
/// Creates a participant secured with `security` on DDS domain `domain_id`,
/// in a domain of its own that reaches no one (loopback, no multicast, no
/// peers, no participant index: its announcements go nowhere), and deletes
/// both again. DDS_RETCODE_OK when the security plugins take the
/// credentials; otherwise their reason is in Cyclone's log. The domain must
/// not be open in this process. For `covor-agent --check`.
dds_return_t trySecureParticipant(std::uint32_t domain_id, const SecurityFiles& security);

/// Deletes every DDS entity of the process and stops Cyclone's threads. For
/// the end of main(), once no Participant is left: without it, Cyclone's
/// receive threads still run while the process exits, and with DDS Security
/// they can use OpenSSL after its exit handler has freed it (a crash at exit).
void shutdownDds();

/// The partition agent `id` publishes in when the swarm is secured: the
/// permissions from scripts/swarm-certs allow robot k to publish only in
/// "covor_agent_k", so what arrives from there is robot k's.
inline std::string agentPartition(std::uint32_t id) { return "covor_agent_" + std::to_string(id); }

/// Owns one DDS entity handle.
class Entity {
 public:
  Entity() = default;
  explicit Entity(dds_entity_t h) : h_(h) {}
  ~Entity() { reset(); }
  Entity(Entity&& o) noexcept : h_(o.h_) { o.h_ = 0; }
  Entity& operator=(Entity&& o) noexcept {
    if (this != &o) {
      reset();
      h_ = o.h_;
      o.h_ = 0;
    }
    return *this;
  }
  Entity(const Entity&) = delete;
  Entity& operator=(const Entity&) = delete;
  dds_entity_t get() const { return h_; }
  void reset() {
    if (h_ > 0) dds_delete(h_);
    h_ = 0;
  }

 private:
  dds_entity_t h_ = 0;
};

/// The QoS every CoVOR topic uses: reliable, transient-local, one sample per
/// instance kept (each keyframe/range is its own instance, so the whole
/// history is kept), unlimited resources.
class Qos {
 public:
  Qos();
  /// The same, in one DDS partition (a secure swarm gives each agent its own,
  /// so that its permissions can say where it may publish).
  explicit Qos(const std::string& partition);
  /// ROS 2's default profile: reliable, volatile, the last `depth` samples
  /// kept (rclcpp's publishers and subscriptions, tf2_ros's broadcaster);
  /// with `reliable` false, its sensor-data profile (best effort). Data
  /// representation XCDR1 only, as ROS 2 writes it.
  static std::unique_ptr<Qos> ros(int depth, bool reliable = true);
  /// A reader of another program's stream (a ROS 2 topic): the sensor-data
  /// profile, which matches reliable and best-effort writers alike.
  static std::unique_ptr<Qos> streamReader(int depth) { return ros(depth, false); }
  ~Qos();
  Qos(const Qos&) = delete;
  Qos& operator=(const Qos&) = delete;
  const dds_qos_t* get() const { return q_; }

 private:
  dds_qos_t* q_;
};

/// Per-topic byte accounting (serialised payload bytes; the wire overhead is
/// measured separately, see docs/messages.md).
struct TopicTraffic {
  std::uint64_t samples_out = 0, bytes_out = 0, samples_in = 0, bytes_in = 0;
  std::uint64_t write_failures = 0;  ///< writes DDS refused (e.g. a sample over Internal/MaxSampleSize)
};

/// DDS Security credentials of one participant (files in PEM, and the
/// governance and permissions documents signed by the permissions CA, as
/// scripts/swarm-certs writes them; docs/security.md). With them the
/// participant only talks to participants that hold credentials of the same
/// CAs and permissions for the covor_* topics; what the governance says is
/// encrypted is.
struct SecurityFiles {
  std::string identity_ca;           ///< CA certificate of the identities
  std::string identity_certificate;  ///< this participant's certificate
  std::string private_key;           ///< its private key
  std::string permissions_ca;        ///< CA certificate that signed the documents
  std::string governance;            ///< signed governance (.p7s)
  std::string permissions;           ///< this participant's signed permissions (.p7s)
  std::string crl;                   ///< optional: certificates the CA revoked (PEM CRL)
  bool enabled() const { return !identity_certificate.empty(); }
};

class Participant {
 public:
  /// Creates (or joins, if this process already has it) the domain with the
  /// given Cyclone XML configuration, and a participant on it, secured with
  /// `security` if it is enabled (throws DdsError when the credentials are
  /// refused, e.g. a certificate the CA did not sign). The domain outlives
  /// the participant (other participants of the process may be on it), so
  /// the first configuration given for a domain id holds in this process
  /// until it ends.
  Participant(std::uint32_t domain_id, const std::string& xml_config, const SecurityFiles& security = {});
  dds_entity_t get() const { return pp_.get(); }
  std::uint32_t domain() const { return domain_; }

 private:
  std::uint32_t domain_;
  Entity pp_;
};

class Topic {
 public:
  Topic(const Participant& p, const dds_topic_descriptor_t* desc, const std::string& name);
  dds_entity_t get() const { return t_.get(); }
  const std::string& name() const { return name_; }

 private:
  Entity t_;
  std::string name_;
};

class Writer {
 public:
  Writer(const Participant& p, const Topic& t, const Qos& q);
  /// Writes one sample; false (and counted) on failure.
  bool write(const void* sample);
  /// Sends what WriteBatch held back.
  void flush();
  dds_entity_t get() const { return w_.get(); }
  std::uint64_t failures() const { return failures_; }
  /// Why the last failed write failed (DDS's words), "" if none did.
  std::string lastError() const;

 private:
  Entity w_;
  std::uint64_t failures_ = 0;
  dds_return_t last_error_ = DDS_RETCODE_OK;
};

class Reader {
 public:
  Reader(const Participant& p, const Topic& t, const Qos& q);
  dds_entity_t get() const { return r_.get(); }
  dds_entity_t condition() const { return cond_.get(); }
  /// The samples taken by loan(): DDS's own memory, returned when this goes,
  /// so that types with sequences need no copy and leak nothing. Valid
  /// samples only.
  template <typename T>
  class Loan {
   public:
    Loan(dds_entity_t reader, std::size_t max) : reader_(reader), ptrs_(max, nullptr), infos_(max) {
      const dds_return_t n = dds_take(reader, ptrs_.data(), infos_.data(), max, static_cast<uint32_t>(max));
      n_ = n > 0 ? static_cast<std::size_t>(n) : 0;
      for (std::size_t i = 0; i < n_; ++i)
        if (infos_[i].valid_data) {
          valid_.push_back(static_cast<const T*>(ptrs_[i]));
          valid_infos_.push_back(infos_[i]);
        }
    }
    ~Loan() {
      if (n_ > 0) dds_return_loan(reader_, ptrs_.data(), static_cast<int32_t>(n_));
    }
    Loan(const Loan&) = delete;
    Loan& operator=(const Loan&) = delete;
    const std::vector<const T*>& samples() const { return valid_; }
    /// Their sample infos, in the same order.
    const std::vector<dds_sample_info_t>& infos() const { return valid_infos_; }

   private:
    dds_entity_t reader_;
    std::vector<void*> ptrs_;
    std::vector<dds_sample_info_t> infos_;
    std::size_t n_ = 0;
    std::vector<const T*> valid_;
    std::vector<dds_sample_info_t> valid_infos_;
  };
  /// Takes up to `max` samples on loan (any type, sequences included).
  template <typename T>
  Loan<T> loan(std::size_t max = 256) {
    return Loan<T>(r_.get(), max);
  }
  /// Takes up to `max` valid samples of a fixed-size type T (no sequences or
  /// strings, whose memory DDS would allocate and nothing free: use loan()).
  template <typename T>
  std::vector<T> take(std::size_t max = 256) {
    std::vector<T> buf(max);
    std::vector<void*> ptrs(max);
    std::vector<dds_sample_info_t> infos(max);
    for (std::size_t i = 0; i < max; ++i) ptrs[i] = &buf[i];
    const dds_return_t n = dds_take(r_.get(), ptrs.data(), infos.data(), max, static_cast<uint32_t>(max));
    std::vector<T> out;
    for (dds_return_t i = 0; i < n; ++i)
      if (infos[static_cast<std::size_t>(i)].valid_data) out.push_back(buf[static_cast<std::size_t>(i)]);
    return out;
  }

 private:
  Entity r_;
  Entity cond_;
};

/// A waitset on reader conditions; wait() returns when data may be available.
class WaitSet {
 public:
  explicit WaitSet(const Participant& p);
  void attach(const Reader& r);
  /// True when something triggered before the timeout.
  bool wait(double timeout_s);
  /// Wakes a wait() from another thread (shutdown).
  void wake();

 private:
  Entity ws_;
  Entity guard_;
};

}  // namespace covor::net
