#include "covor/agent/credential_dates.h"

#include <algorithm>
#include <cctype>
#include <ctime>

#include "text_file.h"

namespace covor::agent {

namespace {

// The bytes of the base64 body of each PEM block labelled `label`.
std::vector<std::string> pemBlocks(const std::string& pem, const std::string& label) {
  std::vector<std::string> out;
  const std::string begin = "-----BEGIN " + label + "-----", end = "-----END " + label + "-----";
  for (auto at = pem.find(begin); at != std::string::npos; at = pem.find(begin, at + 1)) {
    const auto b = at + begin.size();
    const auto e = pem.find(end, b);
    if (e == std::string::npos) break;
    std::string bytes;
    std::uint32_t acc = 0;
    int bits = 0;
    for (std::size_t i = b; i < e; ++i) {
      const char c = pem[i];
      int v = -1;
      if (c >= 'A' && c <= 'Z') v = c - 'A';
      else if (c >= 'a' && c <= 'z') v = c - 'a' + 26;
      else if (c >= '0' && c <= '9') v = c - '0' + 52;
      else if (c == '+') v = 62;
      else if (c == '/') v = 63;
      if (v < 0) continue;  // line breaks, padding
      acc = (acc << 6) | static_cast<std::uint32_t>(v);
      bits += 6;
      if (bits >= 8) {
        bits -= 8;
        bytes.push_back(static_cast<char>((acc >> bits) & 0xFFu));
      }
    }
    out.push_back(std::move(bytes));
  }
  return out;
}

// A DER reader over [pos, end) of `d`.
struct Der {
  const std::string& d;
  std::size_t pos, end;
  struct Tlv {
    unsigned tag;
    std::size_t body, len;
  };
  std::optional<Tlv> next() {
    if (pos + 2 > end) return std::nullopt;
    const unsigned tag = static_cast<unsigned char>(d[pos]);
    std::size_t p = pos + 1;
    std::size_t len = static_cast<unsigned char>(d[p++]);
    if (len & 0x80u) {
      const std::size_t n = len & 0x7Fu;
      if (n == 0 || n > 4 || p + n > end) return std::nullopt;
      len = 0;
      for (std::size_t i = 0; i < n; ++i) len = (len << 8) | static_cast<unsigned char>(d[p++]);
    }
    if (len > end - p) return std::nullopt;
    pos = p + len;
    return Tlv{tag, p, len};
  }
  Der inside(const Tlv& t) const { return Der{d, t.body, t.body + t.len}; }
};

// A calendar time, UTC; nullopt outside 1900-9999 or a field out of range.
std::optional<std::int64_t> utcTime(int year, int month, int day, int hour, int minute, int second) {
  if (year < 1900 || year > 9999 || month < 1 || month > 12 || day < 1 || day > 31 || hour > 23 || minute > 59 ||
      second > 60)
    return std::nullopt;
  std::tm tm{};
  tm.tm_year = year - 1900;
  tm.tm_mon = month - 1;
  tm.tm_mday = day;
  tm.tm_hour = hour;
  tm.tm_min = minute;
  tm.tm_sec = second;
  return static_cast<std::int64_t>(timegm(&tm));
}

// A UTCTime (0x17) or GeneralizedTime (0x18) of the form ...Z.
std::optional<std::int64_t> derTime(const std::string& d, const Der::Tlv& t) {
  if (t.tag != 0x17 && t.tag != 0x18) return std::nullopt;
  const std::string s = d.substr(t.body, t.len);
  const std::size_t year_digits = t.tag == 0x17 ? 2 : 4;
  if (s.size() < year_digits + 10 || s.back() != 'Z') return std::nullopt;
  for (std::size_t i = 0; i < year_digits + 10; ++i)
    if (!std::isdigit(static_cast<unsigned char>(s[i]))) return std::nullopt;
  auto num = [&](std::size_t at, std::size_t n) { return std::stoi(s.substr(at, n)); };
  int year = num(0, year_digits);
  if (t.tag == 0x17) year += year < 50 ? 2000 : 1900;
  return utcTime(year, num(year_digits, 2), num(year_digits + 2, 2), num(year_digits + 4, 2), num(year_digits + 6, 2),
                 num(year_digits + 8, 2));
}

bool isTime(unsigned tag) { return tag == 0x17 || tag == 0x18; }

}  // namespace

std::vector<Validity> pemCertificateValidity(const std::string& pem) {
  std::vector<Validity> out;
  for (const auto& der : pemBlocks(pem, "CERTIFICATE")) {
    Der top{der, 0, der.size()};
    const auto cert = top.next();
    if (!cert || cert->tag != 0x30) continue;
    Der c = top.inside(*cert);
    const auto tbs = c.next();
    if (!tbs || tbs->tag != 0x30) continue;
    Der t = c.inside(*tbs);
    auto f = t.next();
    if (f && f->tag == 0xA0) f = t.next();  // [0] version
    // serial, signature algorithm, issuer, validity
    if (!f || f->tag != 0x02) continue;
    const auto alg = t.next(), issuer = t.next(), validity = t.next();
    if (!alg || !issuer || !validity || validity->tag != 0x30) continue;
    Der v = t.inside(*validity);
    const auto nb = v.next(), na = v.next();
    if (!nb || !na) continue;
    out.push_back({derTime(der, *nb), derTime(der, *na)});
  }
  return out;
}

std::optional<std::int64_t> pemCrlNextUpdate(const std::string& pem) {
  for (const auto& der : pemBlocks(pem, "X509 CRL")) {
    Der top{der, 0, der.size()};
    const auto crl = top.next();
    if (!crl || crl->tag != 0x30) return std::nullopt;
    Der c = top.inside(*crl);
    const auto tbs = c.next();
    if (!tbs || tbs->tag != 0x30) return std::nullopt;
    Der t = c.inside(*tbs);
    auto f = t.next();
    if (f && f->tag == 0x02) f = t.next();  // version
    // f: the signature algorithm; then the issuer, thisUpdate, nextUpdate
    const auto issuer = t.next(), this_update = t.next(), next_update = t.next();
    if (!f || !issuer || !this_update || !isTime(this_update->tag)) return std::nullopt;
    if (!next_update || !isTime(next_update->tag)) return std::nullopt;
    return derTime(der, *next_update);
  }
  return std::nullopt;
}

Validity permissionsValidity(const std::string& text) {
  Validity v;
  auto xmlTime = [](const std::string& s) -> std::optional<std::int64_t> {
    // 2040-01-01T00:00:00, UTC unless an offset follows (DDS Security 1.1, 9.4.1.3.2.3.1)
    if (s.size() < 19 || s[4] != '-' || s[7] != '-' || s[10] != 'T' || s[13] != ':' || s[16] != ':')
      return std::nullopt;
    for (const std::size_t i : {0u, 1u, 2u, 3u, 5u, 6u, 8u, 9u, 11u, 12u, 14u, 15u, 17u, 18u})
      if (!std::isdigit(static_cast<unsigned char>(s[i]))) return std::nullopt;
    auto t = utcTime(std::stoi(s.substr(0, 4)), std::stoi(s.substr(5, 2)), std::stoi(s.substr(8, 2)),
                     std::stoi(s.substr(11, 2)), std::stoi(s.substr(14, 2)), std::stoi(s.substr(17, 2)));
    // A zone offset (+hh:mm or -hh:mm) after the time: local time less it is UTC.
    if (t && s.size() >= 25 && (s[19] == '+' || s[19] == '-') && s[22] == ':' &&
        std::isdigit(static_cast<unsigned char>(s[20])) && std::isdigit(static_cast<unsigned char>(s[21])) &&
        std::isdigit(static_cast<unsigned char>(s[23])) && std::isdigit(static_cast<unsigned char>(s[24]))) {
      const std::int64_t off = std::int64_t{std::stoi(s.substr(20, 2))} * 3600 + std::int64_t{std::stoi(s.substr(23, 2))} * 60;
      if (off > 14 * 3600) return std::nullopt;  // no zone is further off
      *t += s[19] == '+' ? -off : off;
    }
    return t;
  };
  auto each = [&](const std::string& name, auto take) {
    const std::string open = "<" + name + ">", close = "</" + name + ">";
    for (auto at = text.find(open); at != std::string::npos; at = text.find(open, at + 1)) {
      const auto b = at + open.size();
      const auto e = text.find(close, b);
      if (e == std::string::npos) return;
      std::string s = text.substr(b, e - b);
      while (!s.empty() && std::isspace(static_cast<unsigned char>(s.front()))) s.erase(0, 1);
      if (const auto t = xmlTime(s)) take(*t);
    }
  };
  each("not_after", [&](std::int64_t t) { v.not_after = v.not_after ? std::min(*v.not_after, t) : t; });
  each("not_before", [&](std::int64_t t) { v.not_before = v.not_before ? std::max(*v.not_before, t) : t; });
  return v;
}

std::vector<std::pair<std::string, Validity>> credentialValidities(const net::SecurityFiles& f) {
  auto text = [](const std::string& path) {
    std::string why;
    return slurp(path, why).value_or("");
  };
  auto firstCert = [&](const std::string& path) {
    const auto v = pemCertificateValidity(text(path));
    return v.empty() ? Validity{} : v.front();
  };
  std::vector<std::pair<std::string, Validity>> out = {{"the identity certificate", firstCert(f.identity_certificate)},
                                                       {"the identity CA", firstCert(f.identity_ca)},
                                                       {"the permissions CA", firstCert(f.permissions_ca)},
                                                       {"the permissions", permissionsValidity(text(f.permissions))}};
  if (!f.crl.empty()) out.push_back({"the CRL's next update", {std::nullopt, pemCrlNextUpdate(text(f.crl))}});
  return out;
}

const std::pair<std::string, Validity>* firstToEnd(const std::vector<std::pair<std::string, Validity>>& v) {
  const std::pair<std::string, Validity>* first = nullptr;
  for (const auto& p : v)
    if (p.second.not_after && (!first || *p.second.not_after < *first->second.not_after)) first = &p;
  return first;
}

std::string utcDate(std::int64_t t) {
  const std::time_t tt = static_cast<std::time_t>(t);
  std::tm tm{};
  gmtime_r(&tt, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%d", &tm);
  return buf;
}

}  // namespace covor::agent
