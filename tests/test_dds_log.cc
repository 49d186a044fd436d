// DdsLogRoute: what Cyclone DDS logs reaches the injected spdlog logger, and
// nothing reaches stderr. Its own process, since Cyclone's log sink is
// process-wide. DDS domain 113 (the participant is refused before it opens).
#include <gtest/gtest.h>
#include <spdlog/sinks/ostream_sink.h>

#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "covor/agent/credential_dates.h"
#include "covor/agent/dds_check.h"
#include "covor/agent/dds_log.h"
#include "covor/net/dds.h"

TEST(DdsLogRoute, CycloneErrorsGoToTheInjectedLogger) {
  std::ostringstream os;
  auto log = std::make_shared<spdlog::logger>("a7.dds", std::make_shared<spdlog::sinks::ostream_sink_mt>(os));
  log->set_pattern("[%n] [%l] %v");
  testing::internal::CaptureStderr();
  {
    const covor::agent::DdsLogRoute route(log);
    const std::string xml =
        "<CycloneDDS><Domain id=\"any\"><General><NoSuchSetting>1</NoSuchSetting></General></Domain></CycloneDDS>";
    EXPECT_THROW(covor::net::Participant(113, xml, {}), covor::net::DdsError);
    EXPECT_TRUE(route.configRefused()) << "an unknown element: no start with it can work";
  }
  const std::string err = testing::internal::GetCapturedStderr();
  covor::net::shutdownDds();
  std::printf("routed: %s", os.str().c_str());
  EXPECT_EQ(err, "");
  EXPECT_NE(os.str().find("[a7.dds] [error] config: //CycloneDDS/Domain/General: NoSuchSetting: unknown element"), std::string::npos) << os.str();
}

TEST(DdsLogRoute, TextAndLevel) {
  const char m[] = "Error occurred while validating local permissions\n";
  EXPECT_EQ(covor::agent::DdsLogRoute::text(m, sizeof m - 1), "Error occurred while validating local permissions");
  EXPECT_EQ(covor::agent::DdsLogRoute::text(m, 5), "Error");
  EXPECT_EQ(covor::agent::DdsLogRoute::text(" x \n", 4), "x");
  EXPECT_EQ(covor::agent::DdsLogRoute::text(nullptr, 0), "");
  EXPECT_EQ(covor::agent::DdsLogRoute::level(2u), spdlog::level::err);
  EXPECT_EQ(covor::agent::DdsLogRoute::level(4u), spdlog::level::warn);
  EXPECT_EQ(covor::agent::DdsLogRoute::level(8u), spdlog::level::info);
}

TEST(RepeatFilter, OneOfAKindPerWindowAndTheRestCounted) {
  using covor::agent::RepeatFilter;
  EXPECT_EQ(RepeatFilter::kind("ddsi_udp_conn_write to udp/10.213.47.2:39911 failed with retcode -1"),
            "ddsi_udp_conn_write to udp/#.#.#.#:# failed with retcode -#");
  RepeatFilter f(10.0, 3);
  const std::string a = "ddsi_udp_conn_write to udp/10.0.0.2:7410 failed with retcode -1";
  const std::string b = "ddsi_udp_conn_write to udp/10.0.0.2:7413 failed with retcode -1";  // the same kind
  const std::string c = "malformed packet received from vendor 1.16";
  EXPECT_TRUE(f.process(a, 0.0).pass);
  EXPECT_FALSE(f.process(b, 0.3).pass);
  EXPECT_TRUE(f.process(c, 0.4).pass);  // another kind is not held back by the first
  for (int i = 0; i < 40; ++i) EXPECT_FALSE(f.process(i % 2 ? a : b, 0.5 + 0.2 * i).pass);
  const auto v = f.process(a, 10.5);  // the window has passed: it goes out with the count
  EXPECT_TRUE(v.pass);
  EXPECT_EQ(v.held_back, 41u);
  EXPECT_DOUBLE_EQ(v.over_s, 10.5);
  EXPECT_FALSE(f.process(a, 11.0).pass);
  EXPECT_FALSE(f.process(b, 12.0).pass);
  const auto s = f.summary();
  ASSERT_EQ(s.size(), 1u);
  EXPECT_EQ(s.begin()->first, b);  // the latest example
  EXPECT_EQ(s.begin()->second, 2u);
  EXPECT_TRUE(f.summary().empty());  // counted once
  // Bounded: the fourth kind starts the bookkeeping afresh, so nothing is held back wrongly.
  EXPECT_TRUE(f.process("x", 13.0).pass);
  EXPECT_TRUE(f.process("y", 13.0).pass);
  EXPECT_TRUE(f.process(a, 13.1).pass);
}

TEST(DdsDrops, CountsTheSamplesCycloneCouldNotDeserializeByTopic) {
  // Cyclone's line for a sample it received and could not deserialize (as it
  // logged one for each delimited-XCDR2 sample of a foreign writer).
  const std::string line =
      "recvUC: data(application, vendor 1.15): 10f4b5a:4b5a:c07a0001:103 #1: deserialization "
      "rt/vio/odometry/nav_msgs::msg::dds_::Odometry_ failed (for reasons unknown)";
  EXPECT_EQ(covor::agent::DdsDrops::undeserializedTopic(line), "rt/vio/odometry");
  EXPECT_EQ(covor::agent::DdsDrops::undeserializedTopic("deserialization covor_keyframes/covor::msg::KeyframeMsg failed"),
            "covor_keyframes");
  EXPECT_EQ(covor::agent::DdsDrops::undeserializedTopic("deserialization plain failed"), "plain");
  EXPECT_FALSE(covor::agent::DdsDrops::undeserializedTopic("deserialization failed"));
  EXPECT_FALSE(covor::agent::DdsDrops::undeserializedTopic("ddsi_udp_conn_write to udp/10.0.0.2:7413 failed"));
  EXPECT_FALSE(covor::agent::DdsDrops::undeserializedTopic(""));
  covor::agent::DdsDrops drops;
  for (int i = 0; i < 3; ++i) drops.add("rt/vio/odometry");
  for (std::size_t i = 0; i < covor::agent::DdsDrops::kMaxTopics + 10; ++i) drops.add("t" + std::to_string(i));
  const auto c = drops.counts();
  EXPECT_EQ(c.at("rt/vio/odometry"), 3u);
  EXPECT_EQ(c.size(), covor::agent::DdsDrops::kMaxTopics + 1) << "bounded, the rest counted together";
  EXPECT_EQ(c.at("(other topics)"), 11u);
  // The route counts them as it logs them (repeats held back from the log,
  // not from the count).
  std::ostringstream out;
  auto log = std::make_shared<spdlog::logger>("a1.dds", std::make_shared<spdlog::sinks::ostream_sink_mt>(out));
  auto counted = std::make_shared<covor::agent::DdsDrops>();
  {
    covor::agent::DdsLogRoute route(log, 10.0, counted);
    for (int i = 0; i < 5; ++i) route.route(DDS_LC_WARNING, line.c_str(), line.size());
  }
  EXPECT_EQ(counted->counts().at("rt/vio/odometry"), 5u);
}

// --check's trial of a configuration (dds_check.h), with Cyclone itself: the
// domain is opened and deleted on DDS domain 202, no participant in it.
TEST(DdsCheck, CycloneSaysWhatItMakesOfEachConfiguration) {
  namespace agent = covor::agent;
  const auto dir = std::filesystem::temp_directory_path() / "covor_dds_check";
  std::filesystem::create_directories(dir);
  const auto trial = [](std::uint32_t domain, const std::string& xml) {
    return agent::collectDdsMessages([&] { return covor::net::tryDomain(domain, xml) == DDS_RETCODE_OK; });
  };
  const std::string lo =
      "<CycloneDDS><Domain id=\"any\"><General><Interfaces><NetworkInterface name=\"lo\"/></Interfaces>"
      "<AllowMulticast>false</AllowMulticast></General></Domain></CycloneDDS>";
  agent::AgentConfig c;
  c.domain_id = 202;
  c.dds_config = lo;
  const auto run = [&] {
    auto r = agent::checkDdsDomains(c, trial);
    std::printf("%s", r.text.c_str());
    return r;
  };
  auto check = run();
  EXPECT_EQ(check.text, "dds: the swarm's domain 202 (/dds_config): Cyclone opens it on this host\n");
  EXPECT_FALSE(check.start_fails);
  // A value Cyclone does not take, in a file of the list: every start fails.
  std::ofstream(dir / "flase.xml") << "<CycloneDDS><Domain id=\"any\"><General><AllowMulticast>flase</AllowMulticast>"
                                      "</General></Domain></CycloneDDS>";
  c.dds_config = lo + ",file://" + (dir / "flase.xml").string();
  check = run();
  EXPECT_TRUE(check.start_fails);
  EXPECT_NE(check.text.find("Cyclone refuses the configuration: config: //CycloneDDS/Domain/General/AllowMulticast/"
                            "#text: 'flase' in 'flase' undefined"),
            std::string::npos);
  EXPECT_NE(check.text.find("every start fails (exit 2)"), std::string::npos);
  // An interface this host does not have: said, but it may come up.
  c.dds_config = "<CycloneDDS><Domain id=\"any\"><General><Interfaces><NetworkInterface name=\"covor_none0\"/>"
                 "</Interfaces></General></Domain></CycloneDDS>";
  check = run();
  EXPECT_FALSE(check.start_fails);
  EXPECT_NE(check.text.find("Cyclone cannot open it on this host now: covor_none0: does not match an available "
                            "interface: a start fails until it can (exit 1, and systemd restarts it)"),
            std::string::npos);
  // A trace file of the configuration is left as it is (Cyclone would
  // truncate it when the domain opens).
  std::ofstream(dir / "trace.log") << "an earlier run's trace\n";
  c.dds_config = lo + ",<CycloneDDS><Domain id=\"any\"><Tracing><Verbosity>config</Verbosity><OutputFile>" +
                 (dir / "trace.log").string() + "</OutputFile></Tracing></Domain></CycloneDDS>";
  EXPECT_FALSE(agent::checkDdsDomains(c, trial).start_fails);
  std::ifstream trace(dir / "trace.log");
  std::string first;
  std::getline(trace, first);
  EXPECT_EQ(first, "an earlier run's trace");
  // Cyclone expands ${VAR} in the values: a name with them is a new file
  // each time, judged by its directory; a directory with them is not judged.
  auto traced = [&](const std::string& file) {
    c.dds_config = lo + ",<CycloneDDS><Domain id=\"any\"><Tracing><Verbosity>config</Verbosity><OutputFile>" +
                   file + "</OutputFile></Tracing></Domain></CycloneDDS>";
    return run();
  };
  const struct {
    std::string file;
    bool start_fails;
    std::string said;
  } variables[] = {
      {"/nonexistent/cyclonedds.${CYCLONEDDS_PID}.log", true,
       "Cyclone refuses the configuration: /nonexistent/cyclonedds.${CYCLONEDDS_PID}.log: cannot open for writing: "
       "every start fails (exit 2)"},
      {(dir / "cyclonedds.${CYCLONEDDS_PID}.log").string(), false,
       "cyclonedds.${CYCLONEDDS_PID}.log (a name that Cyclone makes: its directory judged)"},
      {"/nonexistent/${CYCLONEDDS_DOMAIN_ID}/cyclonedds.log", false,
       "tracing to /nonexistent/${CYCLONEDDS_DOMAIN_ID}/cyclonedds.log (its directory's variables not judged here)"},
  };
  for (const auto& v : variables) {
    check = traced(v.file);
    EXPECT_EQ(check.start_fails, v.start_fails) << v.file;
    EXPECT_NE(check.text.find(v.said), std::string::npos) << check.text;
  }
  // The pose output on another domain with the swarm's configuration: each
  // domain tried once, said by its owner.
  c.dds_config = lo;
  c.pose_output.enabled = true;
  c.pose_output.domain_id = 203;
  check = run();
  EXPECT_NE(check.text.find("dds: the pose output's domain 203 (the swarm's configuration: /dds_config): Cyclone "
                            "opens it on this host"),
            std::string::npos);
  // The swarm's configuration for its own domain only: the pose output's
  // domain runs on Cyclone's defaults (said; not opened here, where Cyclone's
  // defaults would join multicast groups off this host).
  c.dds_config = "<CycloneDDS><Domain id=\"202\"/></CycloneDDS>";
  const auto fake = [](std::uint32_t, const std::string&) { return agent::DdsTrial{true, {}}; };
  const auto said = agent::checkDdsDomains(c, fake).text;
  std::printf("%s", said.c_str());
  EXPECT_NE(said.find("dds: the pose output's domain 203 (the swarm's configuration: /dds_config): Cyclone opens it "
                      "on this host, on its defaults: none of the configuration's <Domain> elements is for this "
                      "domain"),
            std::string::npos);
  EXPECT_EQ(said.find("domain 202 (/dds_config): Cyclone opens it on this host, on its defaults"), std::string::npos);
  covor::net::shutdownDds();
  std::filesystem::remove_all(dir);
}

// --check's trial of a secure swarm's credentials: a secured participant in a
// domain of its own that reaches no one (DDS domain 205), created and
// deleted. The security plugins take robot 1's own credentials and refuse
// robot 2's permissions, and a certificate the CRL revokes.
TEST(DdsCheck, TheSecurityPluginsSayWhatTheyMakeOfTheCredentials) {
  namespace agent = covor::agent;
  const char* src = std::getenv("COVOR_SOURCE_DIR");
  const std::string root = src ? src : ".";
  const auto dir = std::filesystem::temp_directory_path() / "covor_dds_check_certs";
  std::filesystem::remove_all(dir);
  ASSERT_EQ(std::system((root + "/scripts/swarm-certs " + dir.string() + " 1 2 > /dev/null").c_str()), 0);
  const std::string d = dir.string() + "/";
  agent::AgentConfig c;
  c.domain_id = 205;
  c.dds_security = {d + "ca.pem", d + "agent_1.pem", d + "agent_1.key", d + "ca.pem", d + "governance.p7s",
                    d + "permissions_1.p7s", d + "crl.pem"};
  const auto trial = [](std::uint32_t domain, const covor::net::SecurityFiles& files) {
    return agent::collectDdsMessages([&] { return covor::net::trySecureParticipant(domain, files) == DDS_RETCODE_OK; });
  };
  const auto run = [&] {
    auto r = agent::checkDdsSecurity(c, trial);
    std::printf("%s", r.text.c_str());
    return r;
  };
  auto check = run();
  EXPECT_EQ(check.text, "security: DDS Security takes the credentials on domain 205 (certificate, key, permissions "
                        "and governance, CRL)\n");
  EXPECT_FALSE(check.start_fails);
  c.dds_security.permissions = d + "permissions_2.p7s";
  check = run();
  EXPECT_TRUE(check.start_fails);
  EXPECT_NE(check.text.find("security: DDS Security refuses the credentials on domain 205: Error occurred while "
                            "validating local permissions: Subject name is invalid"),
            std::string::npos);
  c.dds_security.permissions = d + "permissions_1.p7s";
  ASSERT_EQ(std::system((root + "/scripts/swarm-certs " + dir.string() + " --revoke 1 > /dev/null").c_str()), 0);
  check = run();
  EXPECT_TRUE(check.start_fails);
  EXPECT_NE(check.text.find("revoked"), std::string::npos);
  // Not secured: no line.
  EXPECT_EQ(agent::checkDdsSecurity(agent::AgentConfig{}, trial).text, "");

  // How long they stay valid (credential_dates.h), against OpenSSL's reading
  // of the same certificate.
  const std::string dates = (dir / "dates.txt").string();
  ASSERT_EQ(std::system(("openssl x509 -in " + d + "agent_1.pem -noout -startdate -enddate -dateopt iso_8601 > " +
                         dates).c_str()),
            0);
  std::ifstream in(dates);
  auto isoTime = [](const std::string& line) {  // notAfter=2036-12-22 01:20:09Z
    std::tm tm{};
    const std::string v = line.substr(line.find('=') + 1);
    tm.tm_year = std::stoi(v.substr(0, 4)) - 1900;
    tm.tm_mon = std::stoi(v.substr(5, 2)) - 1;
    tm.tm_mday = std::stoi(v.substr(8, 2));
    tm.tm_hour = std::stoi(v.substr(11, 2));
    tm.tm_min = std::stoi(v.substr(14, 2));
    tm.tm_sec = std::stoi(v.substr(17, 2));
    return static_cast<std::int64_t>(timegm(&tm));
  };
  std::string start_line, end_line;
  std::getline(in, start_line);
  std::getline(in, end_line);
  std::ifstream pem(d + "agent_1.pem");
  std::ostringstream pem_text;
  pem_text << pem.rdbuf();
  const auto v = agent::pemCertificateValidity(pem_text.str());
  ASSERT_EQ(v.size(), 1u);
  EXPECT_EQ(v[0].not_before, isoTime(start_line)) << start_line;
  EXPECT_EQ(v[0].not_after, isoTime(end_line)) << end_line;
  const std::int64_t end = *v[0].not_after;
  std::ifstream crl(d + "crl.pem");
  std::ostringstream crl_text;
  crl_text << crl.rdbuf();
  ASSERT_TRUE(agent::pemCrlNextUpdate(crl_text.str()));
  EXPECT_NEAR(static_cast<double>(*agent::pemCrlNextUpdate(crl_text.str()) - end), 0.0, 3600.0);  // both 3650 days
  std::ifstream perm(d + "permissions_1.p7s");
  std::ostringstream perm_text;
  perm_text << perm.rdbuf();
  EXPECT_EQ(agent::utcDate(*agent::permissionsValidity(perm_text.str()).not_after), "2040-01-01");
  EXPECT_EQ(agent::utcDate(*agent::permissionsValidity(perm_text.str()).not_before), "2020-01-01");
  EXPECT_FALSE(agent::pemCrlNextUpdate(pem_text.str()));
  // A zone offset: 02:00 at +02:00 and 00:30 at -01:00 are 00:00 and 01:30 UTC.
  const auto zoned = agent::permissionsValidity(
      "<validity><not_before>2030-06-01T02:00:00+02:00</not_before><not_after>2030-06-01T00:30:00-01:00</not_after>"
      "</validity>");
  ASSERT_TRUE(zoned.not_before && zoned.not_after);
  EXPECT_EQ(*zoned.not_after - *zoned.not_before, 5400);
  EXPECT_EQ(agent::utcDate(*zoned.not_before), "2030-06-01");
  EXPECT_FALSE(agent::permissionsValidity("<not_after>2030-13-01T00:00:00</not_after>").not_after);
  EXPECT_TRUE(agent::pemCertificateValidity("-----BEGIN CERTIFICATE-----\nAAAA\n-----END CERTIFICATE-----\n").empty());

  const std::int64_t now = *v[0].not_before + 60;
  std::string line = agent::credentialValidity(c, now);
  std::printf("%s", line.c_str());
  EXPECT_NE(line.find("security: valid until " + agent::utcDate(end)), std::string::npos);
  EXPECT_NE(line.find("in 3649 days"), std::string::npos);
  EXPECT_NE(line.find("the permissions 2040-01-01"), std::string::npos);
  line = agent::credentialValidity(c, end - 5 * 86400 + 3600);
  std::printf("%s", line.c_str());
  EXPECT_NE(line.find("ends on " + agent::utcDate(end) + ", in 4 days: renew it before then"), std::string::npos);
  line = agent::credentialValidity(c, end + 86400);
  std::printf("%s", line.c_str());
  EXPECT_NE(line.find("ended on " + agent::utcDate(end)), std::string::npos);
  line = agent::credentialValidity(c, *v[0].not_before - 86400);  // a clock that is not set
  std::printf("%s", line.c_str());
  EXPECT_NE(line.find("the identity certificate is valid only from " + agent::utcDate(*v[0].not_before) +
                      ": until this robot's clock is past it"),
            std::string::npos);
  EXPECT_EQ(agent::credentialValidity(agent::AgentConfig{}, now), "");
  // A systemd credential that is there only inside the service: not tried.
  c.systemd_credentials = {{"agent.json:/dds_security/private_key", "/run/credentials/covor-agent.service/none.key"}};
  bool tried = false;
  const auto outside = agent::checkDdsSecurity(c, [&](std::uint32_t, const covor::net::SecurityFiles&) {
    tried = true;
    return agent::DdsTrial{};
  });
  EXPECT_FALSE(tried);
  EXPECT_FALSE(outside.start_fails);
  EXPECT_EQ(outside.text, "security: the credentials not tried: /run/credentials/covor-agent.service/none.key is "
                          "there only inside the service\n");
  EXPECT_EQ(agent::credentialValidity(c, now), "");
  covor::net::shutdownDds();
  std::filesystem::remove_all(dir);
}
