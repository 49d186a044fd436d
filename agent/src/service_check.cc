#include "covor/agent/service_check.h"

#include <fnmatch.h>
#include <grp.h>
#include <pwd.h>
#include <sys/stat.h>
#include <sys/sysmacros.h>
#include <sys/xattr.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <charconv>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <optional>
#include <set>
#include <system_error>
#include <utility>

#include <fmt/format.h>

#include "covor/net/cyclone_config.h"
#include "user_db.h"

namespace covor::agent {

namespace fs = std::filesystem;

namespace {

using Access = ServiceSandbox::Access;
using Rule = ServiceSandbox::Rule;

bool under(const fs::path& p, const fs::path& dir) {
  auto d = dir.begin(), q = p.begin();
  for (; d != dir.end(); ++d, ++q) {
    if (d->empty()) continue;  // a trailing separator
    if (q == p.end() || *q != *d) return false;
  }
  return true;
}

std::size_t depth(const fs::path& p) {
  std::size_t n = 0;
  for (const auto& c : p)
    if (!c.empty() && c != "/") ++n;
  return n;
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

// ---- the user database ----------------------------------------------------

using userdb::lookup;

std::string ownerName(uid_t uid) {
  return lookup<passwd>(getpwuid_r, uid, [](const passwd& p) { return std::string(p.pw_name); })
      .value_or(std::to_string(uid));
}

std::string groupName(gid_t gid) {
  return lookup<group>(getgrgid_r, gid, [](const group& g) { return std::string(g.gr_name); })
      .value_or(std::to_string(gid));
}

std::optional<gid_t> groupId(const std::string& name) {
  if (auto g = lookup<group>(getgrnam_r, name.c_str(), [](const group& e) { return e.gr_gid; })) return g;
  gid_t id = 0;  // a numeric group, within gid_t
  const auto [end, ec] = std::from_chars(name.data(), name.data() + name.size(), id);
  if (ec == std::errc() && end == name.data() + name.size() && !name.empty()) return id;
  return std::nullopt;
}

struct Account {
  std::string name;
  uid_t uid = 0;
  gid_t gid = 0;
  std::string home;
};

// A user by name, or by a numeric UID (User=1234), as systemd takes either;
// a UID without an entry is a user of that UID and the group of that GID.
std::optional<Account> account(const std::string& name) {
  auto take = [](const passwd& p) { return Account{p.pw_name, p.pw_uid, p.pw_gid, p.pw_dir}; };
  if (auto a = lookup<passwd>(getpwnam_r, name.c_str(), take)) return a;
  uid_t uid = 0;
  const auto [end, ec] = std::from_chars(name.data(), name.data() + name.size(), uid);
  if (ec != std::errc() || end != name.data() + name.size() || name.empty()) return std::nullopt;
  if (auto a = lookup<passwd>(getpwuid_r, uid, take)) return a;
  return Account{name, uid, static_cast<gid_t>(uid), "/"};
}

// The groups of the user database that `a` is in, by name.
std::vector<std::string> dbGroups(const Account& a) {
  std::vector<gid_t> g(64);
  int n = static_cast<int>(g.size());
  if (getgrouplist(a.name.c_str(), a.gid, g.data(), &n) < 0) {
    g.resize(static_cast<std::size_t>(n));
    if (getgrouplist(a.name.c_str(), a.gid, g.data(), &n) < 0) n = 0;
  }
  std::vector<std::string> out;
  for (int i = 0; i < n; ++i) out.push_back(groupName(g[static_cast<std::size_t>(i)]));
  return out;
}

// ---- whom it runs as -------------------------------------------------------

struct Who {
  ServiceSandbox::User kind = ServiceSandbox::User::kDynamic;
  uid_t uid = 0;
  std::set<gid_t> gids;
  std::string text;         // "the service's dynamic user"
  std::string groups_text;  // "groups dialout, video"
};

Who whoOf(const ServiceSandbox& box) {
  Who w;
  w.kind = box.user;
  w.uid = box.uid;
  for (const auto& n : box.groups)
    if (const auto g = groupId(n)) w.gids.insert(*g);
  if (box.user == ServiceSandbox::User::kStatic) w.gids.insert(box.gid);
  w.text = box.user == ServiceSandbox::User::kStatic ? "the service's user " + box.user_name
                                                     : std::string("the service's dynamic user");
  std::string g;
  for (const auto& n : box.groups) g += (g.empty() ? "" : ", ") + n;
  w.groups_text = g.empty() ? "no group" : "groups " + g;
  return w;
}

// The permission bits (r = 4, w = 2, x = 1) of `st` for `w`, by the mode.
unsigned bitsFor(const struct stat& st, const Who& w) {
  if (w.kind == ServiceSandbox::User::kRoot) return 7u;
  const unsigned mode = static_cast<unsigned>(st.st_mode);
  if (w.kind == ServiceSandbox::User::kStatic && st.st_uid == w.uid) return (mode >> 6) & 7u;
  return w.gids.count(st.st_gid) ? (mode >> 3) & 7u : mode & 7u;
}

std::string modeText(const struct stat& st) {
  return fmt::format("mode {:o}, owner {}, group {}", static_cast<unsigned>(st.st_mode) & 07777u,
                     ownerName(st.st_uid), groupName(st.st_gid));
}

// A POSIX access ACL (the system.posix_acl_access xattr: version 2, then
// entries of tag u16, permissions u16, id u32, little-endian).
struct AclEntry {
  std::uint16_t tag, perm;
  std::uint32_t id;
};
constexpr std::uint16_t kUserObj = 0x01, kUser = 0x02, kGroupObj = 0x04, kGroup = 0x08, kMask = 0x10, kOther = 0x20;

std::optional<std::vector<AclEntry>> accessAcl(const fs::path& p) {
  std::array<std::uint8_t, 4096> buf{};
  const ssize_t n = ::getxattr(p.c_str(), "system.posix_acl_access", buf.data(), buf.size());
  if (n < 4) return std::nullopt;
  auto u16 = [&](std::size_t at) { return static_cast<std::uint16_t>(buf[at] | (buf[at + 1] << 8)); };
  if (u16(0) != 2 || (static_cast<std::size_t>(n) - 4) % 8 != 0) return std::nullopt;
  std::vector<AclEntry> out;
  for (std::size_t at = 4; at + 8 <= static_cast<std::size_t>(n); at += 8)
    out.push_back({u16(at), u16(at + 2),
                   static_cast<std::uint32_t>(u16(at + 4)) | (static_cast<std::uint32_t>(u16(at + 6)) << 16)});
  return out;
}

// Whether `w` may access the file as `want` asks: by its ACL when it has one
// (acl(5): the owner's entry, a named user's, the group class, other; named
// entries and the owning group through the mask), else by its mode.
bool allowed(const struct stat& st, const std::optional<std::vector<AclEntry>>& acl, const Who& w, unsigned want) {
  if (!acl) return (bitsFor(st, w) & want) == want;
  if (w.kind == ServiceSandbox::User::kRoot) return true;
  const bool is_static = w.kind == ServiceSandbox::User::kStatic;
  unsigned mask = 7u;
  for (const auto& e : *acl)
    if (e.tag == kMask) mask = e.perm;
  auto has = [&](unsigned perm) { return (perm & want) == want; };
  if (is_static && st.st_uid == w.uid) {
    for (const auto& e : *acl)
      if (e.tag == kUserObj) return has(e.perm);
    return false;
  }
  for (const auto& e : *acl)
    if (is_static && e.tag == kUser && e.id == w.uid) return has(e.perm & mask);
  bool in_group_class = false;
  for (const auto& e : *acl) {
    const bool match = (e.tag == kGroupObj && w.gids.count(st.st_gid)) || (e.tag == kGroup && w.gids.count(e.id));
    if (!match) continue;
    in_group_class = true;
    if (has(e.perm & mask)) return true;
  }
  if (in_group_class) return false;
  for (const auto& e : *acl)
    if (e.tag == kOther) return has(e.perm);
  return false;
}

bool allowed(const fs::path& p, const struct stat& st, const Who& w, unsigned want) {
  return allowed(st, accessAcl(p), w, want);
}

// For a refusal: the ACL, when the file has one.
std::string aclText(const fs::path& p) {
  return accessAcl(p) ? "; nor does its ACL let it (getfacl " + p.string() + ")" : "";
}

// ---- the rules over a path -------------------------------------------------

struct Rules {
  const ServiceSandbox& box;
  std::vector<std::array<fs::path, 2>> paths;  // each rule's path as written and resolved

  explicit Rules(const ServiceSandbox& b) : box(b) {
    for (const auto& r : b.rules) paths.push_back(forms(r.path));
  }
  bool covers(std::size_t i, const std::array<fs::path, 2>& p) const {
    return under(p[0], paths[i][0]) || under(p[1], paths[i][1]) || under(p[1], paths[i][0]);
  }
  // The deepest bind whose destination holds `p` (as the service names it).
  const ServiceSandbox::Bind* bindOver(const std::array<fs::path, 2>& p) const {
    const ServiceSandbox::Bind* best = nullptr;
    for (const auto& b : box.binds)
      if (under(p[0], b.dest) && (!best || depth(b.dest) > depth(best->dest))) best = &b;
    return best;
  }
  // What hides `p` though a bind at depth `bound` shows it: an inaccessible
  // path anywhere above it, a tmpfs below the bind's destination.
  const Rule* hiddenOver(const std::array<fs::path, 2>& p, std::size_t bound) const {
    for (std::size_t i = 0; i < box.rules.size(); ++i) {
      const Rule& r = box.rules[i];
      if (covers(i, p) && (r.access == Access::kHidden || (r.access == Access::kTmpfs && depth(paths[i][0]) > bound)))
        return &r;
    }
    return nullptr;
  }
  // A hidden or private rule over `p`, or else the deepest other one.
  const Rule* over(const std::array<fs::path, 2>& p) const {
    for (const Access a : {Access::kHidden, Access::kTmpfs, Access::kPrivateTmp})
      for (std::size_t i = 0; i < box.rules.size(); ++i)
        if (box.rules[i].access == a && covers(i, p)) return &box.rules[i];
    const Rule* best = nullptr;
    std::size_t best_depth = 0;
    for (std::size_t i = 0; i < box.rules.size(); ++i) {
      const Rule& r = box.rules[i];
      if (!covers(i, p)) continue;
      const std::size_t d = depth(paths[i][0]);
      if (!best || d > best_depth || (d == best_depth && (r.access == Access::kOwn || best->access != Access::kOwn))) {
        best = &r;
        best_depth = d;
      }
    }
    return best;
  }
  // Where it may write: "/var/lib/covor (StateDirectory=covor)", …
  std::string writable() const {
    std::string s;
    for (const auto& r : box.rules)
      if (r.access == Access::kOwn || (r.access == Access::kWritable && r.why != "an API file system"))
        s += (s.empty() ? "" : ", ") + r.path + " (" + r.why + ")";
    for (const auto& b : box.binds)
      if (!b.read_only) s += (s.empty() ? "" : ", ") + b.dest + " (" + b.why + ")";
    return s.empty() ? "no directory" : s;
  }
};

// The group of a device's major number in /proc/devices ("ttyACM", "mem").
std::optional<std::string> deviceGroup(bool is_char, unsigned major) {
  std::ifstream in("/proc/devices");
  bool in_section = false;
  for (std::string line; std::getline(in, line);) {
    if (line == "Character devices:" || line == "Block devices:") {
      in_section = (line[0] == 'C') == is_char;
      continue;
    }
    std::istringstream f(line);
    unsigned m = 0;
    std::string name;
    if (in_section && (f >> m >> name) && m == major) return name;
  }
  return std::nullopt;
}

// Why the unit's device rules keep it from opening `dev` for reading and
// writing, or nothing.
std::optional<std::string> deviceDenied(const fs::path& dev, const ServiceSandbox& box) {
  const bool restricted = box.device_policy != "auto" || !box.device_allow.empty();
  struct stat st {};
  if (!restricted || ::stat(dev.c_str(), &st) != 0 || !(S_ISCHR(st.st_mode) || S_ISBLK(st.st_mode)))
    return std::nullopt;
  static constexpr const char* kPseudo[] = {"/dev/null", "/dev/zero", "/dev/full", "/dev/random", "/dev/urandom"};
  if (box.device_policy != "strict" && std::find(std::begin(kPseudo), std::end(kPseudo), dev.string()) != std::end(kPseudo))
    return std::nullopt;
  const bool is_char = S_ISCHR(st.st_mode);
  const auto group = deviceGroup(is_char, major(st.st_rdev));
  std::string listed;
  for (const auto& e : box.device_allow) {
    listed += (listed.empty() ? "" : ", ") + e.spec + " " + e.perms + " (" + e.why + ")";
    const std::string kind = is_char ? "char-" : "block-";
    std::error_code ec;
    const bool match =
        e.spec.rfind(kind, 0) == 0
            ? group && ::fnmatch(e.spec.substr(kind.size()).c_str(), group->c_str(), 0) == 0
            : fs::weakly_canonical(e.spec, ec) == dev;
    if (match && e.perms.find('r') != std::string::npos && e.perms.find('w') != std::string::npos)
      return std::nullopt;
  }
  return "a device (" + std::string(is_char ? "char-" : "block-") + group.value_or("?") +
         ") that the unit's device rules keep closed to it (DevicePolicy=" + box.device_policy + "; DeviceAllow= " +
         (listed.empty() ? "lists none" : "lets it open only " + listed) + ")";
}

// Why the service cannot use `path` as `need` says, or nothing.
std::optional<std::string> outOfReach(const std::string& path, ServicePath::Need need, const Rules& rules,
                                      const Who& who) {
  using Need = ServicePath::Need;
  const ServiceSandbox& box = rules.box;
  auto p = forms(path);
  const Rule* r = nullptr;
  Rule bound;  // a bind's: the host's file behind it is judged
  if (const auto* bd = rules.bindOver(p)) {
    if (const Rule* h = rules.hiddenOver(p, depth(bd->dest)))
      return "under " + h->path + ", which the service does not see (" + h->why + ")";
    const fs::path host = (fs::path(bd->source) / p[0].lexically_relative(bd->dest)).lexically_normal();
    bound = {bd->dest, bd->read_only ? Access::kReadOnly : Access::kWritable, bd->why + ", from " + host.string()};
    p = forms(host.string());
    r = &bound;
  } else {
    r = rules.over(p);
  }
  const Access a = r ? r->access : Access::kWritable;
  if (a == Access::kHidden || a == Access::kTmpfs)
    return "under " + r->path + ", which the service does not see (" + r->why + ")";
  if (a == Access::kPrivateTmp)
    return "under " + r->path + ", of which the service has its own (" + r->why + "): " +
           (need == Need::kWriteDir ? "what it writes there is gone when it stops" : "it does not see this file");
  if (need == Need::kReadWrite && box.private_devices && under(p[1], "/dev"))
    return std::string("a device, and the service has a /dev of its own without physical devices (PrivateDevices=yes)");
  if (need == Need::kReadWrite)
    if (auto why = deviceDenied(p[1], box)) return why;
  if (a == Access::kOwn) return std::nullopt;  // systemd makes it the service user's
  std::error_code ec;
  if (need == Need::kWriteDir) {
    if (a == Access::kReadOnly) return "read-only for the service (" + r->why + "): it writes only in " + rules.writable();
    // Writable as the modes allow: the directory, or the nearest one there
    // that it would be made in.
    fs::path dir = p[1];
    while (!fs::exists(dir, ec) && dir.has_relative_path()) dir = dir.parent_path();
    struct stat st {};
    if (::stat(dir.c_str(), &st) != 0 || allowed(dir, st, who, 3u)) return std::nullopt;
    return who.text + " may not write in " + dir.string() + " (" + modeText(st) + "; it is in " + who.groups_text +
           " only" + aclText(dir) + ")";
  }
  if (!fs::exists(p[1], ec)) return std::nullopt;  // the other checks say so
  // Every directory on the way must let it through, and the file itself be
  // readable (and writable, for a device).
  for (fs::path dir = p[1].parent_path();; dir = dir.parent_path()) {
    struct stat st {};
    if (::stat(dir.c_str(), &st) == 0 && !allowed(dir, st, who, 1u))
      return "the directory " + dir.string() + " (" + modeText(st) + ") does not let " + who.text + " through (it is in " +
             who.groups_text + " only" + aclText(dir) + ")";
    if (dir == dir.root_path() || dir.empty()) break;
  }
  struct stat st {};
  if (::stat(p[1].c_str(), &st) != 0) return std::nullopt;
  const unsigned want = need == Need::kReadWrite ? 6u : S_ISDIR(st.st_mode) ? 5u : 4u;
  if (allowed(p[1], st, who, want)) return std::nullopt;
  return who.text + " may not " + (need == Need::kReadWrite ? "read and write it" : "read it") + " (" + modeText(st) +
         "; it is in " + who.groups_text + " only" + aclText(p[1]) + ")";
}

// ---- the unit's settings ---------------------------------------------------

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

// ExecStart='s words as the command gets them (specifiers resolved, the
// unit's environment substituted), and its prefixes ("@-:+!") taken off the
// first; what the environment leaves unknown goes to `notes`, what fails
// every start to `problems`.
struct Exec {
  std::vector<std::string> argv;
  std::string prefixes;
};

std::optional<Exec> execStart(const ServiceUnit& u, std::vector<std::string>* notes = nullptr,
                              std::vector<std::string>* problems = nullptr) {
  const auto all = u.list("ExecStart");
  if (all.empty()) return std::nullopt;
  Exec e;
  std::vector<std::string> words = unitWords(all.back().value);
  if (words.empty()) return std::nullopt;
  std::string& first = words.front();
  const auto n = first.find_first_not_of("@-:+!");
  e.prefixes = first.substr(0, n == std::string::npos ? first.size() : n);
  first.erase(0, e.prefixes.size());
  for (auto& w : words) w = resolveSpecifiers(w, u).value_or(w);
  const UnitEnvironment env = unitEnvironment(u);
  std::vector<std::string> unset;
  // ":" runs the command without substitution.
  e.argv = e.prefixes.find(':') != std::string::npos ? words : expandCommand(words, env.vars, unset);
  if (e.argv.empty()) return std::nullopt;
  if (notes) {
    for (const auto& v : unset) {
      const bool passed = std::find(env.passed.begin(), env.passed.end(), v) != env.passed.end();
      notes->push_back("$" + v + " in ExecStart= (" + all.back().file + "): " +
                       (passed ? "passed from the manager's environment (PassEnvironment=)"
                               : "the unit does not set it (it is empty unless the manager's environment has it)"));
    }
    notes->insert(notes->end(), env.ignored.begin(), env.ignored.end());
  }
  if (problems) problems->insert(problems->end(), env.problems.begin(), env.problems.end());
  return e;
}

}  // namespace

ServiceSandbox sandboxOf(const ServiceUnit& u) {
  ServiceSandbox b;
  b.rules.clear();
  b.groups.clear();
  b.unit = u.name;
  auto value = [&](const char* key, const std::string& dflt) {
    const auto s = u.last(key);
    return s ? s->value : dflt;
  };
  auto flag = [&](const char* key) {
    const auto s = u.last(key);
    if (!s) return false;
    const auto v = unitBool(s->value);
    if (!v) b.not_judged.push_back(std::string(key) + "=" + s->value + " (not a boolean) in " + s->file);
    return v.value_or(false);
  };
  auto path = [&](const std::string& w, const UnitSetting& s) -> std::optional<std::string> {
    auto r = resolveSpecifiers(w, u);
    if (!r) b.not_judged.push_back(s.key + "=" + w + " in " + s.file + " (a specifier not resolved here)");
    return r;
  };
  const auto exec = execStart(u, &b.notes, &b.problems);
  const std::string prefixes = exec ? exec->prefixes : "";
  const bool dynamic = flag("DynamicUser");

  // Credentials are handed over even to a "+" command.
  for (const char* key : {"LoadCredential", "LoadCredentialEncrypted", "SetCredential", "SetCredentialEncrypted"})
    for (const auto& s : u.list(key)) {
      const auto colon = s.value.find(':');
      const std::string id = s.value.substr(0, colon);
      const bool load = std::string(key).rfind("Load", 0) == 0;
      const std::string source = !load ? "" : colon == std::string::npos ? id : s.value.substr(colon + 1);
      b.credentials.push_back({id, key, load ? resolveSpecifiers(source, u).value_or(source) : "", s.file});
    }
  for (const auto& s : u.list("ImportCredential"))
    for (const auto& w : unitWords(s.value)) b.imported.push_back(w);

  // WorkingDirectory=: "-" (may be missing) and "~" (the user's home); one
  // that is not absolute systemd ignores.
  std::string wd = value("WorkingDirectory", "/");
  if (!wd.empty() && wd[0] == '-') wd.erase(0, 1);
  auto workingDir = [&](const std::string& home) {
    const std::string d = wd == "~" ? home : resolveSpecifiers(wd, u).value_or(wd);
    if (fs::path(d).is_absolute()) return d;
    b.not_judged.push_back("WorkingDirectory=" + wd + " (not an absolute path, or a specifier not resolved here)");
    return std::string("/");
  };

  if (prefixes.find('+') != std::string::npos) {  // full privileges: no sandbox, root
    b.user = ServiceSandbox::User::kRoot;
    b.working_dir = workingDir("/root");
    return b;
  }

  // Whom it runs as.
  const std::string stem = u.name.substr(0, u.name.rfind('.'));
  const auto user = u.last("User");
  // User=, Group= and SupplementaryGroups= may hold specifiers (User=%p).
  auto resolved = [&](const std::string& v) { return resolveSpecifiers(v, u).value_or(v); };
  const std::string user_name = user ? resolved(user->value) : dynamic ? stem : "";
  std::string home = "/";
  if (prefixes.find('!') != std::string::npos || (!dynamic && user_name.empty()) || user_name == "root" ||
      user_name == "0") {
    b.user = ServiceSandbox::User::kRoot;
    home = "/root";
  } else if (const auto a = account(user_name)) {  // a static user of that name is used, dynamic or not
    b.user = ServiceSandbox::User::kStatic;
    b.user_name = a->name;
    b.uid = a->uid;
    b.gid = a->gid;
    home = a->home;
    if (const auto g = u.last("Group")) {
      if (const auto gid = groupId(resolved(g->value)))
        b.gid = *gid;
      else
        b.problems.push_back("Group=" + g->value + " in " + g->file + ": no such group: every start fails");
    }
    b.groups = dbGroups(*a);
    if (std::find(b.groups.begin(), b.groups.end(), groupName(b.gid)) == b.groups.end())
      b.groups.insert(b.groups.begin(), groupName(b.gid));
  } else if (!dynamic) {
    b.user = ServiceSandbox::User::kRoot;  // judged as root; the start fails anyway
    b.problems.push_back("User=" + user_name + " in " + user->file +
                         ": no such user on this host: every start fails (or set DynamicUser=yes)");
  }
  for (const auto& s : u.list("SupplementaryGroups"))
    for (const auto& word : unitWords(s.value)) {
      const std::string g = resolved(word);
      if (!groupId(g)) b.problems.push_back("SupplementaryGroups=" + word + " in " + s.file + ": no such group: every start fails");
      if (std::find(b.groups.begin(), b.groups.end(), g) == b.groups.end()) b.groups.push_back(g);
    }
  b.working_dir = workingDir(home);

  // The file system: what DynamicUser=yes implies first.
  std::string protect_system = lower(value("ProtectSystem", "no")), protect_home = lower(value("ProtectHome", "no"));
  if (unitBool(protect_home) == std::optional<bool>(true)) protect_home = "yes";
  const bool private_tmp_set = flag("PrivateTmp");
  bool private_tmp = private_tmp_set;
  std::string implied;
  if (dynamic) {
    protect_system = "strict";
    if (unitBool(protect_home) == std::optional<bool>(false)) {
      protect_home = "read-only";
      implied = ", implied by DynamicUser=yes";
    }
    private_tmp = true;
  }
  auto add = [&](const std::string& p, Access a, const std::string& why) { b.rules.push_back({p, a, why}); };
  if (protect_system == "strict") {
    add("/", Access::kReadOnly, "ProtectSystem=strict");
    for (const char* api : {"/dev", "/proc", "/sys"}) add(api, Access::kWritable, "an API file system");
  } else if (protect_system == "full" || unitBool(protect_system) == std::optional<bool>(true)) {
    const bool full = protect_system == "full";
    for (const char* d : {"/usr", "/boot", "/efi"}) add(d, Access::kReadOnly, "ProtectSystem=" + protect_system);
    if (full) add("/etc", Access::kReadOnly, "ProtectSystem=full");
  } else if (unitBool(protect_system) != std::optional<bool>(false)) {
    b.not_judged.push_back("ProtectSystem=" + protect_system + " (not a value systemd 252 knows)");
  }
  const bool home_hidden = protect_home == "tmpfs" || unitBool(protect_home) == std::optional<bool>(true);
  if (home_hidden || protect_home == "read-only")
    for (const char* d : {"/home", "/root", "/run/user"})
      add(d, protect_home == "tmpfs" ? Access::kTmpfs : home_hidden ? Access::kHidden : Access::kReadOnly,
          "ProtectHome=" + protect_home + implied);
  else if (unitBool(protect_home) != std::optional<bool>(false))
    b.not_judged.push_back("ProtectHome=" + protect_home + " (not a value systemd 252 knows)");
  if (private_tmp)
    for (const char* d : {"/tmp", "/var/tmp"})
      add(d, Access::kPrivateTmp, dynamic && !private_tmp_set ? "PrivateTmp=yes, implied by DynamicUser=yes" : "PrivateTmp=yes");
  const std::pair<const char*, Access> lists[] = {{"ReadOnlyPaths", Access::kReadOnly},
                                                  {"ReadWritePaths", Access::kWritable},
                                                  {"InaccessiblePaths", Access::kHidden},
                                                  {"TemporaryFileSystem", Access::kTmpfs}};
  for (const auto& [key, access] : lists)
    for (const auto& s : u.list(key))
      for (const auto& fields : unitWordFields(s.value)) {
        // Only TemporaryFileSystem=PATH:OPTIONS has fields; in the others a
        // ":" is part of the path.
        std::string w = fields.front();
        if (std::string(key) != "TemporaryFileSystem")
          for (std::size_t k = 1; k < fields.size(); ++k) w += ":" + fields[k];
        while (!w.empty() && (w[0] == '-' || w[0] == '+')) w.erase(0, 1);
        const auto p = path(w, s);
        if (p && !fs::path(*p).is_absolute())  // systemd ignores it, with a warning
          b.not_judged.push_back(std::string(key) + "=" + w + " in " + s.file + " (not an absolute path: ignored)");
        else if (p)
          add(fs::path(*p).lexically_normal().string(), access, std::string(key) + "= in " + s.file);
      }
  for (const auto& d : kUnitDirectorySettings) {
    if (!d.own) continue;
    const std::string key = d.key, base = d.base;
    for (const auto& s : u.list(key))
      for (const auto& fields : unitWordFields(s.value)) {
        const std::string& name = fields.front();  // NAME[:SYMLINK]
        const auto p = path(name, s);
        const fs::path rel = p ? fs::path(*p).lexically_normal() : fs::path();
        if (p && (rel.empty() || rel.is_absolute() || *rel.begin() == ".." || rel == "."))
          b.not_judged.push_back(key + "=" + name + " in " + s.file +
                                 " (not a relative directory name: systemd refuses it)");
        else if (p)
          add(base + rel.string(), Access::kOwn, key + "=" + *p);
      }
  }
  b.private_devices = flag("PrivateDevices");
  for (const auto& s : u.list("DeviceAllow")) {
    const auto w = unitWords(s.value);
    if (!w.empty()) b.device_allow.push_back({w[0], w.size() > 1 ? w[1] : "rwm", "DeviceAllow= in " + s.file});
  }
  if (flag("ProtectClock")) b.device_allow.push_back({"char-rtc", "r", "ProtectClock=yes"});
  if (const auto s = u.last("DevicePolicy")) {
    b.device_policy = lower(s->value);
    if (b.device_policy != "auto" && b.device_policy != "closed" && b.device_policy != "strict") {
      b.not_judged.push_back("DevicePolicy=" + s->value + " in " + s->file + " (not a policy systemd knows)");
      b.device_policy = "auto";
    }
  }
  // RestrictAddressFamilies=: an allow list, or a deny list when the first
  // assignment starts with "~"; "none" allows none.
  if (const auto families = u.list("RestrictAddressFamilies"); !families.empty()) {
    const bool deny = families.front().value.rfind('~', 0) == 0;
    std::set<std::string> listed;
    for (const auto& s : families) {
      std::string v = s.value;
      if (!v.empty() && v[0] == '~') v.erase(0, 1);
      for (const auto& w : unitWords(v))
        if (w != "none") listed.insert(w);
      b.address_families_file = s.file;
    }
    if (deny) {
      std::vector<std::string> all = {"AF_UNIX", "AF_INET", "AF_INET6", "AF_NETLINK", "AF_PACKET"};
      all.erase(std::remove_if(all.begin(), all.end(), [&](const std::string& f) { return listed.count(f) > 0; }),
                all.end());
      b.address_families = all;  // of the families that matter here
    } else {
      b.address_families = std::vector<std::string>(listed.begin(), listed.end());
    }
  }
  b.restrict_realtime = flag("RestrictRealtime");
  // BindPaths=[-]SOURCE[:DEST[:OPTIONS]], and the read-only kind.
  for (const char* key : {"BindPaths", "BindReadOnlyPaths"})
    for (const auto& s : u.list(key))
      for (const auto& fields : unitWordFields(s.value)) {
        std::string src = fields.front();  // "\:" is a ":" of a path
        if (!src.empty() && src[0] == '-') src.erase(0, 1);
        const std::string dest = fields.size() > 1 ? fields[1] : src;
        const std::string w = fields.size() > 1 ? src + ":" + dest : src;
        const auto ps = path(src, s), pd = path(dest, s);
        if (!ps || !pd) continue;
        if (!fs::path(*ps).is_absolute() || !fs::path(*pd).is_absolute()) {
          b.not_judged.push_back(std::string(key) + "=" + w + " in " + s.file + " (not absolute paths: ignored)");
          continue;
        }
        b.binds.push_back({fs::path(*ps).lexically_normal().string(), fs::path(*pd).lexically_normal().string(),
                           std::string(key) == "BindReadOnlyPaths", std::string(key) + "= in " + s.file});
      }
  for (const char* key : {"RootDirectory", "RootImage", "MountImages", "ExtensionImages", "ExtensionDirectories"})
    for (const auto& s : u.list(key)) b.not_judged.push_back(std::string(key) + "= in " + s.file);
  return b;
}

std::optional<std::string> unitConfigPath(const ServiceUnit& u) {
  const auto exec = execStart(u);
  if (!exec) return std::nullopt;
  const auto& argv = exec->argv;
  for (std::size_t i = 1; i + 1 < argv.size(); ++i) {
    if (argv[i] != "--config" && argv[i] != "-c") continue;
    const std::string& p = argv[i + 1];
    if (fs::path(p).is_absolute()) return p;
    return (fs::path(sandboxOf(u).working_dir) / p).lexically_normal().string();
  }
  return std::nullopt;
}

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
  if (c.ranging_source == "pipe") {  // made at the start unless it is there
    if (fs::exists(c.pipe.path, ec))
      add("/ranging/pipe", c.pipe.path);
    else
      add("/ranging/pipe", fs::absolute(c.pipe.path, ec).parent_path().string(), Need::kWriteDir);
  }
  // The files of the Cyclone configurations (net/cyclone_config.h), and the
  // trace files they write, once each.
  std::set<std::string> cyclone_files;
  for (const auto& d : ddsDomains(c)) {
    for (const auto& part : net::cycloneConfigParts(d.xml))
      if (!part.is_xml && cyclone_files.insert(part.text).second) add(d.key, part.text);
    const auto trace = net::cycloneTraceFile(cycloneTexts(d.xml), d.domain_id);
    const auto target = trace ? traceTarget(*trace) : std::nullopt;
    if (target && cyclone_files.insert(target->path).second)
      add(d.key + " (Tracing/OutputFile)", target->path, target->directory ? Need::kWriteDir : Need::kReadWrite);
  }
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
  const Rules rules(box);
  const Who who = whoOf(box);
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
    if (auto why = outOfReach(path, u.need, rules, who))
      out.push_back(head + *why +
                    (u.what == "/dds_security/private_key"
                         ? ": hand the key over as a systemd credential (LoadCredential=, docs/security.md)"
                         : ""));
    else if (moved)
      out.push_back(head + (fs::exists(path) ? "not the file that a start from here takes" : "there is no such file"));
  }
  return out;
}

std::vector<std::string> ddsProblems(const AgentConfig& c, const ServiceSandbox& box) {
  std::vector<std::string> out;
  // Each configuration once, under the key of the first domain that takes it.
  std::vector<std::pair<std::string, std::string>> configs;
  for (const auto& d : ddsDomains(c))
    if (std::none_of(configs.begin(), configs.end(), [&](const auto& k) { return k.second == d.xml; }))
      configs.emplace_back(d.key, d.xml);
  // The contents of each <element> (lower case) of an XML text, comments
  // left out (a configuration keeps the alternatives it does not use there).
  auto contents = [](std::string l, const std::string& element) {
    for (auto at = l.find("<!--"); at != std::string::npos; at = l.find("<!--", at)) {
      const auto end = l.find("-->", at + 4);
      l.erase(at, end == std::string::npos ? std::string::npos : end + 3 - at);
    }
    std::vector<std::string> found;
    const std::string open = "<" + element + ">", close = "</" + element + ">";
    for (auto at = l.find(open); at != std::string::npos; at = l.find(open, at + 1)) {
      const auto end = l.find(close, at);
      found.push_back(l.substr(at + open.size(), end == std::string::npos ? std::string::npos : end - at - open.size()));
    }
    return found;
  };
  for (const auto& [key, list] : configs) {
    bool raweth = false, realtime = false;
    for (const auto& t : cycloneTexts(list)) {
      const std::string l = lower(t);
      for (const auto& v : contents(l, "transport")) raweth = raweth || v.find("raweth") != std::string::npos;
      for (const auto& v : contents(l, "class")) realtime = realtime || v.find("realtime") != std::string::npos;
    }
    const auto& af = box.address_families;
    if (raweth && af && std::find(af->begin(), af->end(), "AF_PACKET") == af->end())
      out.push_back(key + ": Cyclone's raw Ethernet transport (raweth) needs AF_PACKET, which RestrictAddressFamilies= (" +
                    box.address_families_file + ") leaves out: the swarm's network would not open (add AF_PACKET in a "
                    "drop-in)");
    if (realtime && box.restrict_realtime)
      out.push_back(key + ": a thread of the real-time scheduling class, which RestrictRealtime=yes refuses (set "
                          "RestrictRealtime=no in a drop-in, or use the default class)");
  }
  return out;
}

std::vector<CredentialCheck> credentialChecks(const std::vector<AgentConfig::Credential>& named,
                                              const ServiceSandbox& box, const std::vector<std::string>& credstores) {
  std::vector<CredentialCheck> out;
  const std::string own_dir = "/run/credentials/" + box.unit + "/";
  for (const auto& cr : named) {
    const std::string head = cr.key + " " + cr.file + ": ";
    const std::string unit = credentialUnit(cr.file).value_or("?");
    if (unit != box.unit) {
      out.push_back({head + "a credential of " + unit + ", but the agent runs as " + box.unit +
                         ", whose credentials are in " + own_dir + ": a start of it is refused",
                     true});
      continue;
    }
    const std::string id = cr.file.substr(own_dir.size());
    const ServiceSandbox::Credential* given = nullptr;
    std::string from_dir;  // LoadCredential=ID:DIR gives ID_NAME for each file NAME in it
    for (const auto& c : box.credentials) {
      std::error_code ec;
      if (c.id == id) given = &c;
      else if (c.setting.rfind("Load", 0) == 0 && id.rfind(c.id + "_", 0) == 0 && fs::is_directory(c.source, ec)) {
        given = &c;
        from_dir = (fs::path(c.source) / id.substr(c.id.size() + 1)).string();
      }
    }
    if (!given) {
      const auto g = std::find_if(box.imported.begin(), box.imported.end(),
                                  [&](const std::string& glob) { return ::fnmatch(glob.c_str(), id.c_str(), 0) == 0; });
      if (g != box.imported.end())
        out.push_back({head + "ImportCredential=" + *g +
                           " takes it from the service manager's credentials or a credential store",
                       false});
      else
        out.push_back({head + box.unit + " hands over no credential " + id + ": add LoadCredential=" + id +
                           ":FILE to it (systemctl edit " + box.unit.substr(0, box.unit.rfind('.')) +
                           "; docs/security.md): a start of it is refused",
                       true});
      continue;
    }
    const std::string how = given->setting + "= in " + given->file;
    if (given->setting.rfind("Set", 0) == 0) {
      out.push_back({head + how + " gives it", false});
      continue;
    }
    std::error_code ec;
    const std::string src = from_dir.empty() ? given->source : from_dir;
    if (fs::path(src).is_absolute()) {
      const auto st = fs::status(src, ec);
      if (fs::is_regular_file(st))
        out.push_back({head + how + " loads it from " + src, false});
      else if (fs::is_socket(st))
        out.push_back({head + how + " reads it from the socket " + src + " at each start", false});
      else if (!fs::exists(st))
        out.push_back({head + how + " loads it from " + src + ", which does not exist: every start fails", true});
      else
        out.push_back({head + how + " loads it from " + src + ", which is not a file: every start fails", true});
      continue;
    }
    // A name: the manager's own credentials, then the credential stores.
    std::vector<std::string> stores = credstores;
    if (given->setting == "LoadCredentialEncrypted")
      for (const auto& s : credstores) stores.push_back(s + ".encrypted");
    std::string found;
    for (const auto& s : stores)
      if (found.empty() && fs::is_regular_file(fs::path(s) / src, ec)) found = (fs::path(s) / src).string();
    out.push_back({head + how + (found.empty() ? " takes " + src + " from the service manager's own credentials, "
                                                 "since no credential store here holds it"
                                               : " loads it from the credential store: " + found),
                   false});
  }
  return out;
}

namespace {
bool sameFile(const std::string& a, const std::string& b) {
  if (a.empty() || b.empty()) return false;
  std::error_code ea, eb;
  const auto pa = fs::weakly_canonical(a, ea), pb = fs::weakly_canonical(b, eb);
  return !ea && !eb && pa == pb;
}
}  // namespace

ServiceReport serviceReport(const AgentConfig& c, const std::string& config_path, const ServiceSetup& setup) {
  ServiceReport r;
  const std::string head = "service: " + setup.name;
  auto line = [&](const std::string& s) { r.text += s + "\n"; };
  const bool installed_config = sameFile(config_path, setup.installed_config);
  const UnitLookup lookup = loadServiceUnit(setup.name, setup.unit_path);
  ServiceSandbox box;
  if (lookup.outcome == UnitLookup::Outcome::kMasked) {
    if (installed_config) {
      line(head + " is masked (" + lookup.masked_by + "): systemd starts nothing of it (systemctl unmask " +
           setup.name + ")");
      r.start_fails = true;
    }
    return r;
  }
  if (lookup.outcome == UnitLookup::Outcome::kNotFound) {
    if (!installed_config) return r;
    std::error_code ec;
    if (!setup.installed_unit.empty() && fs::is_regular_file(setup.installed_unit, ec)) {
      line(head + " is installed as " + setup.installed_unit +
           ", which is not on systemd's unit path: systemd does not know it (systemctl link " + setup.installed_unit +
           ", or install with the prefix /usr/local or /usr)");
      ServiceUnit shipped;
      shipped.name = setup.name;
      addUnitFile(setup.installed_unit, shipped);
      for (const auto& f : shipped.unreadable) line(head + ": cannot read " + f + ": judged without it");
      box = sandboxOf(shipped);
    } else {
      line(head + " is not installed (not on systemd's unit path): judged as config/covor-agent.service.in sets it");
    }
  } else {
    const ServiceUnit& u = lookup.unit;
    const auto runs = unitConfigPath(u);
    std::error_code ec;
    if (runs && !fs::exists(*runs, ec) && !ec) {  // whichever configuration is checked: the unit cannot start
      line(head + " runs covor-agent --config '" + *runs +
           "' (its ExecStart=, as systemd substitutes it), and there is no such file: every start fails");
      r.start_fails = r.start_fails || installed_config;
    }
    if (!runs || !sameFile(config_path, *runs)) {
      if (installed_config)
        line(head + (runs ? " runs covor-agent --config " + *runs : std::string(" names no --config")) +
             " (its ExecStart=), not this file: its sandbox is judged for that one");
      return r;
    }
    std::string files;
    for (std::size_t i = 0; i < u.files.size(); ++i)
      files += (i == 0 ? "" : i == 1 ? "; drop-ins " : ", ") + u.files[i];
    for (const auto& f : unitEnvironment(u).files) files += "; environment " + f;
    line(head + " as systemd loads it: " + files);
    for (const auto& f : u.unreadable) line(head + ": cannot read " + f + ": judged without it");
    box = sandboxOf(u);
  }
  for (const auto& p : box.problems) {
    line(head + ": " + p);
    r.start_fails = true;
  }
  for (const auto& n : box.notes) line(head + ": " + n);
  for (const auto& n : box.not_judged)
    line(head + " sets " + n + ": not followed here; the paths are judged as this host sees them");
  const auto problems = serviceProblems(servicePaths(c, config_path), box);
  if (problems.empty()) line(head + " reaches every file this configuration names");
  for (const auto& p : problems) line(head + " cannot use " + p);
  for (const auto& p : ddsProblems(c, box)) line(head + ": " + p);
  for (const auto& cc : credentialChecks(c.systemd_credentials, box, setup.credstores)) {
    line(head + " credential " + cc.text);
    r.start_fails = r.start_fails || cc.start_fails;
  }
  return r;
}

}  // namespace covor::agent
