#include "covor/agent/service_check.h"

#include <grp.h>
#include <pwd.h>
#include <sys/stat.h>

#include <array>
#include <filesystem>
#include <optional>
#include <set>
#include <system_error>

#include <fmt/format.h>

namespace covor::agent {

namespace fs = std::filesystem;

namespace {

bool under(const fs::path& p, const fs::path& dir) {
  auto d = dir.begin(), q = p.begin();
  for (; d != dir.end(); ++d, ++q) {
    if (d->empty()) continue;  // a trailing separator
    if (q == p.end() || *q != *d) return false;
  }
  return true;
}

// The path as written (absolute, normalised) and with its links resolved: a
// sandbox rule holds for either (a link into /home is hidden too).
std::array<fs::path, 2> forms(const std::string& path) {
  std::error_code ec;
  const fs::path lexical = fs::absolute(path, ec).lexically_normal();
  fs::path canonical = fs::weakly_canonical(lexical, ec);
  if (ec) canonical = lexical;
  return {lexical, canonical};
}

std::optional<std::string> firstUnder(const std::array<fs::path, 2>& p, const std::vector<std::string>& dirs) {
  for (const auto& d : dirs)
    for (const auto& q : p)
      if (under(q, d)) return d;
  return std::nullopt;
}

std::string ownerName(uid_t uid) {
  struct passwd pw {};
  struct passwd* res = nullptr;
  std::array<char, 1024> buf{};
  if (getpwuid_r(uid, &pw, buf.data(), buf.size(), &res) == 0 && res) return res->pw_name;
  return std::to_string(uid);
}

std::string groupName(gid_t gid) {
  struct group gr {};
  struct group* res = nullptr;
  std::array<char, 4096> buf{};
  if (getgrgid_r(gid, &gr, buf.data(), buf.size(), &res) == 0 && res) return res->gr_name;
  return std::to_string(gid);
}

std::set<gid_t> groupIds(const std::vector<std::string>& names) {
  std::set<gid_t> out;
  for (const auto& n : names) {
    struct group gr {};
    struct group* res = nullptr;
    std::array<char, 4096> buf{};
    if (getgrnam_r(n.c_str(), &gr, buf.data(), buf.size(), &res) == 0 && res) out.insert(res->gr_gid);
  }
  return out;
}

// The permission bits (r = 4, w = 2, x = 1) that apply to a user who owns
// nothing and is in `gids` only.
unsigned bitsFor(const struct stat& st, const std::set<gid_t>& gids) {
  const unsigned mode = static_cast<unsigned>(st.st_mode);
  return gids.count(st.st_gid) ? (mode >> 3) & 7u : mode & 7u;
}

std::string modeText(const struct stat& st) {
  return fmt::format("mode {:o}, owner {}, group {}", static_cast<unsigned>(st.st_mode) & 07777u,
                     ownerName(st.st_uid), groupName(st.st_gid));
}

std::string groupsText(const std::vector<std::string>& groups) {
  std::string s;
  for (const auto& g : groups) s += (s.empty() ? "" : ", ") + g;
  return s.empty() ? "no group" : "groups " + s;
}

}  // namespace

std::vector<ServicePath> servicePaths(const AgentConfig& c, const std::string& config_path) {
  using Need = ServicePath::Need;
  std::vector<ServicePath> out;
  auto add = [&](const std::string& what, const std::string& path, Need need = Need::kRead) {
    if (!path.empty()) out.push_back({what, path, need});
  };
  add("configuration", config_path);
  if (c.use_scenario) {
    add("/scenario/gt", c.gt_path);
    add("/scenario/times", c.times_path);
    add("/scenario/vo_trajectory", c.scenario.vo_trajectory);
  }
  if (c.odometry_source == "trajectory") add("/odometry/trajectory", c.trajectory_path);
  if (c.odometry_source == "images") add("/odometry/kitti", c.images_kitti);
  if (c.odometry_source == "video") add("/odometry/video", c.video_path);
  if (c.odometry_source == "camera" && c.camera.device.rfind("/dev/", 0) == 0)
    add("/odometry/camera/device", c.camera.device, Need::kReadWrite);
  if (c.ranging_source == "csv") add("/ranging/csv", c.csv_path);
  if (c.ranging_source == "serial") add("/ranging/device", c.serial.device, Need::kReadWrite);
  if (c.dds_config.rfind("file://", 0) == 0) add("/dds_config", c.dds_config.substr(7));
  std::set<std::string> credentials;
  for (const auto& cr : c.systemd_credentials) credentials.insert(cr.file);
  const net::SecurityFiles& s = c.dds_security;
  for (const auto& [key, file] : {std::pair<const char*, const std::string&>{"identity_ca", s.identity_ca},
                                  {"identity_certificate", s.identity_certificate},
                                  {"private_key", s.private_key},
                                  {"permissions_ca", s.permissions_ca},
                                  {"governance", s.governance},
                                  {"permissions", s.permissions},
                                  {"crl", s.crl}})
    if (!credentialUnit(file)) add(std::string("/dds_security/") + key, file);
  add("/output_dir", c.output_dir, Need::kWriteDir);
  if (c.journal.enabled && !c.journal.path.empty())
    add("/journal/path", fs::path(c.journal.path).parent_path().string(), Need::kWriteDir);
  return out;
}

std::vector<std::string> serviceProblems(const std::vector<ServicePath>& paths, const ServiceSandbox& box) {
  using Need = ServicePath::Need;
  std::vector<std::string> out;
  const std::set<gid_t> gids = groupIds(box.groups);
  const auto state = forms(box.state_dir);
  for (const auto& u : paths) {
    const auto p = forms(u.path);
    const std::string head = u.what + " " + u.path + ": ";
    if (const auto d = firstUnder(p, box.hidden)) {
      out.push_back(head + "under " + *d + ", which the service does not see (ProtectHome=yes)");
      continue;
    }
    const bool in_state = under(p[0], state[0]) || under(p[1], state[1]);
    if (const auto d = firstUnder(p, box.private_tmp); d && !in_state) {
      out.push_back(head + "under " + *d + ", of which the service has its own (PrivateTmp=yes): " +
                    (u.need == Need::kWriteDir ? "what it writes there is gone when it stops"
                                               : "it does not see this file"));
      continue;
    }
    if (u.need == Need::kWriteDir) {
      if (!in_state)
        out.push_back(head + "read-only for the service (ProtectSystem=strict): it writes only in " + box.state_dir +
                      " (StateDirectory)");
      continue;  // systemd makes the state directory the dynamic user's
    }
    std::error_code ec;
    if (!fs::exists(p[1], ec)) continue;  // the other checks say so
    if (in_state) continue;
    // Every directory on the way must let it through, and the file itself be
    // readable (and writable, for a device).
    bool barred = false;
    for (fs::path dir = p[1].parent_path(); !barred; dir = dir.parent_path()) {
      struct stat st {};
      if (::stat(dir.c_str(), &st) == 0 && (bitsFor(st, gids) & 1u) == 0) {
        out.push_back(head + "the directory " + dir.string() + " (" + modeText(st) +
                      ") does not let the service's dynamic user through (it is in " + groupsText(box.groups) +
                      " only)");
        barred = true;
      }
      if (dir == dir.root_path() || dir.empty()) break;
    }
    if (barred) continue;
    struct stat st {};
    if (::stat(p[1].c_str(), &st) != 0) continue;
    const bool is_dir = S_ISDIR(st.st_mode);
    const unsigned want = u.need == Need::kReadWrite ? 6u : is_dir ? 5u : 4u;
    if ((bitsFor(st, gids) & want) != want)
      out.push_back(head + "the service's dynamic user may not " +
                    (u.need == Need::kReadWrite ? "read and write it" : "read it") + " (" + modeText(st) +
                    "; it is in " + groupsText(box.groups) + " only)" +
                    (u.what == "/dds_security/private_key"
                         ? ": hand the key over as a systemd credential (LoadCredential=, docs/security.md)"
                         : ""));
  }
  return out;
}

}  // namespace covor::agent
