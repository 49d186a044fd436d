// The measurement journal: every measurement an agent's graph accepted (its
// own and its peers'), appended to a file as it arrives, so that a restarted
// daemon (a crash, `Restart=on-failure`, a power cycle) starts with everything
// it had received, even from peers that are gone by then. docs/journal.md.
//
// File format (little-endian, independent of the host):
//   header  "COVORJNL" | u32 version (2; 1 is read too) | u32 agent | u64 swarm fingerprint | f64 epoch
//           (unix time of swarm time 0: the mission) | u32 crc32 of the previous 32 bytes
//   record  u8 kind (1 keyframe, 2 inter range, 3 anchor range, 4 peer status: version 2 only) |
//           u32 from (publishing agent) | u32 payload bytes | payload | u32 crc32 of kind..payload
// Payloads hold the measurement exactly as the graph received it (doubles bit
// for bit), so a restored measurement equals the one a source or a peer sends
// again, and the graph treats the second copy as a duplicate. A status record
// (JournalStatus) is what a done peer last announced, or the own counts when
// the own sources ended, so that a restart after the swarm has left knows
// that it holds everything and that its peers did (docs/journal.md).
//
// Failure model: a kill or power loss can leave a torn last record (cut off
// at the end of the file); it is dropped and the file truncated to the last
// whole record. Anything else that does not decode (a CRC mismatch, an
// unknown kind) is damage: the file is kept as `<path>.damaged` and the
// journal continues with the records before it. A journal of another swarm
// set-up (other agent id, other swarm description or seed) is refused; which
// mission (epoch) a journal continues is the daemon's decision
// (readJournalHeader first).
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <variant>
#include <vector>

#include "covor/agent/pipeline.h"
#include "covor/fusion/types.h"

namespace covor::agent {

using JournalValue =
    std::variant<fusion::KeyframeMeasurement, fusion::InterRangeMeasurement, fusion::AnchorRangeMeasurement>;

struct JournalEntry {
  JournalValue value;
  fusion::AgentId from = 0;  ///< the agent that published it (for completeness counts)
};

/// An agent's status as this agent knew it (format 2, record kind 4): a done
/// peer's last announcement (its counts are final), or, with this agent's
/// id, what this agent held of its own when its sources ended. A peer's
/// `complete` was said of this agent's data as it was then, so a restart
/// takes it only while its own counts are still those (Replica::peersComplete).
struct JournalStatus {
  PeerStatus status;
  /// Decoding: how many measurement records came before it in the file.
  std::size_t entries_before = 0;

  /// The same status (where it stood in the file aside).
  friend bool operator==(const JournalStatus& a, const JournalStatus& b) { return a.status == b.status; }
  friend bool operator!=(const JournalStatus& a, const JournalStatus& b) { return !(a == b); }
};

/// The journal's file cannot be used: I/O (which a retry may mend), or a
/// refusal (a file that is not a journal, or one of another swarm set-up or a
/// newer version: only moving it away mends that).
class JournalError : public std::runtime_error {
 public:
  enum class Kind { kIo, kRefused };
  explicit JournalError(const std::string& what, Kind kind = Kind::kIo) : std::runtime_error(what), kind_(kind) {}
  Kind kind() const { return kind_; }

 private:
  Kind kind_;
};

/// 64-bit FNV-1a of everything that determines a swarm's measurements as one
/// agent sees them: its id, every agent's set-up, the anchors, and a free
/// text (e.g. the simulated scenario's seed and data).
std::uint64_t journalFingerprint(fusion::AgentId agent, const std::vector<fusion::AgentSetup>& setups,
                                 const std::vector<fusion::Anchor>& anchors, const std::string& data_tag);

// ---- the pure codec (tests and fuzzing call these directly) ----
constexpr std::size_t kJournalHeaderBytes = 36;
/// The format a new journal is written in. Version 1 (0.2.11 and before: no
/// statuses) is read, and continued as version 1.
constexpr std::uint32_t kJournalVersion = 2;
std::uint32_t crc32(const std::uint8_t* data, std::size_t n);
void encodeHeader(std::vector<std::uint8_t>& out, fusion::AgentId agent, std::uint64_t fingerprint, double epoch,
                  std::uint32_t version = kJournalVersion);
void encodeEntry(std::vector<std::uint8_t>& out, const JournalEntry& e);
/// `s.status.agent` is the record's `from`; entries_before is not encoded.
void encodeStatus(std::vector<std::uint8_t>& out, const JournalStatus& s);

struct JournalDecode {
  enum class Header { kOk, kTooShort, kNotAJournal, kBadVersion, kBadCrc, kBadEpoch } header = Header::kOk;
  std::uint32_t version = 0;
  fusion::AgentId agent = 0;
  std::uint64_t fingerprint = 0;
  double epoch = 0.0;
  std::vector<JournalEntry> entries;
  std::vector<JournalStatus> statuses;  ///< in file order, each with its place among the entries
  std::size_t good_bytes = 0;  ///< header plus the whole, valid records before the first bad byte
  bool torn = false;           ///< the bytes after good_bytes are a record cut off by the end of the file
  std::string damage;          ///< why the bytes after good_bytes do not decode (empty: clean or torn)
};
JournalDecode decodeJournal(const std::uint8_t* data, std::size_t n);
/// Why a header is not one this build reads, for the operator ("not a CoVOR journal", ...).
const char* headerProblem(JournalDecode::Header h);

// ---- the file ----
/// The whole journal at `path`, decoded; the file is not changed. Throws
/// JournalError when it cannot be read or is not a regular file.
JournalDecode readJournal(const std::string& path);

struct JournalHeader {
  fusion::AgentId agent = 0;
  std::uint64_t fingerprint = 0;
  double epoch = 0.0;
};
/// The header of an existing journal; nullopt when there is no file or an
/// empty one. Throws JournalError when it cannot be read or is not a journal.
std::optional<JournalHeader> readJournalHeader(const std::string& path);

/// Which mission a starting daemon continues. An explicit epoch (config or
/// --epoch) names the mission: a journal of another epoch is set aside and a
/// new one started. Without one, a restart goes on with the journal's mission
/// clock (the epoch in its header); with no journal, the start time is used.
struct MissionPlan {
  double epoch = 0.0;
  bool set_aside = false;  ///< move the existing journal away first
};
MissionPlan planMission(const std::optional<JournalHeader>& existing, double explicit_epoch, double start_time);

/// The journals of earlier missions beside `path`, which a new mission set
/// aside as `<path>.epoch-<its epoch>` (`~<n>` after it, n >= 2, when that
/// name was taken: setAsideName): (epoch, path), oldest first. Other files
/// (`.damaged`, `.lock`, names whose epoch does not parse) are not.
std::vector<std::pair<double, std::string>> setAsideJournals(const std::string& path);
/// A name for one more kept file of `base` (a journal set aside, a damaged
/// one's copy) that replaces none kept before: `base` when neither it nor a
/// `base~<n>` is there, else `base~<n+1>` after the highest n (`base` is n = 1).
std::string unusedName(const std::string& base);
/// Removes the oldest (lowest n) of `base` and its `base~<n>` beyond the
/// `keep` newest; says which it removed.
std::vector<std::string> pruneNumberedCopies(const std::string& base, std::size_t keep);
/// The copies of damaged journals that a start keeps: each is a whole journal,
/// and only a disk that damages it again and again makes more than one.
constexpr std::size_t kKeptDamagedCopies = 10;
/// The name to set the journal of the mission of `epoch` aside as:
/// unusedName(`<path>.epoch-<epoch>`) (a mission's epoch given again, later).
std::string setAsideName(const std::string& path, double epoch);
/// One journal that pruneSetAsideJournals removed, or could not (`error`).
struct SetAsideRemoval {
  double epoch = 0.0;
  std::string file;
  std::string error;  ///< empty: removed
};
/// Removes the oldest of them beyond the `keep` newest (journal/keep_missions),
/// and says which it removed or could not. `newest`, the journal just set
/// aside, counts as the newest whatever its epoch (a rover's clock may have
/// been wrong in a mission, or is now): with keep >= 1 it stays.
std::vector<SetAsideRemoval> pruneSetAsideJournals(const std::string& path, std::size_t keep,
                                                   const std::string& newest = "");

/// What a start would do with the journal at `path` (covor-agent --check):
/// it reads the file and changes nothing.
struct JournalPreview {
  enum class Outcome { kNew, kContinue, kNewMission, kRefused };
  Outcome outcome = Outcome::kNew;
  std::string text;  ///< one line for the operator: what the file holds and what a start does
};
JournalPreview previewJournal(const std::string& path, fusion::AgentId agent, std::uint64_t fingerprint,
                              double explicit_epoch, std::size_t keep_missions = 10);

struct JournalLoad {
  std::vector<JournalEntry> entries;
  std::vector<JournalStatus> statuses;  ///< in file order: an agent's last one is its latest
  std::uint32_t version = kJournalVersion;  ///< of the file (a new one: kJournalVersion)
  bool created = false;            ///< there was no journal: a new one was started
  std::uint64_t torn_bytes = 0;    ///< a cut-off last record, dropped
  std::uint64_t damaged_bytes = 0; ///< undecodable bytes, dropped (the file kept as damaged_copy)
  std::string damage;
  std::string damaged_copy;  ///< <path>.damaged (unusedName: ~2, ~3, ... after an earlier one)
  std::vector<std::string> damaged_removed;  ///< older copies beyond kKeptDamagedCopies, removed
};

/// How a journal rides out a failing disk (a full one, most often).
struct JournalLimits {
  /// After a failed write, a plain flush() tries again at most this often; a
  /// flush(true) always tries.
  double retry_period_s = 1.0;
  /// What is held in memory while writes fail. Beyond it new records are not
  /// kept, and are counted as lost.
  std::size_t max_pending_bytes = std::size_t{16} << 20;
};

/// Appends entries; the buffer goes to the file with flush(), and to the
/// disk with flush(true) (fdatasync). Not thread-safe: one owner thread.
///
/// A failed write (ENOSPC, EIO, a file size limit) cuts the file back to its
/// last whole record and keeps the unwritten records in memory, up to
/// `max_pending_bytes`; later flushes write them once the disk takes them
/// again. A failed fdatasync, or a partial record that cannot be cut off,
/// stops the journal for good: after a failed sync the kernel may have
/// dropped the dirty pages, so what the file holds is no longer known.
class JournalWriter {
 public:
  /// Opens `path` for appending (creating it, and its directory, with a header
  /// if there is no journal) after loading what it holds. Throws JournalError
  /// when the file cannot be read or written, or when its header names another
  /// agent, swarm set-up or epoch.
  JournalWriter(const std::string& path, fusion::AgentId agent, std::uint64_t fingerprint, double epoch,
                JournalLoad* loaded, const JournalLimits& limits = {});
  ~JournalWriter();
  JournalWriter(const JournalWriter&) = delete;
  JournalWriter& operator=(const JournalWriter&) = delete;

  void append(const JournalEntry& e);
  /// A peer's status; a version-1 journal (continued from an older daemon)
  /// has no place for it: false, and nothing is written.
  bool appendStatus(const JournalStatus& s);
  std::uint32_t version() const { return version_; }
  /// Writes the buffer; false (and `error()` says why) when it is not all
  /// written, or when the journal has stopped. The daemon keeps running on its
  /// in-memory graph either way.
  bool flush(bool sync = false);
  const std::string& path() const { return path_; }
  /// Measurement records (the statuses are counted apart).
  std::uint64_t recordsWritten() const { return written_; }
  std::uint64_t statusesWritten() const { return statuses_written_; }
  /// Of those, the records the last successful flush(true) put on the disk.
  /// After a failed sync the rest may be lost to the page cache.
  std::uint64_t recordsSynced() const { return synced_; }
  /// Records that will never reach the file (the pending limit, or a stop).
  std::uint64_t recordsLost() const { return lost_; }
  /// Records held in memory because writes fail.
  std::size_t recordsPending() const { return error_.empty() ? 0 : buffered_records_ - buffered_statuses_; }
  /// The file's size: the header and the whole records written.
  std::uint64_t bytes() const { return bytes_; }
  /// Why writing fails now; empty while the journal writes.
  const std::string& error() const { return error_; }
  /// How often writes began to fail (a failure that lasts counts once).
  std::uint64_t writeFailures() const { return failures_; }
  bool stopped() const { return stopped_; }

 private:
  bool writeBuffer();
  void stop(const std::string& why);

  bool buffer(bool status, const std::function<void(std::vector<std::uint8_t>&)>& encode);

  std::string path_;
  std::uint32_t version_ = kJournalVersion;
  JournalLimits limits_;
  int fd_ = -1;
  std::vector<std::uint8_t> buf_;
  std::size_t buffered_records_ = 0, buffered_statuses_ = 0;  ///< all records, and the statuses of them
  std::uint64_t statuses_written_ = 0;
  std::uint64_t written_ = 0, synced_ = 0, lost_ = 0, bytes_ = 0, failures_ = 0;
  std::string error_;
  bool stopped_ = false;
  std::chrono::steady_clock::time_point last_attempt_{};
};

}  // namespace covor::agent
