// JSON configuration helpers: every error names the failing key path.
#pragma once

#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>

#include "covor/fusion/solver.h"
#include "covor/fusion/swarm_graph.h"
#include "covor/ranging/uwb_simulator.h"

namespace covor::config {

/// Thrown for any invalid configuration; what() starts with the key path.
class ConfigError : public std::runtime_error {
 public:
  ConfigError(const std::string& path, const std::string& what)
      : std::runtime_error(path + ": " + what), path_(path) {}
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

using Json = nlohmann::json;

/// Reads a JSON file; parse errors become ConfigError with the file name.
Json loadJsonFile(const std::string& file);

/// The settings that a parse took, each at its key path with the value in
/// effect, defaults included: the effective configuration. A parse of it
/// takes the same settings again (`covor-agent --print-config`). A string
/// whose default is empty (none) is kept only when the file gives it.
class EffectiveConfig {
 public:
  /// The root Node's path ("FILE:"), which each key path starts with.
  void setRoot(std::string root) { root_ = std::move(root); }
  /// `path` is a key path below the root ("FILE:/ranging/baud", "FILE:/swarm/agents/0/id").
  void set(const std::string& path, Json value);
  const Json& json() const { return j_; }

 private:
  std::string root_;
  Json j_ = Json::object();
};

/// A view on one JSON object that remembers its path and rejects unknown keys.
/// With an EffectiveConfig, each value read is noted there (its children
/// note into the same).
class Node {
 public:
  Node(const Json& j, std::string path, EffectiveConfig* effective = nullptr);
  bool has(const std::string& key) const;
  Node child(const std::string& key) const;
  double number(const std::string& key, double def, double lo, double hi) const;
  double number(const std::string& key, double lo, double hi) const;  ///< required
  int integer(const std::string& key, int def, int lo, int hi) const;
  bool boolean(const std::string& key, bool def) const;
  std::string string(const std::string& key, const std::string& def) const;
  std::string string(const std::string& key) const;  ///< required
  /// An array of exactly n numbers.
  std::vector<double> numbers(const std::string& key, std::size_t n) const;
  const Json& json() const { return j_; }
  const std::string& path() const { return path_; }
  std::string pathOf(const std::string& key) const;
  /// Throws for keys not in `allowed` (catches typos such as "widnow").
  void allowOnly(std::initializer_list<const char*> allowed) const;
  void allowOnly(const std::vector<std::string>& allowed) const;
  /// Notes a key that its caller parses itself (an array, a choice of forms)
  /// as the file gives it, when it does.
  void noteAsGiven(const std::string& key) const;
  EffectiveConfig* effective() const { return effective_; }

 private:
  const Json& at(const std::string& key) const;
  void note(const std::string& key, Json value) const;
  const Json& j_;
  std::string path_;
  EffectiveConfig* effective_ = nullptr;
};

fusion::GraphConfig parseGraphConfig(const Node& n);
fusion::SolverConfig parseSolverConfig(const Node& n);
/// The keys that parseGraphConfig and parseSolverConfig accept
/// (config/replay.json lists each with its default).
std::vector<std::string> graphConfigKeys();
std::vector<std::string> solverConfigKeys();
/// The settings in effect, every key of graphConfigKeys() / solverConfigKeys()
/// with its value, defaults included: parseGraphConfig / parseSolverConfig
/// read them back to the same config. Equal configs give equal JSON, so its
/// dump() (keys sorted) can be fingerprinted: every replica of a swarm must
/// solve with the same settings to agree.
Json toJson(const fusion::GraphConfig& c);
Json toJson(const fusion::SolverConfig& c);

/// Reads the "model" section written by covor-uwb-fit into the simulator's
/// parameters (b0, b_dist, sigma, multipath, outlier rate); keys it does not
/// set keep their values in `base`. Throws ConfigError naming the key.
ranging::UwbModelConfig parseUwbModel(const std::string& file, ranging::UwbModelConfig base);

}  // namespace covor::config
