#include "covor/agent/service_check.h"

#include <grp.h>
#include <pwd.h>
#include <sys/stat.h>
#include <sys/xattr.h>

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

// A POSIX ACL on it, which may grant what the mode bits do not.
bool hasAcl(const fs::path& p) { return ::getxattr(p.c_str(), "system.posix_acl_access", nullptr, 0) > 0; }

std::string aclText(const fs::path& p) {
  return hasAcl(p) ? "; it has an ACL too, which may let it (getfacl " + p.string() + ")" : "";
}

std::string groupsText(const std::vector<std::string>& groups) {
  std::string s;
  for (const auto& g : groups) s += (s.empty() ? "" : ", ") + g;
  return s.empty() ? "no group" : "groups " + s;
}

// Why the service cannot use `path` as `need` says, or nothing.
std::optional<std::string> outOfReach(const std::string& path, ServicePath::Need need, const ServiceSandbox& box,
                                      const std::array<fs::path, 2>& state, const std::set<gid_t>& gids) {
  using Need = ServicePath::Need;
  const auto p = forms(path);
  if (const auto d = firstUnder(p, box.hidden)) return "under " + *d + ", which the service does not see (ProtectHome=yes)";
  const bool in_state = under(p[0], state[0]) || under(p[1], state[1]);
  if (const auto d = firstUnder(p, box.private_tmp); d && !in_state)
    return "under " + *d + ", of which the service has its own (PrivateTmp=yes): " +
           (need == Need::kWriteDir ? "what it writes there is gone when it stops" : "it does not see this file");
  if (need == Need::kWriteDir) {
    if (in_state) return std::nullopt;  // systemd makes the state directory the dynamic user's
    return "read-only for the service (ProtectSystem=strict): it writes only in " + box.state_dir + " (StateDirectory)";
  }
  std::error_code ec;
  if (!fs::exists(p[1], ec)) return std::nullopt;  // the other checks say so
  if (in_state) return std::nullopt;
  // Every directory on the way must let it through, and the file itself be
  // readable (and writable, for a device).
  for (fs::path dir = p[1].parent_path();; dir = dir.parent_path()) {
    struct stat st {};
    if (::stat(dir.c_str(), &st) == 0 && (bitsFor(st, gids) & 1u) == 0)
      return "the directory " + dir.string() + " (" + modeText(st) +
             ") does not let the service's dynamic user through (it is in " + groupsText(box.groups) + " only" +
             aclText(dir) + ")";
    if (dir == dir.root_path() || dir.empty()) break;
  }
  struct stat st {};
  if (::stat(p[1].c_str(), &st) != 0) return std::nullopt;
  const unsigned want = need == Need::kReadWrite ? 6u : S_ISDIR(st.st_mode) ? 5u : 4u;
  if ((bitsFor(st, gids) & want) == want) return std::nullopt;
  return std::string("the service's dynamic user may not ") +
         (need == Need::kReadWrite ? "read and write it" : "read it") + " (" + modeText(st) + "; it is in " +
         groupsText(box.groups) + " only" + aclText(p[1]) + ")";
}

}  // namespace

std::vector<ServicePath> servicePaths(const AgentConfig& c, const std::string& config_path) {
  using Need = ServicePath::Need;
  std::vector<ServicePath> out;
  auto add = [&](const std::string& what, const std::string& path, Need need = Need::kRead) {
    if (!path.empty()) out.push_back({what, path, need});
  };
  std::error_code ec;  // the unit names its configuration by its absolute path
  const fs::path conf = fs::weakly_canonical(config_path, ec);
  add("configuration", ec ? config_path : conf.string());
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
  // Cyclone configurations given as files (file://PATH; others are inline XML).
  auto ddsConfig = [&](const std::string& what, const std::string& cfg) {
    if (cfg.rfind("file://", 0) == 0) add(what, cfg.substr(7));
  };
  ddsConfig("/dds_config", c.dds_config);
  if (c.pose_output.enabled) ddsConfig("/pose_output/dds_config", c.pose_output.dds_config);
  if (c.tf_output.enabled) ddsConfig("/tf_output/dds_config", c.tf_output.dds_config);
  if (c.odometry_source == "ros2") ddsConfig("/odometry/ros2/dds_config", c.ros2.dds_config);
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
  std::vector<std::string> out;
  const std::set<gid_t> gids = groupIds(box.groups);
  const auto state = forms(box.state_dir);
  std::error_code cwd_ec;
  const fs::path cwd = fs::current_path(cwd_ec);
  for (const auto& u : paths) {
    std::string head = u.what + " " + u.path + ": ";
    std::string path = u.path;
    bool moved = false;  // a relative path that names another file for the service
    if (fs::path(path).is_relative()) {
      const fs::path theirs = (fs::path(box.working_dir) / path).lexically_normal();
      moved = static_cast<bool>(cwd_ec) || theirs != (cwd / path).lexically_normal();
      if (moved) head += "relative, so the service (in " + box.working_dir + ") takes " + theirs.string() + "; ";
      path = theirs.string();
    }
    if (auto why = outOfReach(path, u.need, box, state, gids))
      out.push_back(head + *why +
                    (u.what == "/dds_security/private_key"
                         ? ": hand the key over as a systemd credential (LoadCredential=, docs/security.md)"
                         : ""));
    else if (moved)
      out.push_back(head + (fs::exists(path) ? "not the file that a start from here takes" : "there is no such file"));
  }
  return out;
}

}  // namespace covor::agent
