#include "covor/agent/service_unit.h"

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <system_error>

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

// Reads a whole file, or says why it cannot.
std::optional<std::string> slurp(const fs::path& p, std::string& why) {
  std::ifstream in(p, std::ios::binary);
  if (!in) {
    why = std::system_category().message(errno);
    return std::nullopt;
  }
  std::ostringstream s;
  s << in.rdbuf();
  if (in.bad()) {
    why = "read error";
    return std::nullopt;
  }
  return s.str();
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
  // Drop-ins by file name: the most specific drop-in directory, then the
  // earliest directory of the load path, that holds a name gives it.
  std::map<std::string, fs::path> dropins;
  for (const auto& sub : dropinDirs(name))
    for (const auto& d : path) {
      const fs::path dir = fs::path(d) / sub;
      if (!fs::is_directory(dir, ec)) continue;
      for (const auto& e : fs::directory_iterator(dir, ec)) {
        const std::string base = e.path().filename().string();
        if (e.path().extension() == ".conf") dropins.emplace(base, e.path());
      }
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

std::vector<std::string> unitWords(const std::string& value) {
  std::vector<std::string> out;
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
      if (in_word) out.push_back(w);
      w.clear();
      in_word = false;
    } else {
      w += c;
      in_word = true;
    }
  }
  if (in_word) out.push_back(w);
  return out;
}

std::optional<bool> unitBool(const std::string& value) {
  const std::string v = lower(trim(value));
  if (v == "1" || v == "yes" || v == "y" || v == "true" || v == "t" || v == "on") return true;
  if (v == "0" || v == "no" || v == "n" || v == "false" || v == "f" || v == "off") return false;
  return std::nullopt;
}

std::optional<std::string> resolveSpecifiers(const std::string& value, const std::string& unit_name) {
  const auto dot = unit_name.rfind('.');
  const std::string stem = unit_name.substr(0, dot);
  const auto at = stem.find('@');
  const std::string prefix = stem.substr(0, at), instance = at == std::string::npos ? "" : stem.substr(at + 1);
  const std::map<char, std::string> known = {{'n', unit_name}, {'N', stem},          {'p', prefix},
                                             {'i', instance},  {'S', "/var/lib"},    {'C', "/var/cache"},
                                             {'L', "/var/log"}, {'t', "/run"},        {'T', "/tmp"},
                                             {'V', "/var/tmp"}, {'E', "/etc"},        {'%', "%"}};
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

}  // namespace covor::agent
