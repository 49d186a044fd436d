// Cyclone DDS reports through its own log (e.g. a refused handshake or
// permissions document from the security plugins). DdsLogRoute sends those
// messages to an injected spdlog logger, so that they carry the agent's name
// and go where its other messages go, instead of Cyclone's lines on stderr.
#pragma once

#include <spdlog/logger.h>

#include <atomic>
#include <chrono>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

namespace covor::agent {

/// Holds back repeats of a message. While a radio is down, Cyclone logs every
/// failed send ("ddsi_udp_conn_write to udp/10.0.0.2:7413 failed with retcode
/// -1"), several a second for as long as the outage lasts. Messages of one
/// kind (the same text once its numbers are blanked out) go through once per
/// `window_s`; the ones in between are counted, and the count goes out with
/// the next one that goes through, or from summary(). Pure and not
/// thread-safe (tested).
class RepeatFilter {
 public:
  explicit RepeatFilter(double window_s, std::size_t max_kinds = 256) : window_s_(window_s), max_kinds_(max_kinds) {}
  struct Verdict {
    bool pass = false;
    std::uint64_t held_back = 0;  ///< of this kind since the last one that passed (when pass)
    double over_s = 0;            ///< the time those were held back over
  };
  Verdict process(const std::string& text, double now_s);
  /// Each kind with messages held back since the last that passed: an
  /// example of it and their count. Resets the counts.
  std::map<std::string, std::uint64_t> summary();
  /// The text with each run of digits replaced by '#': the kind of a message.
  static std::string kind(const std::string& text);

 private:
  struct Kind {
    double passed_at = 0;
    std::uint64_t held_back = 0;
    std::string example;
  };
  double window_s_;
  std::size_t max_kinds_;
  std::map<std::string, Kind> kinds_;
};

/// Samples that Cyclone received from a matched writer and could not
/// deserialize (a corrupt payload, or a writer of another layout under the
/// same type name): DDS drops them and says so only in its log, one line per
/// sample. Counted here by DDS topic, from those lines, so that status.json
/// counts them as the agent's other rejections. Thread-safe; at most
/// kMaxTopics topics, the rest counted under "(other topics)".
class DdsDrops {
 public:
  static constexpr std::size_t kMaxTopics = 64;
  /// The DDS topic of a Cyclone message that says a sample could not be
  /// deserialized ("... deserialization rt/vio/odometry/nav_msgs::msg::dds_::
  /// Odometry_ failed ..."), or nullopt for any other message (pure; tested).
  static std::optional<std::string> undeserializedTopic(const std::string& text);
  void add(const std::string& topic);
  std::map<std::string, std::uint64_t> counts() const;

 private:
  mutable std::mutex m_;
  std::map<std::string, std::uint64_t> counts_;
};

/// Cyclone's log sink is process-wide: main() owns one DdsLogRoute for the life
/// of the process (libraries and tests do not create one). The destructor
/// restores Cyclone's default sink; it returns only when no DDS thread uses
/// the route any more, and logs what was held back.
class DdsLogRoute {
 public:
  /// With `drops`, the samples Cyclone could not deserialize are counted
  /// there too.
  explicit DdsLogRoute(std::shared_ptr<spdlog::logger> log, double repeat_window_s = 10.0,
                       std::shared_ptr<DdsDrops> drops = nullptr);
  ~DdsLogRoute();
  DdsLogRoute(const DdsLogRoute&) = delete;
  DdsLogRoute& operator=(const DdsLogRoute&) = delete;

  /// Cyclone's message (its header of time, domain and thread precedes it)
  /// without surrounding blanks and newlines, and the spdlog level of its
  /// category (pure; tested).
  static std::string text(const char* message, std::size_t size);
  static spdlog::level::level_enum level(std::uint32_t priority);

  /// What the sink does with one message (Cyclone calls it from its threads).
  void route(std::uint32_t priority, const char* message, std::size_t size);

  /// Whether Cyclone has said that it refuses a configuration
  /// (net::cycloneConfigRefusal): a DDS domain that failed to open then
  /// fails at every start.
  bool configRefused() const { return config_refused_.load(); }

 private:
  std::shared_ptr<spdlog::logger> log_;
  std::shared_ptr<DdsDrops> drops_;
  std::mutex m_;
  RepeatFilter filter_;
  std::chrono::steady_clock::time_point t0_ = std::chrono::steady_clock::now();
  std::atomic<bool> config_refused_{false};
};

}  // namespace covor::agent
