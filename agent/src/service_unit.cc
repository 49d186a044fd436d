#include "covor/agent/service_unit.h"

#include <glob.h>
#include <pwd.h>
#include <sys/utsname.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <system_error>

#include "text_file.h"
#include "user_db.h"

namespace covor::agent {

namespace fs = std::filesystem;

namespace {

std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t\r");
  if (b == std::string::npos) return "";
  const auto e = s.find_last_not_of(" \t\r");
  return s.substr(b, e - b + 1);
}

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

// A unit file or drop-in that masks: a link to /dev/null, or an empty file.
bool masks(const fs::path& p) {
  std::error_code ec;
  if (fs::is_symlink(p, ec) && fs::read_symlink(p, ec) == "/dev/null") return true;
  return fs::is_regular_file(p, ec) && fs::file_size(p, ec) == 0 && !ec;
}

// The drop-in directory names of a service, most specific first:
// covor-agent.service.d, covor-.service.d, service.d.
std::vector<std::string> dropinDirs(const std::string& name) {
  const auto dot = name.rfind('.');
  const std::string stem = name.substr(0, dot), type = dot == std::string::npos ? "" : name.substr(dot + 1);
  std::vector<std::string> out = {name + ".d"};
  for (auto dash = stem.rfind('-', stem.size() - 2); !stem.empty() && dash != std::string::npos;
       dash = dash == 0 ? std::string::npos : stem.rfind('-', dash - 1))
    out.push_back(stem.substr(0, dash + 1) + "." + type + ".d");
  if (!type.empty()) out.push_back(type + ".d");
  return out;
}

}  // namespace

std::vector<UnitSetting> ServiceUnit::list(const std::string& key) const {
  std::vector<UnitSetting> out;
  for (const auto& s : settings) {
    if (s.key != key) continue;
    if (s.value.empty())
      out.clear();
    else
      out.push_back(s);
  }
  return out;
}

std::optional<UnitSetting> ServiceUnit::last(const std::string& key) const {
  std::optional<UnitSetting> out;
  for (const auto& s : settings)
    if (s.key == key) out = s.value.empty() ? std::nullopt : std::optional<UnitSetting>(s);
  return out;
}

std::vector<std::string> systemUnitPath() {
  const std::vector<std::string> usual = {
      "/etc/systemd/system.control", "/run/systemd/system.control", "/run/systemd/transient",
      "/run/systemd/generator.early", "/etc/systemd/system",        "/run/systemd/system",
      "/run/systemd/generator",       "/usr/local/lib/systemd/system", "/lib/systemd/system",
      "/usr/lib/systemd/system",      "/run/systemd/generator.late"};
  const char* env = std::getenv("SYSTEMD_UNIT_PATH");  // NOLINT(concurrency-mt-unsafe): read once, at --check
  if (!env || !*env) return usual;
  std::vector<std::string> out;
  std::string s = env;
  const bool append = s.back() == ':';
  std::stringstream in(s);
  for (std::string part; std::getline(in, part, ':');)
    if (!part.empty()) out.push_back(part);
  if (append) out.insert(out.end(), usual.begin(), usual.end());
  return out;
}

void parseUnitText(const std::string& text, const std::string& file, ServiceUnit& unit) {
  std::istringstream in(text);
  std::string section, raw;
  int n = 0;
  while (std::getline(in, raw)) {
    ++n;
    const int first = n;
    std::string line = trim(raw);
    if (line.empty() || line[0] == '#' || line[0] == ';') continue;
    // "\" at the end continues the line; comment lines within are skipped.
    while (!line.empty() && line.back() == '\\' && std::getline(in, raw)) {
      ++n;
      line.back() = ' ';
      const std::string next = trim(raw);
      if (!next.empty() && (next[0] == '#' || next[0] == ';')) continue;
      line += next;
    }
    if (!line.empty() && line.back() == '\\') line.pop_back();
    line = trim(line);  // a continued "\" alone leaves only what follows
    if (line.empty()) continue;
    if (line[0] == '[') {
      section = line.back() == ']' ? line.substr(1, line.size() - 2) : "";
      continue;
    }
    const auto eq = line.find('=');
    if (section != "Service" || eq == std::string::npos || eq == 0) continue;
    unit.settings.push_back({trim(line.substr(0, eq)), trim(line.substr(eq + 1)), file, first});
  }
}

UnitLookup loadServiceUnit(const std::string& name, const std::vector<std::string>& path) {
  UnitLookup r;
  std::error_code ec;
  fs::path unit_file;
  for (const auto& d : path) {
    const fs::path p = fs::path(d) / name;
    if (!fs::exists(fs::symlink_status(p, ec))) continue;
    if (masks(p)) {
      r.outcome = UnitLookup::Outcome::kMasked;
      r.masked_by = p.string();
      return r;
    }
    unit_file = p;
    break;
  }
  if (unit_file.empty()) return r;
  r.outcome = UnitLookup::Outcome::kFound;
  ServiceUnit& u = r.unit;
  u.name = name;
  u.host = hostSpecifiers();
  // Drop-ins by file name: of the unit's own and its dash-prefix directories,
  // the earliest directory of the load path, and in it the most specific, that
  // holds a name gives it; only then the type's (service.d). This is the
  // order of systemd 252's DropInPaths (tests/deployment_drill.sh compares
  // them): /etc/systemd/system/covor-.service.d/x.conf wins over
  // /run/systemd/system/covor-agent.service.d/x.conf, and
  // /usr/lib/systemd/system/covor-agent.service.d/x.conf over
  // /etc/systemd/system/service.d/x.conf.
  std::vector<std::string> subs = dropinDirs(name);
  std::string type_dir;
  if (name.rfind('.') != std::string::npos) {
    type_dir = subs.back();
    subs.pop_back();
  }
  std::vector<fs::path> dirs;
  for (const auto& d : path)
    for (const auto& sub : subs) dirs.push_back(fs::path(d) / sub);
  if (!type_dir.empty())
    for (const auto& d : path) dirs.push_back(fs::path(d) / type_dir);
  std::map<std::string, fs::path> dropins;
  for (const auto& dir : dirs) {
    if (!fs::is_directory(dir, ec)) continue;
    // increment(ec): a directory that cannot be read further ends its list (operator++ would throw).
    for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec))
      if (it->path().extension() == ".conf") dropins.emplace(it->path().filename().string(), it->path());
  }
  std::vector<fs::path> files = {unit_file};
  for (const auto& [base, p] : dropins)
    if (!masks(p)) files.push_back(p);
  for (const auto& f : files) addUnitFile(f.string(), u);
  return r;
}

void addUnitFile(const std::string& file, ServiceUnit& unit) {
  std::string why;
  if (const auto text = slurp(file, why)) {
    unit.files.push_back(file);
    parseUnitText(*text, file, unit);
  } else {
    unit.unreadable.push_back(file + ": " + why);
  }
}

namespace {

// Words of `value` (whitespace separates, quotes group, "\" escapes); with
// `sep`, each word split into fields at a `sep` that is not quoted or escaped.
std::vector<std::vector<std::string>> tokens(const std::string& value, char sep) {
  std::vector<std::vector<std::string>> out;
  std::vector<std::string> fields;
  std::string w;
  bool in_word = false;
  char quote = 0;
  for (std::size_t i = 0; i < value.size(); ++i) {
    const char c = value[i];
    if (c == '\\' && i + 1 < value.size()) {
      w += value[++i];
      in_word = true;
    } else if (quote) {
      if (c == quote)
        quote = 0;
      else
        w += c;
    } else if (c == '"' || c == '\'') {
      quote = c;
      in_word = true;
    } else if (c == ' ' || c == '\t') {
      if (in_word) {
        fields.push_back(w);
        out.push_back(fields);
      }
      fields.clear();
      w.clear();
      in_word = false;
    } else if (sep && c == sep) {
      fields.push_back(w);
      w.clear();
      in_word = true;
    } else {
      w += c;
      in_word = true;
    }
  }
  if (in_word) {
    fields.push_back(w);
    out.push_back(fields);
  }
  return out;
}

}  // namespace

std::vector<std::string> unitWords(const std::string& value) {
  std::vector<std::string> out;
  for (auto& f : tokens(value, 0)) out.push_back(f.front());
  return out;
}

std::vector<std::vector<std::string>> unitWordFields(const std::string& value) { return tokens(value, ':'); }

std::optional<bool> unitBool(const std::string& value) {
  const std::string v = lower(trim(value));
  if (v == "1" || v == "yes" || v == "y" || v == "true" || v == "t" || v == "on") return true;
  if (v == "0" || v == "no" || v == "n" || v == "false" || v == "f" || v == "off") return false;
  return std::nullopt;
}

namespace {

// systemd's unit_name_unescape: "-" is "/", "\xNN" the byte NN.
std::string unitUnescape(const std::string& s) {
  std::string out;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '-') {
      out += '/';
    } else if (s[i] == '\\' && i + 3 < s.size() && s[i + 1] == 'x' && std::isxdigit(static_cast<unsigned char>(s[i + 2])) &&
               std::isxdigit(static_cast<unsigned char>(s[i + 3]))) {
      out += static_cast<char>(std::stoi(s.substr(i + 2, 2), nullptr, 16));
      i += 3;
    } else {
      out += s[i];
    }
  }
  return out;
}

// The first line of a file, trimmed; empty when it cannot be read.
std::string firstLine(const char* path) {
  std::ifstream in(path);
  std::string l;
  std::getline(in, l);
  return trim(l);
}

// KEY=VALUE lines of os-release(5) and machine-info(5), quotes taken off.
std::map<std::string, std::string> keyValues(const char* path) {
  std::map<std::string, std::string> out;
  std::ifstream in(path);
  for (std::string l; std::getline(in, l);) {
    const auto eq = l.find('=');
    if (l.empty() || l[0] == '#' || eq == std::string::npos) continue;
    auto w = unitWords(l.substr(eq + 1));
    out[trim(l.substr(0, eq))] = w.empty() ? "" : w.front();
  }
  return out;
}

}  // namespace

SpecifierHost hostSpecifiers() {
  SpecifierHost h;
  h.known = true;
  char name[256] = {};
  if (::gethostname(name, sizeof name - 1) == 0) h.hostname = name;
  h.pretty_hostname = keyValues("/etc/machine-info")["PRETTY_HOSTNAME"];
  // root's login shell from the user database, as systemd 252 takes %s
  // (/bin/bash on Debian: the deployment drill compares them).
  h.root_shell = userdb::lookup<passwd>(getpwuid_r, uid_t{0}, [](const passwd& p) {
                   return std::string(p.pw_shell ? p.pw_shell : "");
                 }).value_or("");
  if (h.root_shell.empty()) h.root_shell = "/bin/sh";
  h.machine_id = firstLine("/etc/machine-id");
  h.boot_id = firstLine("/proc/sys/kernel/random/boot_id");
  h.boot_id.erase(std::remove(h.boot_id.begin(), h.boot_id.end(), '-'), h.boot_id.end());
  struct utsname u {};
  if (::uname(&u) == 0) {
    h.kernel_release = u.release;
    // systemd's names of the common machines (its architecture.h).
    const std::map<std::string, std::string> arch = {
        {"x86_64", "x86-64"}, {"i386", "x86"},   {"i486", "x86"},     {"i586", "x86"},     {"i686", "x86"},
        {"aarch64", "arm64"}, {"armv7l", "arm"}, {"armv6l", "arm"},   {"riscv64", "riscv64"},
        {"ppc64le", "ppc64-le"}, {"ppc64", "ppc64"}, {"s390x", "s390x"}};
    if (const auto a = arch.find(u.machine); a != arch.end()) h.architecture = a->second;
  }
  auto os = keyValues("/etc/os-release");
  if (os.empty()) os = keyValues("/usr/lib/os-release");
  for (const char* k : {"ID", "VERSION_ID", "VARIANT_ID", "BUILD_ID", "IMAGE_ID", "IMAGE_VERSION"})
    if (os.count(k)) h.os_release[k] = os[k];
  return h;
}

std::optional<std::string> resolveSpecifiers(const std::string& value, const ServiceUnit& unit) {
  const std::string& unit_name = unit.name;
  const auto dot = unit_name.rfind('.');
  const std::string stem = unit_name.substr(0, dot);
  const auto at = stem.find('@');
  const std::string prefix = stem.substr(0, at), instance = at == std::string::npos ? "" : stem.substr(at + 1);
  const auto dash = prefix.rfind('-');
  const std::string final_part = dash == std::string::npos ? prefix : prefix.substr(dash + 1);
  const std::string path_of = at == std::string::npos ? prefix : instance;  // %f
  std::map<char, std::string> known = {
      {'n', unit_name}, {'N', stem}, {'p', prefix}, {'P', unitUnescape(prefix)}, {'i', instance},
      {'I', unitUnescape(instance)}, {'j', final_part}, {'J', unitUnescape(final_part)},
      {'f', path_of == "-" ? "/" : "/" + unitUnescape(path_of)},
      {'S', "/var/lib"}, {'C', "/var/cache"}, {'L', "/var/log"}, {'t', "/run"}, {'T', "/tmp"}, {'V', "/var/tmp"},
      {'E', "/etc"}, {'d', "/run/credentials/" + unit_name},
      // The manager's own user, not User= (systemd.unit(5)).
      {'h', "/root"}, {'u', "root"}, {'U', "0"}, {'g', "root"}, {'G', "0"}, {'%', "%"}};
  if (!unit.files.empty()) {
    // A unit file linked from the load path is taken where it really is.
    std::error_code ec;
    fs::path y = unit.files.front();
    if (fs::is_symlink(y, ec)) {
      const fs::path real = fs::canonical(y, ec);
      if (!ec) y = real;
    }
    known['y'] = y.string();
    known['Y'] = y.parent_path().string();
  }
  const SpecifierHost& h = unit.host;
  auto host = [&](char k, const std::string& v) {
    if (!v.empty()) known[k] = v;
  };
  const std::string short_host = h.hostname.substr(0, h.hostname.find('.'));
  host('H', h.hostname);
  host('l', short_host);
  host('q', h.pretty_hostname.empty() ? short_host : h.pretty_hostname);
  host('m', h.machine_id);
  host('b', h.boot_id);
  host('v', h.kernel_release);
  host('a', h.architecture);
  host('s', h.root_shell);
  if (h.known)
    for (const auto& [k, field] : std::map<char, const char*>{{'o', "ID"},       {'w', "VERSION_ID"},
                                                               {'W', "VARIANT_ID"}, {'B', "BUILD_ID"},
                                                               {'M', "IMAGE_ID"},   {'A', "IMAGE_VERSION"}}) {
      const auto f = h.os_release.find(field);
      known[k] = f == h.os_release.end() ? "" : f->second;
    }
  std::string out;
  for (std::size_t i = 0; i < value.size(); ++i) {
    if (value[i] != '%') {
      out += value[i];
      continue;
    }
    if (i + 1 == value.size()) return std::nullopt;
    const auto k = known.find(value[++i]);
    if (k == known.end()) return std::nullopt;
    out += k->second;
  }
  return out;
}

namespace {

bool isVariableName(const std::string& n) {
  if (n.empty() || std::isdigit(static_cast<unsigned char>(n[0]))) return false;
  return std::all_of(n.begin(), n.end(), [](unsigned char c) { return std::isalnum(c) || c == '_'; });
}

}  // namespace

std::vector<std::pair<std::string, std::string>> parseEnvironmentFile(const std::string& text) {
  // systemd's states: before a value (whitespace skipped), in an unquoted
  // part, in a single- or double-quoted part; parts run together until an
  // unquoted newline. Quotes within an unquoted part are kept.
  std::vector<std::pair<std::string, std::string>> out;
  const auto ws = [](char c) { return c == ' ' || c == '\t' || c == '\r'; };
  const std::size_t n = text.size();
  std::size_t i = 0;
  while (i < n) {
    while (i < n && (ws(text[i]) || text[i] == '\n')) ++i;
    if (i == n) break;
    if (text[i] == '#' || text[i] == ';') {  // a comment, to the end of its line ("\" continues it)
      for (; i < n && text[i] != '\n'; ++i)
        if (text[i] == '\\') ++i;
      continue;
    }
    std::string key;
    while (i < n && text[i] != '=' && text[i] != '\n') key += text[i++];
    if (i == n || text[i] == '\n') continue;  // no "=": ignored
    ++i;
    enum { kPre, kValue, kSingle, kDouble } state = kPre;
    std::string value;
    std::size_t keep = 0;  // the value up to its last character that is not trailing whitespace
    for (; i < n; ++i) {
      const char c = text[i];
      if (state == kSingle) {
        if (c == '\'') state = kPre; else value += c;
        keep = value.size();
      } else if (state == kDouble) {
        if (c == '"') {
          state = kPre;
        } else if (c == '\\' && i + 1 < n) {
          const char e = text[++i];
          if (e != '\n') {
            if (std::string("\"\\`$").find(e) == std::string::npos) value += '\\';
            value += e;
          }
        } else {
          value += c;
        }
        keep = value.size();
      } else if (c == '\n') {
        break;
      } else if (state == kPre && ws(c)) {
      } else if (state == kPre && (c == '\'' || c == '"')) {
        state = c == '\'' ? kSingle : kDouble;
      } else if (c == '\\' && i + 1 < n) {
        state = kValue;
        if (text[++i] != '\n') value += text[i];
        keep = value.size();
      } else {
        state = kValue;
        value += c;
        if (!ws(c)) keep = value.size();
      }
    }
    value.resize(keep);
    key = trim(key);
    if (isVariableName(key)) out.emplace_back(key, value);
  }
  return out;
}

UnitEnvironment unitEnvironment(const ServiceUnit& unit) {
  UnitEnvironment env;
  auto resolved = [&](const std::string& w) { return resolveSpecifiers(w, unit).value_or(w); };
  for (const auto& d : kUnitDirectorySettings) {
    std::string joined;
    for (const auto& s : unit.list(d.key))
      for (const auto& f : unitWordFields(s.value)) joined += (joined.empty() ? "" : ":") + (d.base + resolved(f.front()));
    if (!joined.empty()) env.vars[d.variable] = joined;
  }
  bool credentials = false;
  for (const char* key : {"LoadCredential", "LoadCredentialEncrypted", "SetCredential", "SetCredentialEncrypted",
                          "ImportCredential"})
    credentials = credentials || !unit.list(key).empty();
  if (credentials) env.vars["CREDENTIALS_DIRECTORY"] = "/run/credentials/" + unit.name;
  const auto user = unit.last("User");
  const auto dynamic = unit.last("DynamicUser");
  const std::string user_name =
      user ? resolved(user->value)
           : dynamic && unitBool(dynamic->value) == std::optional<bool>(true) ? unit.name.substr(0, unit.name.rfind('.'))
                                                                              : "";
  if (!user_name.empty()) env.vars["USER"] = env.vars["LOGNAME"] = user_name;
  for (const auto& s : unit.list("Environment"))
    for (const auto& w : unitWords(s.value)) {
      const auto eq = w.find('=');
      const std::string name = w.substr(0, eq);
      if (eq == std::string::npos || !isVariableName(name)) {
        env.ignored.push_back("Environment=" + w + " in " + s.file + " (not an assignment to a variable)");
        continue;
      }
      env.vars[name] = resolved(w.substr(eq + 1));
    }
  for (const auto& s : unit.list("EnvironmentFile")) {
    std::string pattern = s.value;
    const bool optional = !pattern.empty() && pattern[0] == '-';
    if (optional) pattern.erase(0, 1);
    pattern = resolved(pattern);
    if (!fs::path(pattern).is_absolute()) {
      env.ignored.push_back("EnvironmentFile=" + s.value + " in " + s.file + " (not an absolute path)");
      continue;
    }
    glob_t g{};
    const int rc = ::glob(pattern.c_str(), GLOB_NOSORT | GLOB_BRACE, nullptr, &g);
    std::vector<std::string> found;
    if (rc == 0)
      for (std::size_t k = 0; k < g.gl_pathc; ++k) found.emplace_back(g.gl_pathv[k]);
    ::globfree(&g);
    std::sort(found.begin(), found.end());
    // The files are read at the start, after ExecStartPre= (which may write
    // them): without that, a missing one fails every start.
    if (found.empty() && !optional && unit.list("ExecStartPre").empty())
      env.problems.push_back("EnvironmentFile=" + pattern + " in " + s.file +
                             ": there is no such file: every start fails (prefix it with \"-\" if it may be missing)");
    else if (found.empty() && !optional)
      env.ignored.push_back("EnvironmentFile=" + pattern + " in " + s.file +
                            " (no such file now: an ExecStartPre= may write it before the start reads it)");
    for (const auto& f : found) {
      std::string why;
      const auto text = slurp(f, why);
      if (!text && why == "not a regular file") {  // a pipe, say: systemd may read it, this check does not
        env.ignored.push_back("EnvironmentFile=" + f + " in " + s.file + " (not a regular file: not read here)");
        continue;
      }
      if (!text) {
        if (!optional) env.problems.push_back("EnvironmentFile=" + f + " in " + s.file + ": " + why + ": every start fails");
        continue;
      }
      env.files.push_back(f);
      for (auto& [k, v] : parseEnvironmentFile(*text)) env.vars[k] = v;
    }
  }
  for (const auto& s : unit.list("PassEnvironment"))
    for (const auto& w : unitWords(s.value)) env.passed.push_back(w);
  return env;
}

std::vector<std::string> expandCommand(const std::vector<std::string>& words,
                                       const std::map<std::string, std::string>& env,
                                       std::vector<std::string>& unset) {
  auto lookup = [&](const std::string& name) -> std::string {
    const auto v = env.find(name);
    if (v != env.end()) return v->second;
    if (std::find(unset.begin(), unset.end(), name) == unset.end()) unset.push_back(name);
    return "";
  };
  std::vector<std::string> out;
  for (const auto& w : words) {
    if (w.size() > 1 && w[0] == '$' && w[1] != '{' && w[1] != '$') {  // "$FOO": zero or more words
      for (auto& x : unitWords(lookup(w.substr(1)))) out.push_back(x);
      continue;
    }
    std::string r;
    for (std::size_t i = 0; i < w.size(); ++i) {
      if (w[i] == '$' && i + 1 < w.size() && w[i + 1] == '$') {
        r += '$';
        ++i;
      } else if (w[i] == '$' && i + 1 < w.size() && w[i + 1] == '{' && w.find('}', i) != std::string::npos) {
        const auto close = w.find('}', i);
        r += lookup(w.substr(i + 2, close - i - 2));
        i = close;
      } else {
        r += w[i];
      }
    }
    out.push_back(r);
  }
  return out;
}

}  // namespace covor::agent
