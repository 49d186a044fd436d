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

namespace {
std::string withoutComments(std::string xml) {
  for (auto at = xml.find("<!--"); at != std::string::npos; at = xml.find("<!--", at)) {
    const auto end = xml.find("-->", at + 4);
    xml.erase(at, end == std::string::npos ? std::string::npos : end + 3 - at);
  }
  return xml;
}

// One <Domain> element: its attributes and its contents (lower-case copies
// `l` of the text keep the offsets of `text`).
struct DomainElement {
  std::string attrs;  // lower case
  std::size_t body = 0, body_end = 0;
};
std::vector<DomainElement> domainElements(const std::string& l) {
  std::vector<DomainElement> out;
  for (auto at = l.find("<domain"); at != std::string::npos; at = l.find("<domain", at + 7)) {
    const std::size_t name_end = at + 7;
    if (name_end < l.size() && !blank(l[name_end]) && l[name_end] != '>' && l[name_end] != '/') continue;  // <DomainX
    const auto close = l.find('>', name_end);
    DomainElement e;
    e.attrs = l.substr(name_end, close == std::string::npos ? std::string::npos : close - name_end);
    if (close == std::string::npos || (close > 0 && l[close - 1] == '/')) {
      e.body = e.body_end = close == std::string::npos ? l.size() : close + 1;
    } else {
      e.body = close + 1;
      const auto end = l.find("</domain>", e.body);
      e.body_end = end == std::string::npos ? l.size() : end;
    }
    out.push_back(e);
  }
  return out;
}

// The text of each <name>…</name> in [from, to) of `text` (found in its
// lower-case copy `l`), trimmed.
std::vector<std::string> elementTexts(const std::string& text, const std::string& l, const std::string& name,
                                      std::size_t from, std::size_t to) {
  std::vector<std::string> out;
  const std::string open = "<" + name + ">", close = "</" + name + ">";
  for (auto at = l.find(open, from); at != std::string::npos && at < to; at = l.find(open, at + 1)) {
    const std::size_t b = at + open.size();
    const auto e = l.find(close, b);
    std::string v = text.substr(b, (e == std::string::npos || e > to ? to : e) - b);
    while (!v.empty() && blank(v.back())) v.pop_back();
    while (!v.empty() && blank(v.front())) v.erase(0, 1);
    out.push_back(v);
  }
  return out;
}
}  // namespace

std::optional<std::string> cycloneTraceFile(const std::vector<std::string>& texts, std::uint32_t domain_id) {
  std::string verbosity = "none", category, file = "cyclonedds.log";
  for (const auto& raw : texts) {
    const std::string text = withoutComments(raw), l = lower(text);
    for (const auto& d : domainElements(l)) {
      const auto ids = cycloneDomainIds("<domain" + d.attrs + ">");
      if (ids.empty() || !cycloneDomainApplies(ids.front(), domain_id)) continue;
      for (const auto& v : elementTexts(text, l, "verbosity", d.body, d.body_end)) verbosity = lower(v);
      for (const auto& v : elementTexts(text, l, "category", d.body, d.body_end)) category = v;
      for (const auto& v : elementTexts(text, l, "outputfile", d.body, d.body_end)) file = v;
    }
  }
  if (verbosity == "none" && category.empty()) return std::nullopt;
  return file;
}

std::vector<std::string> cycloneDomainIds(const std::string& xml) {
  const std::string l = lower(withoutComments(xml));
  std::vector<std::string> ids;
  for (const auto& d : domainElements(l)) {
    const std::string& attrs = d.attrs;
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

std::vector<std::string> cycloneDomainIds(const std::vector<std::string>& xml_texts) {
  std::vector<std::string> ids;
  for (const auto& text : xml_texts)
    for (auto& id : cycloneDomainIds(text)) ids.push_back(std::move(id));
  return ids;
}

bool cycloneConfigApplies(const std::vector<std::string>& ids, std::uint32_t domain_id) {
  if (ids.empty()) return true;
  for (const auto& id : ids)
    if (cycloneDomainApplies(id, domain_id)) return true;
  return false;
}

bool cycloneDomainApplies(const std::string& id, std::uint32_t domain_id) {
  if (lower(id) == "any") return true;
  if (id.empty() || id.size() > 9 || id.find_first_not_of("0123456789") != std::string::npos) return false;
  return std::stoul(id) == domain_id;
}

std::string cycloneWithoutTrace(const std::string& list) {
  static constexpr const char kNoTrace[] =
      "<CycloneDDS><Domain id=\"any\"><Tracing><OutputFile>/dev/null</OutputFile></Tracing></Domain></CycloneDDS>";
  return list.empty() ? std::string(kNoTrace) : list + "," + kNoTrace;
}

bool cycloneConfigRefusal(const std::string& message) {
  static constexpr const char kTrace[] = ": cannot open for writing";
  const bool trace = message.size() >= sizeof kTrace - 1 &&
                     message.compare(message.size() - (sizeof kTrace - 1), sizeof kTrace - 1, kTrace) == 0;
  return trace || message.rfind("config: ", 0) == 0 || message.rfind("can't open configuration file", 0) == 0;
}

}  // namespace covor::net
