// The measurement journal: exact round trips, a torn tail, damage, a journal
// of another set-up, and a graph rebuilt from it equal to the original.
#include <gtest/gtest.h>

#include <sys/resource.h>

#include <cmath>
#include <csignal>
#include <cstring>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <random>

#include "covor/agent/journal.h"
#include "covor/agent/output_files.h"
#include "covor/vo/trajectory_io.h"
#include "covor/fusion/swarm_graph.h"

namespace covor::agent {
namespace {

namespace fs = std::filesystem;

bool bitEqual(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

std::vector<JournalEntry> sampleEntries(std::uint64_t seed, int n) {
  std::printf("journal sample seed %llu\n", static_cast<unsigned long long>(seed));
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> g;
  std::vector<JournalEntry> v;
  for (int i = 0; i < n; ++i) {
    const int kind = i % 3;
    if (kind == 0) {
      fusion::KeyframeMeasurement m;
      m.agent = 1 + static_cast<fusion::AgentId>(i % 4);
      m.id = static_cast<fusion::KeyframeId>(i);
      m.t = 0.1 * i + 1e-7 * g(rng);
      m.S_L_Ck = fusion::Sim3d::exp(fusion::Vec7::Random());
      fusion::Mat7 A = fusion::Mat7::Random();
      m.info_odom = fusion::symmetrised(A * A.transpose() + fusion::Mat7::Identity());
      m.features = static_cast<std::uint16_t>(i * 7);
      v.push_back({m, m.agent});
    } else if (kind == 1) {
      v.push_back({fusion::InterRangeMeasurement{1, 3, 0.37 * i, 20 + g(rng), 0.15}, 3});
    } else {
      v.push_back({fusion::AnchorRangeMeasurement{2, 0, 0.41 * i, 80 + g(rng), 0.15}, 2});
    }
  }
  // Values the graph would reject must still round-trip (it rejects them again).
  v.push_back({fusion::InterRangeMeasurement{1, 2, std::numeric_limits<double>::quiet_NaN(), -1.0,
                                             std::numeric_limits<double>::infinity()},
               1});
  return v;
}

void expectSame(const JournalEntry& a, const JournalEntry& b) {
  ASSERT_EQ(a.value.index(), b.value.index());
  EXPECT_EQ(a.from, b.from);
  if (const auto* ka = std::get_if<fusion::KeyframeMeasurement>(&a.value)) {
    const auto& kb = std::get<fusion::KeyframeMeasurement>(b.value);
    EXPECT_EQ(ka->agent, kb.agent);
    EXPECT_EQ(ka->id, kb.id);
    EXPECT_TRUE(bitEqual(ka->t, kb.t));
    double pa[8], pb[8];
    ka->S_L_Ck.toParams(pa);
    kb.S_L_Ck.toParams(pb);
    for (int i = 0; i < 8; ++i) EXPECT_TRUE(bitEqual(pa[i], pb[i]));
    for (int i = 0; i < 49; ++i) EXPECT_TRUE(bitEqual(ka->info_odom.data()[i], kb.info_odom.data()[i]));
    EXPECT_EQ(ka->features, kb.features);
  } else if (const auto* ia = std::get_if<fusion::InterRangeMeasurement>(&a.value)) {
    const auto& ib = std::get<fusion::InterRangeMeasurement>(b.value);
    EXPECT_EQ(ia->agent_a, ib.agent_a);
    EXPECT_EQ(ia->agent_b, ib.agent_b);
    EXPECT_TRUE(bitEqual(ia->t, ib.t) && bitEqual(ia->Z_a_b, ib.Z_a_b) && bitEqual(ia->sigma, ib.sigma));
  } else {
    const auto& aa = std::get<fusion::AnchorRangeMeasurement>(a.value);
    const auto& ab = std::get<fusion::AnchorRangeMeasurement>(b.value);
    EXPECT_EQ(aa.agent, ab.agent);
    EXPECT_EQ(aa.anchor, ab.anchor);
    EXPECT_TRUE(bitEqual(aa.t, ab.t) && bitEqual(aa.Z_a_anc, ab.Z_a_anc) && bitEqual(aa.sigma, ab.sigma));
  }
}

std::vector<std::uint8_t> encodeAll(const std::vector<JournalEntry>& es, fusion::AgentId agent = 2,
                                    std::uint64_t fp = 77) {
  std::vector<std::uint8_t> b;
  encodeHeader(b, agent, fp, 1.5e9);
  for (const auto& e : es) encodeEntry(b, e);
  return b;
}

TEST(JournalCodec, RoundTripsBitForBit) {
  const auto es = sampleEntries(11, 60);
  const auto b = encodeAll(es);
  const JournalDecode d = decodeJournal(b.data(), b.size());
  ASSERT_EQ(d.header, JournalDecode::Header::kOk);
  EXPECT_EQ(d.agent, 2u);
  EXPECT_EQ(d.fingerprint, 77u);
  EXPECT_FALSE(d.torn);
  EXPECT_TRUE(d.damage.empty());
  EXPECT_EQ(d.good_bytes, b.size());
  ASSERT_EQ(d.entries.size(), es.size());
  for (std::size_t i = 0; i < es.size(); ++i) expectSame(es[i], d.entries[i]);
}

TEST(JournalCodec, Crc32MatchesTheStandardCheckValue) {
  const char* s = "123456789";
  EXPECT_EQ(crc32(reinterpret_cast<const std::uint8_t*>(s), 9), 0xCBF43926u);
}

TEST(JournalCodec, EveryCutIsATornTailThatKeepsTheWholeRecords) {
  const auto es = sampleEntries(12, 9);
  const auto b = encodeAll(es);
  // Record boundaries from the encoder.
  std::vector<std::size_t> ends;
  {
    std::vector<std::uint8_t> x;
    encodeHeader(x, 2, 77, 1.5e9);
    for (const auto& e : es) {
      encodeEntry(x, e);
      ends.push_back(x.size());
    }
  }
  for (std::size_t n = kJournalHeaderBytes; n < b.size(); ++n) {
    const JournalDecode d = decodeJournal(b.data(), n);
    ASSERT_EQ(d.header, JournalDecode::Header::kOk) << n;
    std::size_t whole = 0;
    while (whole < ends.size() && ends[whole] <= n) ++whole;
    EXPECT_EQ(d.entries.size(), whole) << "cut at " << n;
    EXPECT_EQ(d.good_bytes, whole ? ends[whole - 1] : kJournalHeaderBytes);
    EXPECT_EQ(d.torn, d.good_bytes != n) << n;
    EXPECT_TRUE(d.damage.empty()) << n << ": " << d.damage;
  }
}

struct FlipTally {
  std::size_t damaged = 0, torn = 0;
};

// Flips bit 0, then bit `high`, of each byte after the header of `b`, one at
// a time: what decodes must be exactly a prefix of what was written (`es`
// and `sts`), never all of it, and never a wrong value.
void flipEachByte(const std::vector<std::uint8_t>& b, int high, const std::vector<JournalEntry>& es,
                  const std::vector<JournalStatus>& sts, FlipTally& tally) {
  for (std::size_t i = kJournalHeaderBytes; i < b.size(); ++i) {
    for (int bit : {0, high}) {
      auto c = b;
      c[i] ^= static_cast<std::uint8_t>(1u << bit);
      const JournalDecode d = decodeJournal(c.data(), c.size());
      ASSERT_EQ(d.header, JournalDecode::Header::kOk);
      ASSERT_LT(d.entries.size() + d.statuses.size(), es.size() + sts.size()) << "byte " << i;
      ASSERT_LE(d.statuses.size(), sts.size()) << "byte " << i;
      for (std::size_t k = 0; k < d.entries.size(); ++k) expectSame(es[k], d.entries[k]);
      for (std::size_t k = 0; k < d.statuses.size(); ++k) ASSERT_TRUE(d.statuses[k] == sts[k]) << "byte " << i;
      tally.damaged += !d.damage.empty();
      tally.torn += d.torn;
    }
  }
}

TEST(JournalCodec, AFlippedBitIsDamageNeverAWrongValue) {
  const auto es = sampleEntries(13, 9);
  FlipTally t;
  flipEachByte(encodeAll(es), 5, es, {}, t);
  std::printf("flipped bits: %zu damage, %zu read as a torn tail (a length field made longer)\n", t.damaged, t.torn);
  EXPECT_GT(t.damaged, 0u);
}

TEST(JournalCodec, HeadersThatAreNotOursAreRecognised) {
  auto b = encodeAll({});
  EXPECT_EQ(decodeJournal(b.data(), 10).header, JournalDecode::Header::kTooShort);
  auto c = b;
  c[0] = 'X';
  EXPECT_EQ(decodeJournal(c.data(), c.size()).header, JournalDecode::Header::kNotAJournal);
  c = b;
  c[13] ^= 1;  // agent id
  EXPECT_EQ(decodeJournal(c.data(), c.size()).header, JournalDecode::Header::kBadCrc);
  // A valid checksum over an impossible epoch (found by fuzzing: a NaN epoch
  // was taken, and a daemon without an epoch of its own would have adopted it).
  for (double e : {std::numeric_limits<double>::quiet_NaN(), -1.0, std::numeric_limits<double>::infinity()}) {
    std::vector<std::uint8_t> h;
    encodeHeader(h, 2, 77, e);
    EXPECT_EQ(decodeJournal(h.data(), h.size()).header, JournalDecode::Header::kBadEpoch) << e;
  }
}

std::vector<JournalStatus> sampleStatuses() {
  std::vector<JournalStatus> v;
  for (std::uint32_t i = 0; i < 4; ++i)
    v.push_back({PeerStatus{1 + i % 3, 100 + i, 7 * i, 3 * i, true, i % 2 == 1}, 0});
  return v;
}

// Measurements with a peer status after every third, as a journal holds them.
std::vector<std::uint8_t> encodeMixed(const std::vector<JournalEntry>& es, std::vector<JournalStatus>& sts,
                                      std::uint32_t version = kJournalVersion) {
  std::vector<std::uint8_t> b;
  encodeHeader(b, 2, 77, 1.5e9, version);
  std::size_t k = 0;
  for (std::size_t i = 0; i < es.size(); ++i) {
    encodeEntry(b, es[i]);
    if (i % 3 == 2 && k < sts.size()) {
      sts[k].entries_before = i + 1;
      encodeStatus(b, sts[k++]);
    }
  }
  sts.resize(k);
  return b;
}

TEST(JournalCodec, PeerStatusesRoundTripInTheirPlaceAndAFlippedBitNeverGivesAWrongOne) {
  const auto es = sampleEntries(16, 12);
  auto sts = sampleStatuses();
  const auto b = encodeMixed(es, sts);
  ASSERT_EQ(sts.size(), 4u);
  const JournalDecode d = decodeJournal(b.data(), b.size());
  ASSERT_EQ(d.header, JournalDecode::Header::kOk);
  EXPECT_EQ(d.version, kJournalVersion);
  EXPECT_EQ(d.good_bytes, b.size());
  ASSERT_EQ(d.entries.size(), es.size());
  ASSERT_EQ(d.statuses.size(), sts.size());
  for (std::size_t i = 0; i < sts.size(); ++i) {
    EXPECT_TRUE(d.statuses[i] == sts[i]) << i;
    EXPECT_EQ(d.statuses[i].entries_before, sts[i].entries_before) << i;
  }
  FlipTally t;
  flipEachByte(b, 6, es, sts, t);
  EXPECT_GT(t.damaged, 0u);
}

TEST(JournalCodec, AFormat1JournalIsReadAndHasNoPlaceForAPeerStatus) {
  const auto es = sampleEntries(17, 6);
  std::vector<std::uint8_t> b;
  encodeHeader(b, 2, 77, 1.5e9, 1);
  for (const auto& e : es) encodeEntry(b, e);
  JournalDecode d = decodeJournal(b.data(), b.size());
  ASSERT_EQ(d.header, JournalDecode::Header::kOk);
  EXPECT_EQ(d.version, 1u);
  EXPECT_EQ(d.entries.size(), es.size());
  // A status record in a format-1 file is no record of that format: damage.
  encodeStatus(b, sampleStatuses().front());
  d = decodeJournal(b.data(), b.size());
  EXPECT_EQ(d.entries.size(), es.size());
  EXPECT_TRUE(d.statuses.empty());
  EXPECT_NE(d.damage.find("unknown kind 4"), std::string::npos) << d.damage;
  // A newer format than this build's is refused, not guessed at.
  std::vector<std::uint8_t> h;
  encodeHeader(h, 2, 77, 1.5e9, kJournalVersion + 1);
  EXPECT_EQ(decodeJournal(h.data(), h.size()).header, JournalDecode::Header::kBadVersion);
  h.clear();
  encodeHeader(h, 2, 77, 1.5e9, 0);
  EXPECT_EQ(decodeJournal(h.data(), h.size()).header, JournalDecode::Header::kBadVersion);
}

TEST(JournalCodec, FingerprintSeesTheSetUp) {
  fusion::AgentSetup a, b;
  a.id = 1;
  b.id = 2;
  b.S_G_L = fusion::Sim3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(10, 0, 0), 0.0);
  fusion::Anchor anc;
  anc.p_G_anc = Eigen::Vector3d(-50, -10, 150);
  const auto f0 = journalFingerprint(1, {a, b}, {anc}, "seed=1");
  EXPECT_EQ(f0, journalFingerprint(1, {a, b}, {anc}, "seed=1"));
  EXPECT_NE(f0, journalFingerprint(2, {a, b}, {anc}, "seed=1"));
  EXPECT_NE(f0, journalFingerprint(1, {a, b}, {anc}, "seed=2"));
  EXPECT_NE(f0, journalFingerprint(1, {a, b}, {}, "seed=1"));
  b.S_G_L = fusion::Sim3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(10, 0, 1e-9), 0.0);
  EXPECT_NE(f0, journalFingerprint(1, {a, b}, {anc}, "seed=1"));
}

TEST(JournalMission, AnEpochNamesTheMissionAndARestartWithoutOneContinues) {
  const JournalHeader h{3, 99, 1.5e9};
  // An explicit epoch: the same mission goes on; another one sets the old journal aside.
  EXPECT_EQ(planMission(h, 1.5e9, 2e9).epoch, 1.5e9);
  EXPECT_FALSE(planMission(h, 1.5e9, 2e9).set_aside);
  EXPECT_EQ(planMission(h, 1.7e9, 2e9).epoch, 1.7e9);
  EXPECT_TRUE(planMission(h, 1.7e9, 2e9).set_aside);
  // No epoch: the journal's clock, or the start time when there is no journal.
  EXPECT_EQ(planMission(h, 0.0, 2e9).epoch, 1.5e9);
  EXPECT_FALSE(planMission(h, 0.0, 2e9).set_aside);
  EXPECT_EQ(planMission(std::nullopt, 0.0, 2e9).epoch, 2e9);
  EXPECT_FALSE(planMission(std::nullopt, 1.7e9, 2e9).set_aside);
}

class JournalFile : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("covor_journal_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    path_ = (dir_ / "sub" / "journal.covor").string();
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::vector<std::uint8_t> bytes() const {
    std::ifstream in(path_, std::ios::binary);
    return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
  }
  // Opens the journal again, as a restart does, and expects exactly `es` in
  // their order, with nothing torn or damaged.
  void expectJournalHolds(const std::vector<JournalEntry>& es) const {
    JournalLoad l;
    JournalWriter w(path_, 3, 99, 1.5e9, &l);
    EXPECT_FALSE(l.created);
    ASSERT_EQ(l.entries.size(), es.size());
    for (std::size_t i = 0; i < es.size(); ++i) expectSame(es[i], l.entries[i]);
    EXPECT_EQ(l.torn_bytes + l.damaged_bytes, 0u);
  }
  fs::path dir_;
  std::string path_;
};

TEST_F(JournalFile, RestartRestoresEverythingAndAppends) {
  const auto es = sampleEntries(14, 30);
  {
    JournalLoad l;
    JournalWriter w(path_, 3, 99, 1.5e9, &l);
    EXPECT_TRUE(l.created);
    EXPECT_TRUE(l.entries.empty());
    for (std::size_t i = 0; i < 20; ++i) w.append(es[i]);
    ASSERT_TRUE(w.flush());
    EXPECT_EQ(w.recordsWritten(), 20u);
  }
  {
    JournalLoad l;
    JournalWriter w(path_, 3, 99, 1.5e9, &l);
    EXPECT_FALSE(l.created);
    ASSERT_EQ(l.entries.size(), 20u);
    for (std::size_t i = 20; i < es.size(); ++i) w.append(es[i]);
  }  // the destructor flushes
  expectJournalHolds(es);
}

TEST_F(JournalFile, PeerStatusesAreRestoredAndAFormat1JournalIsContinuedAsFormat1) {
  const auto es = sampleEntries(18, 6);
  const auto sts = sampleStatuses();
  {
    JournalLoad l;
    JournalWriter w(path_, 3, 99, 1.5e9, &l);
    EXPECT_EQ(w.version(), kJournalVersion);
    w.append(es[0]);
    EXPECT_TRUE(w.appendStatus(sts[0]));
    w.append(es[1]);
    EXPECT_TRUE(w.appendStatus(sts[1]));
  }
  {
    JournalLoad l;
    JournalWriter w(path_, 3, 99, 1.5e9, &l);
    EXPECT_EQ(l.version, kJournalVersion);
    ASSERT_EQ(l.entries.size(), 2u);
    ASSERT_EQ(l.statuses.size(), 2u);
    EXPECT_TRUE(l.statuses[0] == sts[0] && l.statuses[1] == sts[1]);
    EXPECT_EQ(l.statuses[1].entries_before, 2u);
  }
  // The journal of an older daemon (format 1), continued by this one.
  fs::remove(path_);
  {
    std::vector<std::uint8_t> b;
    encodeHeader(b, 3, 99, 1.5e9, 1);
    encodeEntry(b, es[0]);
    std::ofstream(path_, std::ios::binary).write(reinterpret_cast<const char*>(b.data()),
                                                 static_cast<std::streamsize>(b.size()));
  }
  {
    JournalLoad l;
    JournalWriter w(path_, 3, 99, 1.5e9, &l);
    EXPECT_EQ(l.version, 1u);
    EXPECT_EQ(w.version(), 1u);
    EXPECT_EQ(l.entries.size(), 1u);
    EXPECT_FALSE(w.appendStatus(sts[0])) << "format 1 has no place for it";
    w.append(es[1]);
  }
  JournalLoad l;
  JournalWriter w(path_, 3, 99, 1.5e9, &l);
  EXPECT_EQ(l.version, 1u);
  EXPECT_EQ(l.entries.size(), 2u);
  EXPECT_TRUE(l.statuses.empty());
  EXPECT_EQ(l.torn_bytes + l.damaged_bytes, 0u) << "still a whole format-1 journal";
}

TEST_F(JournalFile, TheJournalsOfEarlierMissionsBeyondKeepMissionsAreRemovedOldestFirst) {
  fs::create_directories(fs::path(path_).parent_path());
  const auto touch = [](const std::string& f) { std::ofstream(f) << "x"; };
  for (const char* e : {"1798181128.245", "2.500", "30.000", "abc", "1e400", ""}) touch(path_ + ".epoch-" + e);
  touch(path_ + ".damaged");
  touch(path_);
  fs::create_directories(path_ + ".epoch-7.000");  // not a file
  const auto all = setAsideJournals(path_);
  ASSERT_EQ(all.size(), 3u);
  EXPECT_EQ(all[0].second, path_ + ".epoch-2.500");
  EXPECT_EQ(all[1].first, 30.0);
  EXPECT_EQ(all[2].second, path_ + ".epoch-1798181128.245");
  EXPECT_TRUE(pruneSetAsideJournals(path_, 3).empty());
  const auto removed = pruneSetAsideJournals(path_, 1);
  ASSERT_EQ(removed.size(), 2u);
  EXPECT_EQ(removed[0].epoch, 2.5);
  EXPECT_EQ(removed[1].epoch, 30.0);
  EXPECT_TRUE(removed[0].error.empty() && removed[1].error.empty());
  for (const char* kept : {".epoch-1798181128.245", ".epoch-abc", ".epoch-1e400", ".epoch-", ".damaged", ""})
    EXPECT_TRUE(fs::exists(path_ + kept)) << kept;
  EXPECT_FALSE(fs::exists(path_ + ".epoch-2.500"));
  EXPECT_FALSE(fs::exists(path_ + ".epoch-30.000"));
  EXPECT_EQ(pruneSetAsideJournals(path_, 0).size(), 1u) << "0 keeps none";
  EXPECT_TRUE(setAsideJournals(path_).empty());
  EXPECT_TRUE(setAsideJournals((dir_ / "none" / "journal.covor").string()).empty()) << "no directory: none";
}

TEST_F(JournalFile, AJournalSetAsideReplacesNoneAndStaysWhateverTheClockSaid) {
  fs::create_directories(fs::path(path_).parent_path());
  const auto touch = [](const std::string& f) { std::ofstream(f) << "x"; };
  // A mission's epoch given again later: its name is taken, the next ~n is not.
  EXPECT_EQ(setAsideName(path_, 1798181128.2454), path_ + ".epoch-1798181128.245");
  touch(path_ + ".epoch-1798181128.245");
  EXPECT_EQ(setAsideName(path_, 1798181128.245), path_ + ".epoch-1798181128.245~2");
  touch(path_ + ".epoch-1798181128.245~2");
  EXPECT_EQ(setAsideName(path_, 1798181128.245), path_ + ".epoch-1798181128.245~3");
  for (const char* bad : {"~", "~1", "~x", "~-2", "~2x", "~+3"}) touch(path_ + ".epoch-5.000" + bad);
  auto all = setAsideJournals(path_);
  ASSERT_EQ(all.size(), 2u) << "~n with n >= 2 only";
  EXPECT_EQ(all[0].second, path_ + ".epoch-1798181128.245");
  EXPECT_EQ(all[1].second, path_ + ".epoch-1798181128.245~2");
  // A mission whose rover clock said 1970 (no real-time clock): set aside
  // last, its epoch is the oldest, and it stays with keep_missions 1.
  touch(path_ + ".epoch-0.500");
  auto removed = pruneSetAsideJournals(path_, 1, path_ + ".epoch-0.500");
  ASSERT_EQ(removed.size(), 2u);
  EXPECT_EQ(removed[0].file, path_ + ".epoch-1798181128.245");
  EXPECT_EQ(removed[1].file, path_ + ".epoch-1798181128.245~2");
  all = setAsideJournals(path_);
  ASSERT_EQ(all.size(), 1u);
  EXPECT_EQ(all[0].second, path_ + ".epoch-0.500");
  EXPECT_EQ(pruneSetAsideJournals(path_, 0, path_ + ".epoch-0.500").size(), 1u) << "0 keeps none, not even it";
}

TEST_F(JournalFile, ATornTailIsDroppedAndTheJournalGoesOn) {
  const auto es = sampleEntries(15, 6);
  {
    JournalWriter w(path_, 3, 99, 1.5e9, nullptr);
    for (const auto& e : es) w.append(e);
  }
  const auto full = bytes();
  fs::resize_file(path_, full.size() - 5);  // a kill in the middle of the last write
  {
    JournalLoad l;
    JournalWriter w(path_, 3, 99, 1.5e9, &l);
    EXPECT_EQ(l.entries.size(), es.size() - 1);
    EXPECT_GT(l.torn_bytes, 0u);
    EXPECT_EQ(l.damaged_bytes, 0u);
    w.append(es.back());
  }
  JournalLoad l;
  JournalWriter w(path_, 3, 99, 1.5e9, &l);
  ASSERT_EQ(l.entries.size(), es.size());
  for (std::size_t i = 0; i < es.size(); ++i) expectSame(es[i], l.entries[i]);
  EXPECT_EQ(l.torn_bytes, 0u);
}

TEST_F(JournalFile, DamageKeepsTheFileAndThePrefix) {
  const auto es = sampleEntries(16, 6);
  {
    JournalWriter w(path_, 3, 99, 1.5e9, nullptr);
    for (const auto& e : es) w.append(e);
  }
  // A flipped bit inside the last record's payload (a 32-byte range); the file's bytes after it.
  const auto damageLast = [this] {
    auto d = bytes();
    d[d.size() - 10] ^= 0x10;
    std::ofstream out(path_, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(d.data()), static_cast<std::streamsize>(d.size()));
    return d;
  };
  const auto b = damageLast();
  JournalLoad l;
  JournalWriter w(path_, 3, 99, 1.5e9, &l);
  EXPECT_EQ(l.entries.size(), es.size() - 1);
  EXPECT_GT(l.damaged_bytes, 0u);
  EXPECT_NE(l.damage.find("checksum"), std::string::npos) << l.damage;
  EXPECT_EQ(fs::file_size(path_ + ".damaged"), b.size());
  EXPECT_EQ(l.damaged_copy, path_ + ".damaged");
  // Damage again, later: the first copy stays, the second is ~2.
  w.append(es.back());
  w.flush(true);
  const auto b2 = damageLast();
  JournalLoad l2;
  JournalWriter w2(path_, 3, 99, 1.5e9, &l2);
  EXPECT_EQ(l2.entries.size(), es.size() - 1);
  EXPECT_EQ(l2.damaged_copy, path_ + ".damaged~2");
  EXPECT_EQ(fs::file_size(path_ + ".damaged"), b.size()) << "the first copy replaced";
  EXPECT_EQ(fs::file_size(path_ + ".damaged~2"), b2.size());
  EXPECT_TRUE(l2.damaged_removed.empty());
  // The next name comes after the highest kept, even when an older one has
  // gone; and beyond kKeptDamagedCopies the oldest go.
  fs::remove(path_ + ".damaged");
  EXPECT_EQ(unusedName(path_ + ".damaged"), path_ + ".damaged~3");
  for (int n = 3; n <= 11; ++n) std::ofstream(path_ + ".damaged~" + std::to_string(n)) << "x";  // ~2..~11: 10
  w2.append(es.back());
  w2.flush(true);
  damageLast();
  JournalLoad l3;
  JournalWriter w3(path_, 3, 99, 1.5e9, &l3);
  EXPECT_EQ(l3.damaged_copy, path_ + ".damaged~12");
  ASSERT_EQ(l3.damaged_removed.size(), 1u);
  EXPECT_EQ(l3.damaged_removed[0], path_ + ".damaged~2");
  for (int n = 3; n <= 12; ++n) EXPECT_TRUE(fs::exists(path_ + ".damaged~" + std::to_string(n))) << n;
  EXPECT_EQ(kKeptDamagedCopies, 10u);
}

TEST_F(JournalFile, AJournalOfAnotherSetUpIsRefused) {
  { JournalWriter w(path_, 3, 99, 1.5e9, nullptr); }
  try {
    JournalWriter w(path_, 3, 100, 1.5e9, nullptr);
    FAIL() << "another fingerprint was accepted";
  } catch (const JournalError& e) {
    EXPECT_NE(std::string(e.what()).find("another swarm set-up"), std::string::npos) << e.what();
  }
  EXPECT_THROW(JournalWriter(path_, 4, 99, 1.5e9, nullptr), JournalError);
  EXPECT_THROW(JournalWriter(path_, 3, 99, 1.6e9, nullptr), JournalError);
  {
    std::ofstream out(path_, std::ios::binary | std::ios::trunc);
    out << "not a journal at all, but some text file of a user";
  }
  try {
    JournalWriter w(path_, 3, 99, 1.5e9, nullptr);
    FAIL() << "a text file was taken for a journal";
  } catch (const JournalError& e) {
    EXPECT_NE(std::string(e.what()).find("not a CoVOR journal"), std::string::npos) << e.what();
  }
  EXPECT_EQ(fs::file_size(path_), 50u) << "a file that is not ours is left alone";
}

TEST_F(JournalFile, ACutOffHeaderIsSetAsideAndANewJournalStarted) {
  // A power loss while the journal was created: part of the header, or a
  // header-sized run of zeros (a file system's unwritten extent). It holds no
  // measurement, so the restart goes on with a new journal instead of being
  // refused (a systemd unit would fail again at every restart).
  { JournalWriter w(path_, 3, 99, 1.5e9, nullptr); }
  const auto header = bytes();
  ASSERT_EQ(header.size(), kJournalHeaderBytes);
  // A whole header with nothing after it is a journal (of no measurement yet).
  ASSERT_TRUE(readJournalHeader(path_));
  EXPECT_EQ(readJournalHeader(path_)->epoch, 1.5e9);
  int copies = 0;
  for (const std::size_t n : {std::size_t{1}, std::size_t{7}, std::size_t{20}, kJournalHeaderBytes - 1}) {
    {
      std::ofstream out(path_, std::ios::binary | std::ios::trunc);
      out.write(reinterpret_cast<const char*>(header.data()), static_cast<std::streamsize>(n));
    }
    EXPECT_FALSE(readJournalHeader(path_)) << n;  // no journal yet, as for a missing file
    JournalLoad l;
    {
      JournalWriter w(path_, 3, 99, 1.6e9, &l);
      w.append(sampleEntries(18, 1).front());
    }
    EXPECT_TRUE(l.created) << n;
    EXPECT_EQ(l.damaged_bytes, n);
    EXPECT_NE(l.damage.find("cut-off journal header"), std::string::npos) << l.damage;
    ++copies;  // each kept, none replaced
    EXPECT_EQ(l.damaged_copy, path_ + ".damaged" + (copies == 1 ? std::string() : "~" + std::to_string(copies)));
    EXPECT_EQ(fs::file_size(l.damaged_copy), n);
    JournalLoad again;
    JournalWriter w(path_, 3, 99, 1.6e9, &again);
    EXPECT_EQ(again.entries.size(), 1u) << n;
    EXPECT_EQ(readJournalHeader(path_)->epoch, 1.6e9);
  }
  {
    std::ofstream out(path_, std::ios::binary | std::ios::trunc);
    const std::vector<char> zeros(kJournalHeaderBytes, 0);
    out.write(zeros.data(), static_cast<std::streamsize>(zeros.size()));
  }
  JournalLoad l;
  { JournalWriter w(path_, 3, 99, 1.5e9, &l); }
  EXPECT_TRUE(l.created);
  // A damaged header with records after it is not a cut-off creation: the
  // records' set-up cannot be known, so the start is refused as before.
  { JournalWriter w(path_, 3, 99, 1.5e9, nullptr); }
  {
    JournalWriter w(path_, 3, 99, 1.5e9, nullptr);
    w.append(sampleEntries(19, 1).front());
  }
  auto b = bytes();
  b[12] ^= 1;
  {
    std::ofstream out(path_, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(b.data()), static_cast<std::streamsize>(b.size()));
  }
  EXPECT_THROW(readJournalHeader(path_), JournalError);
  EXPECT_THROW(JournalWriter(path_, 3, 99, 1.5e9, nullptr), JournalError);
}

// A full disk, simulated by a file size limit: writes beyond it fail (EFBIG,
// after a partial write), as ENOSPC does. Raising the limit frees the disk.
class FileSizeLimit {
 public:
  FileSizeLimit() : old_handler_(std::signal(SIGXFSZ, SIG_IGN)) { getrlimit(RLIMIT_FSIZE, &old_); }
  ~FileSizeLimit() {
    lift();
    std::signal(SIGXFSZ, old_handler_);
  }
  void set(rlim_t bytes) {
    rlimit lim = old_;
    lim.rlim_cur = bytes;
    ASSERT_EQ(setrlimit(RLIMIT_FSIZE, &lim), 0);
  }
  void lift() { setrlimit(RLIMIT_FSIZE, &old_); }

 private:
  rlimit old_{};
  void (*old_handler_)(int);
};

// A failing disk tried again at every flush (the tests need no waiting).
JournalLimits retryingAtOnce(std::size_t max_pending_bytes = JournalLimits{}.max_pending_bytes) {
  JournalLimits lim;
  lim.retry_period_s = 0.0;
  lim.max_pending_bytes = max_pending_bytes;
  return lim;
}

TEST_F(JournalFile, AFullDiskHoldsTheRecordsAndWritesThemOnceItTakesThemAgain) {
  const auto es = sampleEntries(17, 60);
  FileSizeLimit disk;
  const JournalLimits lim = retryingAtOnce();
  JournalWriter w(path_, 3, 99, 1.5e9, nullptr, lim);
  disk.set(4096);
  bool failed = false;
  for (std::size_t i = 0; i < 40; ++i) {
    w.append(es[i]);
    failed = !w.flush() || failed;
  }
  ASSERT_TRUE(failed);
  EXPECT_NE(w.error().find("cannot write"), std::string::npos) << w.error();
  EXPECT_FALSE(w.stopped());
  EXPECT_EQ(w.writeFailures(), 1u);  // a failure that lasts counts once
  EXPECT_EQ(w.recordsLost(), 0u);
  EXPECT_GT(w.recordsPending(), 0u);
  EXPECT_EQ(w.recordsWritten() + w.recordsPending(), 40u);
  // Meanwhile the file is a clean journal of what was written: the partial
  // record of the failed write was cut off.
  {
    const auto b = bytes();
    EXPECT_EQ(b.size(), w.bytes());
    const JournalDecode d = decodeJournal(b.data(), b.size());
    EXPECT_EQ(d.entries.size(), w.recordsWritten());
    EXPECT_FALSE(d.torn);
    EXPECT_TRUE(d.damage.empty()) << d.damage;
  }
  disk.lift();  // space again
  for (std::size_t i = 40; i < es.size(); ++i) w.append(es[i]);
  ASSERT_TRUE(w.flush(true));
  EXPECT_TRUE(w.error().empty()) << w.error();
  EXPECT_EQ(w.recordsPending(), 0u);
  EXPECT_EQ(w.recordsWritten(), es.size());
  EXPECT_EQ(w.recordsLost(), 0u);
  expectJournalHolds(es);
}

TEST_F(JournalFile, ANewJournalOnAFullDiskStartsAndWritesItsHeaderLater) {
  const auto es = sampleEntries(20, 10);
  FileSizeLimit disk;
  const JournalLimits lim = retryingAtOnce();
  disk.set(10);  // not even the header fits
  {
    JournalLoad l;
    JournalWriter w(path_, 3, 99, 1.5e9, &l, lim);  // does not throw
    EXPECT_TRUE(l.created);
    EXPECT_NE(w.error().find("cannot write"), std::string::npos) << w.error();
    EXPECT_FALSE(w.stopped());
    EXPECT_EQ(fs::file_size(path_), 0u);  // the partial header was cut off
    for (const auto& e : es) w.append(e);
    EXPECT_FALSE(w.flush());
    disk.lift();
    ASSERT_TRUE(w.flush());
    EXPECT_EQ(w.recordsWritten(), es.size());
  }
  expectJournalHolds(es);
}

TEST_F(JournalFile, WhatExceedsThePendingLimitIsCountedAsLostAndTheRestKept) {
  const auto es = sampleEntries(18, 60);
  FileSizeLimit disk;
  const JournalLimits lim = retryingAtOnce(3000);
  std::uint64_t written = 0;
  {
    JournalWriter w(path_, 3, 99, 1.5e9, nullptr, lim);
    disk.set(2048);
    for (const auto& e : es) {
      w.append(e);
      w.flush();
    }
    EXPECT_GT(w.recordsLost(), 0u);
    EXPECT_GT(w.recordsPending(), 0u);
    EXPECT_EQ(w.recordsWritten() + w.recordsPending() + w.recordsLost(), es.size());
    disk.lift();
    ASSERT_TRUE(w.flush());
    written = w.recordsWritten();
    EXPECT_EQ(written + w.recordsLost(), es.size());
  }
  // What is in the file is what was counted written: the records that were
  // kept, in their order (a small range can still fit where a keyframe did not).
  JournalLoad l;
  JournalWriter w(path_, 3, 99, 1.5e9, &l);
  ASSERT_EQ(l.entries.size(), written);
  const auto encoded = [](const JournalEntry& e) {
    std::vector<std::uint8_t> b;
    encodeEntry(b, e);
    return b;
  };
  std::size_t next = 0;
  for (const auto& got : l.entries) {
    while (next < es.size() && encoded(es[next]) != encoded(got)) ++next;
    ASSERT_LT(next, es.size()) << "a restored record that was not appended, or out of order";
    ++next;
  }
  EXPECT_EQ(l.damaged_bytes, 0u);
}

TEST_F(JournalFile, AFailingDiskIsTriedAgainOnlyAfterTheRetryPeriodOrOnASync) {
  const auto es = sampleEntries(19, 30);
  FileSizeLimit disk;
  JournalLimits lim;
  lim.retry_period_s = 3600.0;
  JournalWriter w(path_, 3, 99, 1.5e9, nullptr, lim);
  disk.set(w.bytes());  // not one more record fits
  w.append(es[0]);
  EXPECT_FALSE(w.flush());
  disk.lift();
  w.append(es[1]);
  EXPECT_FALSE(w.flush());  // within the retry period: not tried
  EXPECT_EQ(w.recordsWritten(), 0u);
  EXPECT_EQ(w.recordsPending(), 2u);
  EXPECT_TRUE(w.flush(true));  // a sync always tries
  EXPECT_EQ(w.recordsWritten(), 2u);
  EXPECT_TRUE(w.error().empty());
}

TEST_F(JournalFile, ASpecialFileIsRefused) {
  try {
    JournalWriter w("/dev/zero", 3, 99, 1.5e9, nullptr);
    FAIL() << "a device was taken for a journal";
  } catch (const JournalError& e) {
    EXPECT_NE(std::string(e.what()).find("not a regular file"), std::string::npos) << e.what();
  }
}

// A graph fed the journal's entries ends with the same measurements as the
// graph whose accepted measurements were journalled.
TEST(JournalGraph, ReplayingTheJournalRebuildsTheSameGraph) {
  std::vector<fusion::AgentSetup> setups(2);
  setups[0].id = 1;
  setups[1].id = 2;
  setups[1].S_G_L = fusion::Sim3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(5, 0, 0), 0.0);
  fusion::Anchor anc;
  fusion::SwarmGraph g1(fusion::GraphConfig{}, setups, {anc});
  std::vector<std::uint8_t> file;
  encodeHeader(file, 1, 5, 1.5e9);
  auto feed = [&](const JournalEntry& e) {
    fusion::AddResult r;
    if (const auto* k = std::get_if<fusion::KeyframeMeasurement>(&e.value)) r = g1.addKeyframe(*k);
    if (const auto* i = std::get_if<fusion::InterRangeMeasurement>(&e.value)) r = g1.addInterRange(*i);
    if (const auto* a = std::get_if<fusion::AnchorRangeMeasurement>(&e.value)) r = g1.addAnchorRange(*a);
    if (r.ok() && r.status != fusion::AddResult::Status::kDuplicate) encodeEntry(file, e);
  };
  for (fusion::KeyframeId k = 0; k < 20; ++k)
    for (fusion::AgentId a : {1u, 2u}) {
      fusion::KeyframeMeasurement m;
      m.agent = a;
      m.id = k;
      m.t = k;
      m.S_L_Ck = fusion::Sim3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0, 0, 1.0 * k), 0.0);
      feed({m, a});
      feed({m, a});  // a duplicate: not journalled
    }
  for (int i = 0; i < 30; ++i) feed({fusion::InterRangeMeasurement{1, 2, 0.5 + 0.6 * i, 5.0, 0.1}, 1});
  feed({fusion::InterRangeMeasurement{1, 2, 3.5, -2.0, 0.1}, 1});      // rejected: not journalled
  feed({fusion::AnchorRangeMeasurement{2, 0, 30.5, 50.0, 0.1}, 2});    // waits for keyframes
  const JournalDecode d = decodeJournal(file.data(), file.size());
  fusion::SwarmGraph g2(fusion::GraphConfig{}, setups, {anc});
  for (const auto& e : d.entries) {
    fusion::AddResult r;
    if (const auto* k = std::get_if<fusion::KeyframeMeasurement>(&e.value)) r = g2.addKeyframe(*k);
    if (const auto* i = std::get_if<fusion::InterRangeMeasurement>(&e.value)) r = g2.addInterRange(*i);
    if (const auto* a = std::get_if<fusion::AnchorRangeMeasurement>(&e.value)) r = g2.addAnchorRange(*a);
    EXPECT_TRUE(r.ok() && r.status != fusion::AddResult::Status::kDuplicate);
  }
  EXPECT_EQ(d.entries.size(), 40u + 30u + 1u);
  EXPECT_EQ(g2.numActiveTotal(), g1.numActiveTotal());
  EXPECT_EQ(g2.numPending(), 1u);
  EXPECT_EQ(g2.factors().size(), g1.factors().size());
  EXPECT_EQ(g2.counters().inter_ranges, g1.counters().inter_ranges);
}

// ---- the output files (status.json, the trajectories) on a full disk ----
TEST_F(JournalFile, AnOutputFileThatCannotBeWrittenKeepsItsPreviousVersionAndNoTemporary) {
  const std::string path = (dir_ / "status.json").string();
  ASSERT_FALSE(replaceFileWith(path, "{\"old\": true}\n").has_value());
  FileSizeLimit disk;
  disk.set(64);
  const std::string big(4096, 'x');  // beyond the limit, and beyond the stream's buffer
  const auto failed = replaceFileWith(path, big);
  ASSERT_TRUE(failed.has_value());
  EXPECT_NE(failed->find("cannot write"), std::string::npos) << *failed;
  std::string small(40, 'y');  // fits in the stream's buffer: refused only when it is closed
  small += std::string(40, 'z');
  const auto failed_at_close = replaceFileWith(path, small);
  EXPECT_TRUE(failed_at_close.has_value());
  // A trajectory writer's failure is a failure too (it throws, replaceFile says why).
  const auto traj_failed = replaceFile(path, [](const std::string& tmp) {
    vo::Trajectory t(200);
    vo::writeTum(tmp, t);
  });
  EXPECT_TRUE(traj_failed.has_value());
  disk.lift();
  std::ifstream in(path);
  const std::string now{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
  EXPECT_EQ(now, "{\"old\": true}\n");
  EXPECT_FALSE(fs::exists(path + ".tmp"));

  OutputHealth h;
  EXPECT_EQ(h.process(std::nullopt), OutputHealth::Change::kNone);
  EXPECT_EQ(h.process(failed), OutputHealth::Change::kFailing);
  EXPECT_EQ(h.process(failed), OutputHealth::Change::kNone);  // logged once
  EXPECT_EQ(h.failures(), 2u);
  EXPECT_EQ(h.error(), *failed);
  EXPECT_EQ(h.process(std::nullopt), OutputHealth::Change::kRecovered);
  EXPECT_TRUE(h.error().empty());
}

TEST_F(JournalFile, APreviewSaysWhatAStartWouldDoAndChangesNothing) {
  using O = JournalPreview::Outcome;
  EXPECT_EQ(previewJournal(path_, 3, 99, 0).outcome, O::kNew);
  EXPECT_FALSE(fs::exists(path_));
  const auto es = sampleEntries(21, 12);
  {
    JournalWriter w(path_, 3, 99, 1.5e9, nullptr);
    for (const auto& e : es) w.append(e);
  }
  const auto before = bytes();
  const JournalPreview same = previewJournal(path_, 3, 99, 0);
  EXPECT_EQ(same.outcome, O::kContinue);
  EXPECT_NE(same.text.find(std::to_string(es.size()) +
                           " measurements of the mission of epoch 1500000000.000; a start continues it"),
            std::string::npos)
      << same.text;
  EXPECT_EQ(previewJournal(path_, 3, 99, 1.5e9).outcome, O::kContinue);
  EXPECT_EQ(previewJournal(path_, 3, 99, 1.6e9).outcome, O::kNewMission);
  {  // Two earlier missions' journals beside it: with this one set aside, keep_missions 1 removes two.
    std::ofstream(path_ + ".epoch-1.000") << "x";
    std::ofstream(path_ + ".epoch-2.000") << "x";
    const JournalPreview again = previewJournal(path_, 3, 99, 1.6e9, 1);
    EXPECT_NE(again.text.find("removes the 2 oldest of the earlier missions' 3 journals (journal/keep_missions 1)"),
              std::string::npos)
        << again.text;
    EXPECT_EQ(previewJournal(path_, 3, 99, 1.6e9, 3).text.find("removes"), std::string::npos);
    fs::remove(path_ + ".epoch-1.000");
    fs::remove(path_ + ".epoch-2.000");
  }
  const JournalPreview other_agent = previewJournal(path_, 4, 99, 0);
  EXPECT_EQ(other_agent.outcome, O::kRefused);
  EXPECT_NE(other_agent.text.find("belongs to agent 3"), std::string::npos) << other_agent.text;
  EXPECT_EQ(previewJournal(path_, 3, 98, 0).outcome, O::kRefused);
  fs::resize_file(path_, before.size() - 3);  // a torn tail: still continued, and said
  const JournalPreview torn = previewJournal(path_, 3, 99, 0);
  EXPECT_EQ(torn.outcome, O::kContinue);
  EXPECT_NE(torn.text.find(std::to_string(es.size() - 1) + " measurements"), std::string::npos) << torn.text;
  EXPECT_NE(torn.text.find("a cut-off last record"), std::string::npos) << torn.text;
  EXPECT_EQ(fs::file_size(path_), before.size() - 3);  // nothing changed
  {
    std::ofstream f(path_, std::ios::binary | std::ios::trunc);
    f << "this is not a journal, and it is long enough for a header";
  }
  EXPECT_EQ(previewJournal(path_, 3, 99, 0).outcome, O::kRefused);
}

TEST_F(JournalFile, OneAgentPerOutputDirectory) {
  fs::create_directories(dir_);
  const std::string lock = (dir_ / ".covor-agent.lock").string();
  {
    InstanceLock first(lock);
    try {
      InstanceLock second(lock);
      ADD_FAILURE() << "a second lock on the same file was granted";
    } catch (const std::runtime_error& e) {
      const std::string why = e.what();
      EXPECT_NE(why.find("held by another covor-agent (pid " + std::to_string(::getpid()) + ")"), std::string::npos)
          << why;
    }
  }
  EXPECT_FALSE(lockHolder(lock).has_value());  // nobody holds it now
  InstanceLock again(lock);  // released with its holder
  EXPECT_EQ(lockHolder(lock).value_or(""), std::to_string(::getpid()));
  EXPECT_FALSE(lockHolder((dir_ / "none.lock").string()).has_value());
  EXPECT_FALSE(unwritableDirProbe((dir_ / "not" / "yet").string()).has_value());
  EXPECT_FALSE(fs::exists(dir_ / "not"));  // the probe creates nothing
  EXPECT_TRUE(unwritableDirProbe((dir_ / ".covor-agent.lock" / "sub").string()).has_value());  // a file in the way
  EXPECT_THROW(InstanceLock((dir_ / "no" / "such" / "dir.lock").string()), std::runtime_error);
}

}  // namespace
}  // namespace covor::agent
