#include "covor/agent/dds_log.h"

#include <dds/dds.h>
#include <dds/ddsrt/log.h>

#include <cctype>

#include "covor/net/cyclone_config.h"

namespace covor::agent {
namespace {

void sink(void* user, const dds_log_data_t* d) {
  // d->message starts after Cyclone's header (which precedes it in the same buffer).
  static_cast<DdsLogRoute*>(user)->route(d->priority, d->message, d->size);
}

}  // namespace

std::string RepeatFilter::kind(const std::string& text) {
  std::string k;
  k.reserve(text.size());
  for (const char c : text) {
    const bool digit = std::isdigit(static_cast<unsigned char>(c)) != 0;
    if (!digit)
      k += c;
    else if (k.empty() || k.back() != '#')
      k += '#';
  }
  return k;
}

RepeatFilter::Verdict RepeatFilter::process(const std::string& text, double now_s) {
  const std::string k = kind(text);
  auto it = kinds_.find(k);
  if (it == kinds_.end()) {
    // Bounded: a flood of distinct kinds starts the bookkeeping afresh.
    if (kinds_.size() >= max_kinds_) kinds_.clear();
    kinds_[k] = Kind{now_s, 0, text};
    return {true, 0, 0};
  }
  Kind& e = it->second;
  if (now_s - e.passed_at < window_s_) {
    ++e.held_back;
    e.example = text;
    return {false, 0, 0};
  }
  const Verdict v{true, e.held_back, now_s - e.passed_at};
  e = Kind{now_s, 0, text};
  return v;
}

std::map<std::string, std::uint64_t> RepeatFilter::summary() {
  std::map<std::string, std::uint64_t> s;
  for (auto& [k, e] : kinds_)
    if (e.held_back) {
      s[e.example] = e.held_back;
      e.held_back = 0;
    }
  return s;
}

std::optional<std::string> DdsDrops::undeserializedTopic(const std::string& text) {
  static constexpr const char* kLead = "deserialization ";
  const auto at = text.find(kLead);
  if (at == std::string::npos) return std::nullopt;
  const auto from = at + std::char_traits<char>::length(kLead);
  const auto end = text.find(" failed", from);
  if (end == std::string::npos || end == from) return std::nullopt;
  // "<topic>/<type>": type names hold "::", never '/'.
  const std::string both = text.substr(from, end - from);
  const auto slash = both.find_last_of('/');
  return slash == std::string::npos || slash == 0 ? both : both.substr(0, slash);
}

void DdsDrops::add(const std::string& topic) {
  std::lock_guard<std::mutex> lk(m_);
  if (counts_.count(topic) || counts_.size() < kMaxTopics)
    ++counts_[topic];
  else
    ++counts_["(other topics)"];
}

std::map<std::string, std::uint64_t> DdsDrops::counts() const {
  std::lock_guard<std::mutex> lk(m_);
  return counts_;
}

std::string DdsLogRoute::text(const char* message, std::size_t size) {
  if (!message) return {};
  std::string s(message, size);
  while (!s.empty() && (s.back() == '\n' || s.back() == '\r' || s.back() == ' ')) s.pop_back();
  s.erase(0, std::min(s.find_first_not_of(' '), s.size()));
  return s;
}

spdlog::level::level_enum DdsLogRoute::level(std::uint32_t priority) {
  if (priority & (DDS_LC_FATAL | DDS_LC_ERROR)) return spdlog::level::err;
  if (priority & DDS_LC_WARNING) return spdlog::level::warn;
  if (priority & DDS_LC_INFO) return spdlog::level::info;
  return spdlog::level::debug;
}

void DdsLogRoute::route(std::uint32_t priority, const char* message, std::size_t size) {
  const std::string t = text(message, size);
  if (drops_)
    if (const auto topic = DdsDrops::undeserializedTopic(t)) drops_->add(*topic);
  if (net::cycloneConfigRefusal(t)) config_refused_ = true;
  const auto lvl = level(priority);
  std::lock_guard<std::mutex> lk(m_);
  const double now = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count();
  const auto v = filter_.process(t, now);
  if (!v.pass) return;
  if (v.held_back)
    log_->log(lvl, "{} (and {} more like it in the last {:.0f} s)", t, v.held_back, v.over_s);
  else
    log_->log(lvl, "{}", t);
}

DdsLogRoute::DdsLogRoute(std::shared_ptr<spdlog::logger> log, double repeat_window_s,
                         std::shared_ptr<DdsDrops> drops)
    : log_(std::move(log)), drops_(std::move(drops)), filter_(repeat_window_s) {
  dds_set_log_sink(&sink, this);
}

DdsLogRoute::~DdsLogRoute() {
  dds_set_log_sink(nullptr, nullptr);
  std::lock_guard<std::mutex> lk(m_);
  for (const auto& [example, n] : filter_.summary())
    log_->warn("{} more like this were held back: {}", n, example);
}

}  // namespace covor::agent
