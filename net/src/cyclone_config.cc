#include "covor/net/cyclone_config.h"

#include <cctype>

namespace covor::net {

namespace {
bool blank(char ch) { return ch == ' ' || ch == '\t' || ch == '\r' || ch == '\n'; }
std::string lower(std::string s) {
  for (char& ch : s) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  return s;
}
}  // namespace

std::vector<CycloneConfigPart> cycloneConfigParts(const std::string& list) {
  std::vector<CycloneConfigPart> out;
  std::size_t at = 0;
  while (at <= list.size()) {
    const std::size_t comma = list.find(',', at);
    const std::size_t end = comma == std::string::npos ? list.size() : comma;
    std::size_t b = at;
    while (b < end && blank(list[b])) ++b;
    if (b < end) {
      std::string part = list.substr(b, end - b);
      if (part[0] == '<')
        out.push_back({true, part});
      else
        out.push_back({false, part.rfind("file://", 0) == 0 ? part.substr(7) : part});
    }
    if (comma == std::string::npos) break;
    at = comma + 1;
  }
  return out;
}

std::vector<std::string> cycloneDomainIds(const std::string& xml) {
  std::string l = lower(xml);
  for (auto at = l.find("<!--"); at != std::string::npos; at = l.find("<!--", at)) {
    const auto end = l.find("-->", at + 4);
    l.erase(at, end == std::string::npos ? std::string::npos : end + 3 - at);
  }
  std::vector<std::string> ids;
  for (auto at = l.find("<domain"); at != std::string::npos; at = l.find("<domain", at + 7)) {
    const std::size_t name_end = at + 7;
    if (name_end < l.size() && !blank(l[name_end]) && l[name_end] != '>' && l[name_end] != '/') continue;  // <DomainX
    const auto close = l.find('>', name_end);
    const std::string attrs = l.substr(name_end, close == std::string::npos ? std::string::npos : close - name_end);
    std::string id = "any";
    for (std::size_t p = attrs.find("id"); p != std::string::npos; p = attrs.find("id", p + 2)) {
      if (p > 0 && !blank(attrs[p - 1])) continue;  // e.g. "xid"
      std::size_t q = p + 2;
      while (q < attrs.size() && blank(attrs[q])) ++q;
      if (q >= attrs.size() || attrs[q] != '=') continue;
      ++q;
      while (q < attrs.size() && blank(attrs[q])) ++q;
      if (q >= attrs.size() || (attrs[q] != '"' && attrs[q] != '\'')) continue;
      const auto e = attrs.find(attrs[q], q + 1);
      id = attrs.substr(q + 1, e == std::string::npos ? std::string::npos : e - q - 1);
      while (!id.empty() && blank(id.back())) id.pop_back();
      while (!id.empty() && blank(id.front())) id.erase(0, 1);
      break;
    }
    ids.push_back(id);
  }
  return ids;
}

bool cycloneDomainApplies(const std::string& id, std::uint32_t domain_id) {
  if (lower(id) == "any") return true;
  if (id.empty() || id.size() > 9 || id.find_first_not_of("0123456789") != std::string::npos) return false;
  return std::stoul(id) == domain_id;
}

bool cycloneConfigRefusal(const std::string& message) {
  return message.rfind("config: ", 0) == 0 || message.rfind("can't open configuration file", 0) == 0;
}

}  // namespace covor::net
