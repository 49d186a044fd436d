// The fuzz targets (tests/fuzz/fuzz_targets.h) on a deterministic corpus:
// hand-written cases, the repository's own files and mutations of both. The
// same targets run under libFuzzer with -DCOVOR_FUZZ=ON (clang); inputs it
// finds are added to the seeds of its test below.
#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "covor/agent/journal.h"
#include "covor/ranging/linktrack.h"
#include "fuzz/fuzz_targets.h"
#include "nlink_frames.h"
#include "test_data.h"

namespace {

using Bytes = std::string;
using Target = void (*)(const std::uint8_t*, std::size_t);

constexpr std::uint64_t kSeed = 20261215;

Bytes readFile(const std::string& path, std::size_t max_bytes = 1u << 20) {
  std::ifstream f(path, std::ios::binary);
  EXPECT_TRUE(f.good()) << path;
  std::ostringstream s;
  s << f.rdbuf();
  return s.str().substr(0, max_bytes);
}

// Random edits of the kinds that break parsers: flipped bits, dropped,
// repeated and inserted bytes, and tokens numeric parsers choke on.
Bytes mutate(Bytes b, std::mt19937_64& rng) {
  static constexpr const char* kTokens[] = {"nan", "-inf", "1e400", "-1e400", "1e308", "-0", "0x1p-1074",
                                            "99999999999999999999", "\"", "{", "}", "[", "]", ",", ":",
                                            "\n", "\r", " ", "\t", "#", "null", "true", "-", "e", "."};
  const int edits = 1 + static_cast<int>(rng() % 8);
  for (int k = 0; k < edits; ++k) {
    const std::size_t at = b.empty() ? 0 : rng() % (b.size() + 1);
    switch (rng() % 6) {
      case 0:
        if (at < b.size()) b[at] = static_cast<char>(static_cast<unsigned char>(b[at]) ^ (1u << (rng() % 8)));
        break;
      case 1: b.insert(at, 1, static_cast<char>(rng() % 256)); break;
      case 2: b.erase(at, rng() % 16); break;
      case 3:
        if (at < b.size()) b.insert(at, b.substr(at, rng() % 32));
        break;
      case 4: b.insert(at, kTokens[rng() % (sizeof kTokens / sizeof *kTokens)]); break;
      default: b.resize(at); break;  // truncated
    }
  }
  return b;
}

void run(Target target, const Bytes& b) {
  target(reinterpret_cast<const std::uint8_t*>(b.data()), b.size());
}

// Each seed as it is, then `mutations` mutated copies of random seeds.
void fuzzCorpus(Target target, const std::vector<Bytes>& seeds, int mutations) {
  std::printf("seed %llu, %zu seeds, %d mutations\n", static_cast<unsigned long long>(kSeed),
              seeds.size(), mutations);
  std::mt19937_64 rng(kSeed);
  for (const auto& s : seeds) run(target, s);
  for (int i = 0; i < mutations; ++i) run(target, mutate(seeds[rng() % seeds.size()], rng));
}

Bytes randomBytes(std::mt19937_64& rng, std::size_t n) {
  Bytes b(n, '\0');
  for (auto& c : b) c = static_cast<char>(rng() % 256);
  return b;
}

}  // namespace

TEST(Fuzz, UwbDeviceLines) {
  const std::vector<Bytes> seeds = {
      "",
      "DIST,2,AN0,1A2B,1.00,2.00,0.50,3.25,AN1,0C0D,4.00,0.00,0.50,2.75,POS,1.5,1.2,0.4,78\r\n",
      "1A2B[1.00,2.00,0.50]=3.25 0C0D[4.00,0.00,0.50]=2.75 le_us=2345 est[1.5,1.2,0.4,78]\r\n",
      "dwm> les\r\n\r\ndwm> \r\n",
      "$CVR,1000,A,2,12.345,-80.1,-82.3*00\n$CVR,1100,N,7,101.5*00\n",
      "$CVR,1000,A,2,12.345\n$CVR,999999999999999999999,N,7,1e400*41\n",
      std::string(300, 'x') + "\n" + std::string(1000, ','),
      // LinkTrack NodeFrame2: two whole frames, one cut, and a header claiming the longest frame.
      covor::ranging::encodeLinkTrackFrame(1, 5000, {{1, 0, 3.5, -85, -80, 4980}, {2, 2, 12.0, -90, -81, 4980}}) +
          covor::ranging::encodeLinkTrackFrame(1, 5100, {{1, 3, 150.0, -85, -80, 5080}}),
      covor::ranging::encodeLinkTrackFrame(1, 6000, {{1, 0, 3.5, -85, -80, 5980}}).substr(0, 130),
      std::string("\x55\x04\x6b\x0d", 4) + std::string(200, '\x55'),
      // Real modules' NodeFrame2, NodeFrame3 and TagFrame0, and a TagFrame0 cut.
      covor::test::fromHex(covor::test::kNooploopNodeFrame2) + covor::test::fromHex(covor::test::kNooploopNodeFrame3) +
          covor::test::fromHex(covor::test::kNooploopTagFrame0),
      covor::test::fromHex(covor::test::kNooploopTagFrame0).substr(0, 100),
  };
  fuzzCorpus(covor::fuzz::uwbLines, seeds, 20000);
}

TEST(Fuzz, SwarmGraphSamplesAndUpdates) {
  // The target reads its bytes as a script of samples and updates; random
  // bytes already make valid scripts, so the corpus is random scripts.
  std::mt19937_64 rng(kSeed);
  std::printf("seed %llu\n", static_cast<unsigned long long>(kSeed));
  std::vector<Bytes> seeds;
  for (int i = 0; i < 40; ++i) seeds.push_back(randomBytes(rng, 200 + rng() % 1800));
  fuzzCorpus(covor::fuzz::swarmGraph, seeds, 300);
}

namespace {
// 40 random byte strings of 100 to 100 + max_extra bytes, seeded `seed` (printed).
std::vector<Bytes> randomSeeds(std::uint64_t seed, std::size_t max_extra) {
  std::mt19937_64 rng(seed);
  std::printf("seed %llu\n", static_cast<unsigned long long>(seed));
  std::vector<Bytes> seeds;
  for (int i = 0; i < 40; ++i) seeds.push_back(randomBytes(rng, 100 + rng() % max_extra));
  return seeds;
}
}  // namespace

TEST(Fuzz, WireSamples) { fuzzCorpus(covor::fuzz::wireSamples, randomSeeds(kSeed + 1, 3000), 2000); }

TEST(Fuzz, ExternalOdometryPoses) {
  auto seeds = randomSeeds(kSeed + 2, 4000);
  // libFuzzer's find: a restart after a keyframe stamped -1e300 s gave the
  // re-link keyframe no translation information.
  seeds.push_back(Bytes(31, '\xf0') + '\xf8');
  // And (2026-12-24) a restart whose kept segment had log s = -inf at the
  // last keyframe: it was continued, and every pose after it had no scale.
  seeds.push_back(Bytes("\x0a\x10\x0a\x00\x0a\x2d\x0a\x0a\x00\x00\x0a\x0a\x2b\x00\x00\x00\x00\xff\x42\xff\xff\x00\x00\x00"
                        "\x00\x00\x97\x00\x51\x29\x29\x00\x00\x00\x0a\x0a\x00\xd3\xea\x2f\x00\xff\x2d\x02\x97\x00\x51\xff",
                        48));
  fuzzCorpus(covor::fuzz::externalOdometry, seeds, 20000);
}

TEST(Fuzz, PeersStatusesAndClocks) {
  fuzzCorpus(covor::fuzz::peerClocks, randomSeeds(kSeed + 3, 3000), 3000);
}

TEST(Fuzz, ServiceUnitFiles) {
  const std::string src = covor::test::sourceDir();
  const std::vector<Bytes> seeds = {
      "",
      readFile(src + "/config/covor-agent.service.in"),
      readFile(src + "/config/covor-agent.service.in") + std::string(1, '\0') +
          "[Service]\nReadWritePaths=-/srv/covor +/data\nUser=nobody\nDynamicUser=no\nLoadCredential=agent.key:/k\n",
      "[Service]\nExecStart=+/usr/bin/covor-agent -c rel.json\nStateDirectory=../x /abs %S/y\nProtectHome=tmpfs\n"
      "ProtectSystem=full\nWorkingDirectory=~\nSupplementaryGroups=\nInaccessiblePaths=- %h\n",
      "[Service]\nExecStart=/usr/bin/covor-agent \\\n  --config '/etc/a b.json'\n# c\n=x\n[Install]\nUser=root\n",
      "[Service]\nProtectHome=tmpfs\nBindPaths=/srv/data:/home/r/data -/a /b:/c:rbind rel:/x\n"
      "BindReadOnlyPaths=/etc/covor:/home/r/etc\nInaccessiblePaths=/mnt\nBindPaths=/srv:/mnt/srv\n",
      "[Service]\nSupplementaryGroups=99999999999999999999 4294967296\nGroup=99999999999999999999\nUser=nobody\n",
      "[Service]\n\\\n=x\n",  // libFuzzer, 2026-12-24: a "\" alone, continued by "=x", gave an empty key
  };
  fuzzCorpus(covor::fuzz::serviceUnit, seeds, 3000);
}

TEST(Fuzz, CycloneConfigurationsAndCredentialTexts) {
  const std::string src = covor::test::sourceDir();
  const std::vector<Bytes> seeds = {
      "", "<", ",,,", "file://", "<CycloneDDS><Domain id='7'/></CycloneDDS>",
      "<CycloneDDS><Domain Id=\"any\"><Tracing><Verbosity>fine</Verbosity><OutputFile>/x.log</OutputFile></Tracing>"
      "</Domain></CycloneDDS>,file:///etc/a.xml",
      "<Domain id=\"", "<!-- <Domain id='3'>", "config: x", "x: cannot open for writing",
      "-----BEGIN CERTIFICATE-----\nMIIBAAAAAAAA\n-----END CERTIFICATE-----\n",
      "-----BEGIN X509 CRL-----\nMAMwAQ==\n-----END X509 CRL-----\n",
      "<validity><not_before>2020-01-01T00:00:00</not_before><not_after>9999-12-31T23:59:59</not_after></validity>",
      "<not_after>0000-00-00T99:99:99</not_after>", "<not_after>9999-12-31T23:59:60-14:00</not_after>",
  };
  fuzzCorpus(covor::fuzz::configTexts, seeds, 3000);
}

TEST(Fuzz, AgentConfigFiles) {
  const std::string src = covor::test::sourceDir();
  const std::vector<Bytes> seeds = {
      "", "{}", "[]", "null", "{\"agent_id\": 1e400}",
      readFile(src + "/config/swarm_sim_agent.json"),
      readFile(src + "/config/rover.json"),
      readFile(src + "/config/rover_vio.json"),
  };
  fuzzCorpus(covor::fuzz::agentConfig, seeds, 3000);
}

TEST(Fuzz, TrajectoryFiles) {
  const std::string src = covor::test::sourceDir();
  const Bytes kitti = readFile(src + "/data/kitti00/00.txt", 4000);
  const std::vector<Bytes> seeds = {
      "",
      kitti.substr(0, kitti.rfind('\n') + 1),
      "P0: " + kitti.substr(0, kitti.find('\n') + 1),
      "# timestamp tx ty tz qx qy qz qw\n0.0 1 2 3 0 0 0 1\n0.1 1.1 2 3 0 0 0.0998 0.995\n",
      "0.0 1 2 3 0 0 0 0\n",
  };
  fuzzCorpus(covor::fuzz::trajectoryFile, seeds, 3000);
}

TEST(Fuzz, RangeLogs) {
  const std::vector<Bytes> seeds = {
      "",
      "# t,agent,kind,peer,range,sigma[,rx_power_dbm,fp_power_dbm]\n0.100000,1,anchor,7,12.3400,0.1000\n"
      "0.200000,1,agent,2,30.0000,0.1000,-80.00,-82.50\r\n",
      "0.1,1,anchor,7,12.34,0.1\n0.05,1,anchor,7,12.34,0.1\n0.3,1,anchor,7,-1,0.1\n0.4,1,radio,7,5,0.1\n",
      "0.1,1,anchor,7,250,0.1\n0.2,4294967296,anchor,7,5,0.1\n0.3,1,anchor,7,5,0\n",
  };
  fuzzCorpus(covor::fuzz::rangeLog, seeds, 3000);
}

TEST(Fuzz, ImageFolders) {
  // calib.txt, NUL, times.txt (also read as a TUM rgb.txt), NUL, EuRoC's data.csv.
  const std::string clip = covor::test::sharedDataDir() + "/kitti_odometry_06_frames000-050_gray";
  const Bytes p0 = "P0: 7.07e+02 0 6.0e+02 0 0 7.07e+02 1.8e+02 0 0 0 1 0\n";
  const Bytes p1 = "P1: 7.07e+02 0 6.0e+02 -3.8e+02 0 7.07e+02 1.8e+02 0 0 0 1 0\n";
  const Bytes nul(1, '\0');
  std::vector<Bytes> seeds = {
      "",
      p0,
      p0 + p1 + nul + "0\n0.1\n0.2\n",
      p0 + p1 + nul + "0.0 000000.png\n0.1 000001.png\n" + nul + "#timestamp [ns],filename\n100,a.png\n200,b.png\n",
      p0 + nul + "# timestamp filename\n1.0 rgb.png\n" + nul + "1403636579763555584,1403636579763555584.png\r\n",
  };
  if (std::ifstream(clip + "/calib.txt"))
    seeds.push_back(readFile(clip + "/calib.txt") + nul + readFile(clip + "/times.txt").substr(0, 60));
  fuzzCorpus(covor::fuzz::imageFolders, seeds, 1500);
}

TEST(Fuzz, JournalFiles) {
  // A journal of each kind of record, cut, flipped and spliced by the mutations.
  std::vector<std::uint8_t> j;
  covor::agent::encodeHeader(j, 2, 0x1234, 1.7e9);
  covor::fusion::KeyframeMeasurement kf;
  kf.agent = 2;
  kf.id = 0;
  covor::agent::encodeEntry(j, {kf, 2});
  kf.id = 1;
  kf.t = 0.5;
  kf.S_L_Ck = covor::fusion::Sim3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0, 0, 1), 0.0);
  covor::agent::encodeEntry(j, {kf, 2});
  covor::agent::encodeEntry(j, {covor::fusion::InterRangeMeasurement{1, 2, 0.25, 4.0, 0.1}, 1});
  covor::agent::encodeEntry(j, {covor::fusion::AnchorRangeMeasurement{2, 0, 0.3, 40.0, 0.1}, 2});
  covor::agent::encodeStatus(j, {covor::agent::PeerStatus{1, 3, 1, 0, true, true}, 0});
  covor::agent::encodeStatus(j, {covor::agent::PeerStatus{2, 2, 1, 1, true, false}, 0});
  const Bytes full(j.begin(), j.end());
  // The same records in a format-1 journal: its statuses are damage.
  std::vector<std::uint8_t> j1;
  covor::agent::encodeHeader(j1, 2, 0x1234, 1.7e9, 1);
  j1.insert(j1.end(), j.begin() + covor::agent::kJournalHeaderBytes, j.end());
  // The first byte: 0 as it is, 1 with the checksums made valid after the mutations.
  std::vector<Bytes> seeds;
  for (const char* how : {"\x00", "\x01"})
    for (const Bytes& b : {Bytes(), Bytes("COVORJNL"), full, full.substr(0, 36), full.substr(0, full.size() - 3),
                           Bytes(j1.begin(), j1.end())})
      seeds.push_back(Bytes(how, 1) + b);
  // Found by libFuzzer: a header with a NaN epoch and a valid checksum.
  Bytes nan_epoch = full.substr(0, 36);
  for (std::size_t i = 24; i < 32; ++i) nan_epoch[i] = '\xff';
  seeds.push_back("\x01" + nan_epoch);
  fuzzCorpus(covor::fuzz::journalFile, seeds, 3000);
}
