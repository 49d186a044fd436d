#include "covor/agent/journal.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <optional>
#include <system_error>
#include <tuple>

namespace covor::agent {
namespace {

constexpr char kMagic[8] = {'C', 'O', 'V', 'O', 'R', 'J', 'N', 'L'};
enum Kind : std::uint8_t { kKeyframe = 1, kInter = 2, kAnchor = 3, kStatus = 4 };
constexpr std::size_t kRecordOverhead = 1 + 4 + 4 + 4;  // kind, from, length, crc
constexpr std::size_t kKeyframePayload = 4 + 4 + 8 + 8 * 8 + 49 * 8 + 2;
constexpr std::size_t kRangePayload = 4 + 4 + 8 + 8 + 8;
constexpr std::size_t kStatusPayload = 3 * 4 + 1;  // counts, flags

constexpr std::uint8_t kDone = 1, kComplete = 2;

constexpr std::array<std::uint32_t, 256> makeCrcTable() {
  std::array<std::uint32_t, 256> t{};
  for (std::uint32_t i = 0; i < 256; ++i) {
    std::uint32_t c = i;
    for (int k = 0; k < 8; ++k) c = (c & 1u) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
    t[i] = c;
  }
  return t;
}
constexpr std::array<std::uint32_t, 256> kCrcTable = makeCrcTable();

// Little-endian encoding, bit-exact for doubles.
void putU8(std::vector<std::uint8_t>& o, std::uint8_t v) { o.push_back(v); }
void putU16(std::vector<std::uint8_t>& o, std::uint16_t v) {
  for (int i = 0; i < 2; ++i) o.push_back(static_cast<std::uint8_t>(v >> (8 * i)));
}
void putU32(std::vector<std::uint8_t>& o, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) o.push_back(static_cast<std::uint8_t>(v >> (8 * i)));
}
void putU64(std::vector<std::uint8_t>& o, std::uint64_t v) {
  for (int i = 0; i < 8; ++i) o.push_back(static_cast<std::uint8_t>(v >> (8 * i)));
}
void putF64(std::vector<std::uint8_t>& o, double d) {
  std::uint64_t v;
  std::memcpy(&v, &d, sizeof v);
  putU64(o, v);
}

/// Reads little-endian fields from a bounded span; the caller checks sizes first.
struct Cursor {
  const std::uint8_t* p;
  std::uint64_t u(int bytes) {
    std::uint64_t v = 0;
    for (int i = 0; i < bytes; ++i) v |= std::uint64_t{p[i]} << (8 * i);
    p += bytes;
    return v;
  }
  std::uint32_t u32() { return static_cast<std::uint32_t>(u(4)); }
  double f64() {
    const std::uint64_t v = u(8);
    double d;
    std::memcpy(&d, &v, sizeof d);
    return d;
  }
};

void encodeKeyframe(std::vector<std::uint8_t>& o, const fusion::KeyframeMeasurement& m) {
  putU32(o, m.agent);
  putU32(o, m.id);
  putF64(o, m.t);
  double p[8];
  m.S_L_Ck.toParams(p);
  for (double v : p) putF64(o, v);
  for (int r = 0; r < 7; ++r)
    for (int c = 0; c < 7; ++c) putF64(o, m.info_odom(r, c));
  putU16(o, m.features);
}

fusion::KeyframeMeasurement decodeKeyframe(Cursor c) {
  fusion::KeyframeMeasurement m;
  m.agent = c.u32();
  m.id = c.u32();
  m.t = c.f64();
  double p[8];
  for (double& v : p) v = c.f64();
  m.S_L_Ck = fusion::Sim3d::fromParams(p);
  for (int r = 0; r < 7; ++r)
    for (int col = 0; col < 7; ++col) m.info_odom(r, col) = c.f64();
  m.features = static_cast<std::uint16_t>(c.u(2));
  return m;
}

// Both kinds of range share one layout: two ids, time, range, sigma.
struct RangeRecord {
  std::uint32_t a, b;
  double t, z, sigma;
};

void encodeRange(std::vector<std::uint8_t>& o, const RangeRecord& r) {
  putU32(o, r.a);
  putU32(o, r.b);
  putF64(o, r.t);
  putF64(o, r.z);
  putF64(o, r.sigma);
}

RangeRecord decodeRange(Cursor c) {
  RangeRecord r{};
  r.a = c.u32();
  r.b = c.u32();
  r.t = c.f64();
  r.z = c.f64();
  r.sigma = c.f64();
  return r;
}

void fnv(std::uint64_t& h, const void* data, std::size_t n) {
  const auto* b = static_cast<const std::uint8_t*>(data);
  for (std::size_t i = 0; i < n; ++i) {
    h ^= b[i];
    h *= 0x100000001b3ull;
  }
}
void fnvF64(std::uint64_t& h, double d) {
  std::vector<std::uint8_t> b;
  putF64(b, d);
  fnv(h, b.data(), b.size());
}
void fnvU32(std::uint64_t& h, std::uint32_t v) {
  std::vector<std::uint8_t> b;
  putU32(b, v);
  fnv(h, b.data(), b.size());
}

std::string errnoText(const std::string& what, const std::string& path) {
  return what + " " + path + ": " + std::system_category().message(errno);
}

}  // namespace

std::uint32_t crc32(const std::uint8_t* data, std::size_t n) {
  std::uint32_t c = 0xFFFFFFFFu;
  for (std::size_t i = 0; i < n; ++i) c = kCrcTable[(c ^ data[i]) & 0xFFu] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

std::uint64_t journalFingerprint(fusion::AgentId agent, const std::vector<fusion::AgentSetup>& setups,
                                 const std::vector<fusion::Anchor>& anchors, const std::string& data_tag) {
  std::uint64_t h = 0xcbf29ce484222325ull;
  fnvU32(h, agent);
  for (const auto& s : setups) {
    fnvU32(h, s.id);
    double p[8];
    s.S_G_L.toParams(p);
    for (double v : p) fnvF64(h, v);
    for (int i = 0; i < 3; ++i) fnvF64(h, s.l_C_ant(i));
    for (int i = 0; i < 7; ++i) fnvF64(h, s.info_prior(i, i));
  }
  for (const auto& a : anchors) {
    fnvU32(h, a.id);
    for (int i = 0; i < 3; ++i) fnvF64(h, a.p_G_anc(i));
  }
  fnv(h, data_tag.data(), data_tag.size());
  return h;
}

void encodeHeader(std::vector<std::uint8_t>& out, fusion::AgentId agent, std::uint64_t fingerprint, double epoch,
                  std::uint32_t version) {
  const std::size_t start = out.size();
  out.insert(out.end(), std::begin(kMagic), std::end(kMagic));
  putU32(out, version);
  putU32(out, agent);
  putU64(out, fingerprint);
  putF64(out, epoch);
  putU32(out, crc32(out.data() + start, out.size() - start));
}

void encodeEntry(std::vector<std::uint8_t>& out, const JournalEntry& e) {
  const std::size_t start = out.size();
  std::vector<std::uint8_t> payload;
  std::uint8_t kind = 0;
  if (const auto* kf = std::get_if<fusion::KeyframeMeasurement>(&e.value)) {
    kind = kKeyframe;
    encodeKeyframe(payload, *kf);
  } else if (const auto* ir = std::get_if<fusion::InterRangeMeasurement>(&e.value)) {
    kind = kInter;
    encodeRange(payload, {ir->agent_a, ir->agent_b, ir->t, ir->Z_a_b, ir->sigma});
  } else {
    const auto& ar = std::get<fusion::AnchorRangeMeasurement>(e.value);
    kind = kAnchor;
    encodeRange(payload, {ar.agent, ar.anchor, ar.t, ar.Z_a_anc, ar.sigma});
  }
  putU8(out, kind);
  putU32(out, e.from);
  putU32(out, static_cast<std::uint32_t>(payload.size()));
  out.insert(out.end(), payload.begin(), payload.end());
  putU32(out, crc32(out.data() + start, out.size() - start));
}

void encodeStatus(std::vector<std::uint8_t>& out, const JournalStatus& s) {
  const std::size_t start = out.size();
  putU8(out, kStatus);
  putU32(out, s.status.agent);
  putU32(out, static_cast<std::uint32_t>(kStatusPayload));
  putU32(out, s.status.keyframes);
  putU32(out, s.status.inter_ranges);
  putU32(out, s.status.anchor_ranges);
  putU8(out, static_cast<std::uint8_t>((s.status.done ? kDone : 0) | (s.status.complete ? kComplete : 0)));
  putU32(out, crc32(out.data() + start, out.size() - start));
}

JournalDecode decodeJournal(const std::uint8_t* data, std::size_t n) {
  JournalDecode d;
  if (n < kJournalHeaderBytes) {
    d.header = JournalDecode::Header::kTooShort;
    return d;
  }
  if (std::memcmp(data, kMagic, sizeof kMagic) != 0) {
    d.header = JournalDecode::Header::kNotAJournal;
    return d;
  }
  Cursor h{data + sizeof kMagic};
  const std::uint32_t version = d.version = h.u32();
  d.agent = h.u32();
  d.fingerprint = h.u(8);
  d.epoch = h.f64();
  if (h.u32() != crc32(data, kJournalHeaderBytes - 4)) {
    d.header = JournalDecode::Header::kBadCrc;
    return d;
  }
  if (version < 1 || version > kJournalVersion) {
    d.header = JournalDecode::Header::kBadVersion;
    return d;
  }
  if (!(std::isfinite(d.epoch) && d.epoch >= 0.0)) {  // found by fuzzing: a NaN epoch
    d.header = JournalDecode::Header::kBadEpoch;
    return d;
  }
  std::size_t off = kJournalHeaderBytes;
  d.good_bytes = off;
  while (off < n) {
    const std::size_t left = n - off;
    if (left < kRecordOverhead) {
      d.torn = true;
      break;
    }
    Cursor c{data + off};
    const auto kind = static_cast<std::uint8_t>(c.u(1));
    const std::uint32_t from = c.u32();
    const std::uint32_t len = c.u32();
    const bool known = kind == kKeyframe || kind == kInter || kind == kAnchor || (kind == kStatus && version >= 2);
    const std::size_t expect = kind == kKeyframe ? kKeyframePayload : kind == kStatus ? kStatusPayload : kRangePayload;
    if (!known || len != expect) {
      d.damage = "record at byte " + std::to_string(off) + ": unknown kind " + std::to_string(kind) +
                 " or payload length " + std::to_string(len);
      break;
    }
    if (left < kRecordOverhead + len) {
      d.torn = true;
      break;
    }
    Cursor tail{data + off + 9 + len};
    if (tail.u32() != crc32(data + off, 9 + len)) {
      d.damage = "record at byte " + std::to_string(off) + ": checksum mismatch";
      break;
    }
    Cursor p{data + off + 9};
    if (kind == kStatus) {
      JournalStatus s;
      s.status.agent = from;
      s.status.keyframes = p.u32();
      s.status.inter_ranges = p.u32();
      s.status.anchor_ranges = p.u32();
      const auto flags = static_cast<std::uint8_t>(p.u(1));
      if ((flags & ~(kDone | kComplete)) != 0) {  // it would encode to other bytes: damage
        d.damage = "record at byte " + std::to_string(off) + ": a status with unknown flags";
        break;
      }
      s.status.done = (flags & kDone) != 0;
      s.status.complete = (flags & kComplete) != 0;
      s.entries_before = d.entries.size();
      d.statuses.push_back(s);
      off += kRecordOverhead + len;
      d.good_bytes = off;
      continue;
    }
    JournalEntry e;
    e.from = from;
    if (kind == kKeyframe) {
      e.value = decodeKeyframe(p);
    } else {
      const RangeRecord r = decodeRange(p);
      if (kind == kInter)
        e.value = fusion::InterRangeMeasurement{r.a, r.b, r.t, r.z, r.sigma};
      else
        e.value = fusion::AnchorRangeMeasurement{r.a, r.b, r.t, r.z, r.sigma};
    }
    d.entries.push_back(std::move(e));
    off += kRecordOverhead + len;
    d.good_bytes = off;
  }
  return d;
}

const char* headerProblem(JournalDecode::Header h) {
  using H = JournalDecode::Header;
  return h == H::kTooShort     ? "too short for a journal header"
         : h == H::kNotAJournal ? "not a CoVOR journal"
         : h == H::kBadVersion  ? "a journal format this build does not read"
         : h == H::kBadEpoch    ? "a journal header with an impossible epoch"
                                : "a damaged journal header";
}

namespace {

// The header goes to a new file in one write() and a sync, before any record.
// A file no longer than a header that is a cut-off or zero-filled header (a
// power loss while the journal was created) holds no measurement: it is set
// aside and a new journal started, so that a restart is not refused.
bool cutOffHeader(const std::vector<std::uint8_t>& b) {
  if (b.empty() || b.size() > kJournalHeaderBytes) return false;
  const bool zeros = std::all_of(b.begin(), b.end(), [](std::uint8_t x) { return x == 0; });
  return zeros || std::memcmp(b.data(), kMagic, std::min(b.size(), sizeof kMagic)) == 0;
}

std::vector<std::uint8_t> readPrefix(const std::string& path, std::size_t n) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw JournalError(errnoText("journal: cannot read", path));
  std::vector<std::uint8_t> b(n);
  in.read(reinterpret_cast<char*>(b.data()), static_cast<std::streamsize>(b.size()));
  b.resize(static_cast<std::size_t>(in.gcount()));
  return b;
}
}  // namespace

JournalDecode readJournal(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec))
    throw JournalError("journal " + path + ": " + (std::filesystem::exists(path, ec) ? "not a regular file" : "no such file"),
                       JournalError::Kind::kRefused);
  std::ifstream in(path, std::ios::binary);
  if (!in) throw JournalError(errnoText("journal: cannot read", path));
  const std::vector<std::uint8_t> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) throw JournalError(errnoText("journal: cannot read", path));
  return decodeJournal(bytes.data(), bytes.size());
}

std::optional<JournalHeader> readJournalHeader(const std::string& path) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!fs::exists(path, ec)) return std::nullopt;
  if (!fs::is_regular_file(path, ec)) throw JournalError("journal " + path + ": not a regular file", JournalError::Kind::kRefused);
  const auto b = readPrefix(path, kJournalHeaderBytes + 1);
  if (b.empty()) return std::nullopt;
  const JournalDecode d = decodeJournal(b.data(), std::min(b.size(), kJournalHeaderBytes));
  // A cut-off header is no journal yet: the writer sets it aside and starts one.
  if (d.header != JournalDecode::Header::kOk && cutOffHeader(b)) return std::nullopt;
  if (d.header != JournalDecode::Header::kOk)
    throw JournalError("journal " + path + ": " + headerProblem(d.header) + "; move it away to start a new journal",
                         JournalError::Kind::kRefused);
  return JournalHeader{d.agent, d.fingerprint, d.epoch};
}

MissionPlan planMission(const std::optional<JournalHeader>& existing, double explicit_epoch, double start_time) {
  if (explicit_epoch > 0) return {explicit_epoch, existing && !(existing->epoch == explicit_epoch)};
  if (existing) return {existing->epoch, false};
  return {start_time, false};
}

namespace {
// The number of a kept copy from what follows its base name: "" is 1, "~<n>"
// is n (n >= 2, digits only); anything else is no copy.
std::optional<unsigned long> copyNumber(const std::string& suffix) {
  if (suffix.empty()) return 1;
  if (suffix[0] != '~' || suffix.size() < 2 || suffix[1] < '0' || suffix[1] > '9') return std::nullopt;
  char* stop = nullptr;
  const unsigned long n = std::strtoul(suffix.c_str() + 1, &stop, 10);
  if (stop != suffix.c_str() + suffix.size() || n < 2) return std::nullopt;
  return n;
}

// The files `base` (n = 1) and `base~<n>` (n >= 2) that are there: (n, path), by n.
std::vector<std::pair<unsigned long, std::string>> numberedCopies(const std::string& base) {
  namespace fs = std::filesystem;
  std::vector<std::pair<unsigned long, std::string>> out;
  const fs::path b(base);
  const fs::path dir = b.has_parent_path() ? b.parent_path() : fs::path(".");
  const std::string name0 = b.filename().string();
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string name = it->path().filename().string();
    if (name.compare(0, name0.size(), name0) != 0) continue;
    const auto n = copyNumber(name.substr(name0.size()));
    if (!n) continue;
    out.emplace_back(*n, (b.has_parent_path() ? dir / name : fs::path(name)).string());
  }
  std::sort(out.begin(), out.end());
  return out;
}
}  // namespace

std::vector<std::pair<double, std::string>> setAsideJournals(const std::string& path) {
  namespace fs = std::filesystem;
  std::vector<std::tuple<double, unsigned long, std::string>> found;  // (epoch, ~n, path)
  const fs::path p(path);
  const fs::path dir = p.has_parent_path() ? p.parent_path() : fs::path(".");
  const std::string prefix = p.filename().string() + ".epoch-";
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string name = it->path().filename().string();
    if (name.compare(0, prefix.size(), prefix) != 0 || !it->is_regular_file(ec)) continue;
    std::string tail = name.substr(prefix.size());
    const auto tilde = std::min(tail.find('~'), tail.size());
    const auto n = copyNumber(tail.substr(tilde));
    if (!n) continue;
    tail.resize(tilde);
    char* stop = nullptr;
    const double epoch = std::strtod(tail.c_str(), &stop);
    if (tail.empty() || stop != tail.c_str() + tail.size() || !std::isfinite(epoch)) continue;
    found.emplace_back(epoch, *n, (p.has_parent_path() ? dir / name : fs::path(name)).string());
  }
  std::sort(found.begin(), found.end());
  std::vector<std::pair<double, std::string>> out;
  for (auto& [epoch, n, file] : found) out.emplace_back(epoch, std::move(file));
  return out;
}

std::string unusedName(const std::string& base) {
  const auto copies = numberedCopies(base);
  return copies.empty() ? base : base + "~" + std::to_string(copies.back().first + 1);
}

std::vector<std::string> pruneNumberedCopies(const std::string& base, std::size_t keep) {
  auto copies = numberedCopies(base);
  std::vector<std::string> removed;
  for (std::size_t i = 0; i + keep < copies.size(); ++i) {  // the oldest (lowest n) first
    std::error_code ec;
    if (std::filesystem::is_regular_file(std::filesystem::symlink_status(copies[i].second, ec)) &&
        std::filesystem::remove(copies[i].second, ec))
      removed.push_back(copies[i].second);
  }
  return removed;
}

std::string setAsideName(const std::string& path, double epoch) {
  char e[48];
  std::snprintf(e, sizeof e, "%.3f", epoch);
  return unusedName(path + ".epoch-" + e);
}

std::vector<SetAsideRemoval> pruneSetAsideJournals(const std::string& path, std::size_t keep,
                                                   const std::string& newest) {
  auto all = setAsideJournals(path);
  if (keep > 0) {  // the newest stays, whatever its epoch: one place fewer for the others
    const auto it = std::find_if(all.begin(), all.end(), [&](const auto& e) { return e.second == newest; });
    if (it != all.end()) {
      all.erase(it);
      --keep;
    }
  }
  std::vector<SetAsideRemoval> out;
  if (all.size() <= keep) return out;
  all.resize(all.size() - keep);  // the oldest
  for (const auto& [epoch, file] : all) {
    std::error_code ec;
    std::filesystem::remove(file, ec);
    out.push_back({epoch, file, ec ? ec.message() : std::string()});
  }
  return out;
}

JournalPreview previewJournal(const std::string& path, fusion::AgentId agent, std::uint64_t fingerprint,
                              double explicit_epoch, std::size_t keep_missions) {
  using O = JournalPreview::Outcome;
  std::optional<JournalHeader> h;
  try {
    h = readJournalHeader(path);
  } catch (const JournalError& e) {
    return {e.kind() == JournalError::Kind::kRefused ? O::kRefused : O::kNew,
            std::string(e.what()) + (e.kind() == JournalError::Kind::kRefused ? ": a start is refused (exit 2)" : "")};
  }
  if (!h) return {O::kNew, "journal " + path + ": none yet; a start begins a new one"};
  if (h->agent != agent)
    return {O::kRefused, "journal " + path + " belongs to agent " + std::to_string(h->agent) +
                             ": a start is refused (exit 2); move it away, or point \"journal/path\" elsewhere"};
  if (h->fingerprint != fingerprint)
    return {O::kRefused, "journal " + path +
                             " belongs to another swarm set-up (agents, anchors, sources or scenario): a start is "
                             "refused (exit 2); move it away, or point \"journal/path\" elsewhere"};
  JournalDecode d;
  try {
    d = readJournal(path);
  } catch (const JournalError& e) {
    return {O::kNew, e.what()};  // it was there a moment ago: I/O, which a start meets too
  }
  char epoch[32];
  std::snprintf(epoch, sizeof epoch, "%.3f", h->epoch);
  const std::size_t n_st = d.statuses.size();
  std::string holds = "journal " + path + ": " + std::to_string(d.entries.size()) +
                      " measurements of the mission of epoch " + epoch +
                      (n_st == 0 ? std::string()
                                 : ", with " + std::to_string(n_st) + (n_st == 1 ? " status" : " statuses")) +
                      (d.version < kJournalVersion ? " (format 1, which keeps no status)" : "");
  if (d.torn) holds += ", a cut-off last record (dropped at the start)";
  if (!d.damage.empty()) holds += ", damage after byte " + std::to_string(d.good_bytes) + " (" + d.damage + ")";
  if (planMission(h, explicit_epoch, 0.0).set_aside) {
    // The set-aside journals after this one joins them, and what keep_missions removes.
    const std::size_t kept = setAsideJournals(path).size() + 1;
    const std::size_t removed = kept > keep_missions ? kept - keep_missions : 0;
    return {O::kNewMission,
            holds + "; the epoch given is another: a start sets it aside and begins a new mission" +
                (removed == 0 ? std::string()
                              : ", and removes the " + std::to_string(removed) + " oldest of the earlier missions' " +
                                    std::to_string(kept) + " journals (journal/keep_missions " +
                                    std::to_string(keep_missions) + ")")};
  }
  return {O::kContinue, holds + "; a start continues it"};
}

JournalWriter::JournalWriter(const std::string& path, fusion::AgentId agent, std::uint64_t fingerprint, double epoch,
                             JournalLoad* loaded, const JournalLimits& limits)
    : path_(path), limits_(limits) {
  namespace fs = std::filesystem;
  JournalLoad load;
  std::error_code ec;
  const fs::path p(path);
  if (p.has_parent_path()) fs::create_directories(p.parent_path(), ec);
  if (ec) throw JournalError("journal: cannot create the directory of " + path + ": " + ec.message());
  if (fs::exists(p, ec)) {
    if (!fs::is_regular_file(p, ec)) throw JournalError("journal " + path + ": not a regular file", JournalError::Kind::kRefused);
    std::ifstream in(path, std::ios::binary);
    if (!in) throw JournalError(errnoText("journal: cannot read", path));
    const std::vector<std::uint8_t> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    JournalDecode d = decodeJournal(bytes.data(), bytes.size());
    using H = JournalDecode::Header;
    // The damaged file, kept whole beside the journal for inspection.
    const auto keepDamagedCopy = [&] {
      load.damaged_copy = unusedName(path + ".damaged");
      fs::copy_file(p, load.damaged_copy, ec);
      if (ec) throw JournalError("journal: cannot keep " + load.damaged_copy + ": " + ec.message());
      load.damaged_removed = pruneNumberedCopies(path + ".damaged", kKeptDamagedCopies);
    };
    if (d.header == H::kTooShort && bytes.empty()) {
      load.created = true;  // an empty file (e.g. created, then killed): start it
    } else if (d.header != H::kOk && cutOffHeader(bytes)) {
      load.created = true;
      load.damaged_bytes = bytes.size();
      load.damage = "a cut-off journal header (" + std::to_string(bytes.size()) +
                    " bytes, no measurement), from a start that was interrupted; a new journal started";
      keepDamagedCopy();
      fs::resize_file(p, 0, ec);
      if (ec) throw JournalError("journal: cannot truncate " + path + ": " + ec.message());
    } else if (d.header != H::kOk) {
      throw JournalError("journal " + path + ": " + headerProblem(d.header) + "; move it away to start a new journal",
                         JournalError::Kind::kRefused);
    } else if (d.agent != agent || d.fingerprint != fingerprint || !(d.epoch == epoch)) {
      throw JournalError("journal " + path + " belongs to " +
                         (d.agent != agent         ? "agent " + std::to_string(d.agent)
                          : d.fingerprint != fingerprint ? std::string("another swarm set-up (agents, anchors or scenario)")
                                                         : std::string("another mission (epoch)")) +
                         "; move it away to start a new journal, or point \"journal/path\" elsewhere",
                         JournalError::Kind::kRefused);
    } else {
      load.entries = std::move(d.entries);
      load.statuses = std::move(d.statuses);
      load.version = version_ = d.version;
      const std::uint64_t rest = bytes.size() - d.good_bytes;
      if (!d.damage.empty()) {
        load.damaged_bytes = rest;
        load.damage = d.damage;
        // Keep the damaged file for inspection; continue with its good prefix.
        keepDamagedCopy();
      } else if (d.torn) {
        load.torn_bytes = rest;
      }
      if (rest > 0) {
        fs::resize_file(p, d.good_bytes, ec);
        if (ec) throw JournalError("journal: cannot truncate " + path + ": " + ec.message());
      }
    }
  } else {
    load.created = true;
  }
  fd_ = ::open(path.c_str(), O_WRONLY | O_APPEND | O_CREAT | O_CLOEXEC, 0644);
  if (fd_ < 0) throw JournalError(errnoText("journal: cannot open", path));
  struct stat st {};
  if (::fstat(fd_, &st) == 0) bytes_ = static_cast<std::uint64_t>(st.st_size);
  if (load.created) {
    // On a full disk the header waits in memory with the first records, and
    // the agent starts all the same; a failed sync stops the journal (throw).
    encodeHeader(buf_, agent, fingerprint, epoch);
    if (!flush(true) && stopped_) throw JournalError("journal: " + error_);
  }
  if (loaded) *loaded = std::move(load);
}

JournalWriter::~JournalWriter() {
  if (fd_ >= 0) {
    flush(true);
    ::close(fd_);
  }
}

bool JournalWriter::buffer(bool status, const std::function<void(std::vector<std::uint8_t>&)>& encode) {
  if (stopped_) {
    lost_ += status ? 0 : 1;
    return false;
  }
  const std::size_t before = buf_.size();
  encode(buf_);
  if (!error_.empty() && buf_.size() > limits_.max_pending_bytes) {  // the disk has been failing for long
    buf_.resize(before);
    lost_ += status ? 0 : 1;
    return false;
  }
  ++buffered_records_;
  buffered_statuses_ += status ? 1 : 0;
  return true;
}

void JournalWriter::append(const JournalEntry& e) {
  buffer(false, [&](std::vector<std::uint8_t>& b) { encodeEntry(b, e); });
}

bool JournalWriter::appendStatus(const JournalStatus& s) {
  if (version_ < 2) return false;
  return buffer(true, [&](std::vector<std::uint8_t>& b) { encodeStatus(b, s); });
}

void JournalWriter::stop(const std::string& why) {
  error_ = why;
  stopped_ = true;
  lost_ += buffered_records_ - buffered_statuses_;
  buf_.clear();
  buffered_records_ = buffered_statuses_ = 0;
}

bool JournalWriter::writeBuffer() {
  std::size_t done = 0;
  while (done < buf_.size()) {
    const ssize_t w = ::write(fd_, buf_.data() + done, buf_.size() - done);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) {
      if (w == 0) errno = EIO;
      if (error_.empty()) ++failures_;
      error_ = errnoText("cannot write", path_);
      // A part of a record at the end would be a torn tail under every record
      // written after it, i.e. damage: cut it off, or write nothing more.
      if (done > 0 && ::ftruncate(fd_, static_cast<off_t>(bytes_)) != 0)
        stop(error_ + "; " + errnoText("cannot cut off the partial record of", path_));
      return false;
    }
    done += static_cast<std::size_t>(w);
  }
  bytes_ += buf_.size();
  written_ += buffered_records_ - buffered_statuses_;
  statuses_written_ += buffered_statuses_;
  buf_.clear();
  buffered_records_ = buffered_statuses_ = 0;
  error_.clear();
  return true;
}

bool JournalWriter::flush(bool sync) {
  if (stopped_) return false;
  const auto now = std::chrono::steady_clock::now();
  if (!error_.empty() && !sync && now - last_attempt_ < std::chrono::duration<double>(limits_.retry_period_s))
    return false;
  last_attempt_ = now;
  if (!writeBuffer()) return false;
  if (sync && ::fdatasync(fd_) != 0) {
    ++failures_;
    stop(errnoText("cannot sync", path_));
    return false;
  }
  if (sync) synced_ = written_;
  return true;
}

}  // namespace covor::agent
