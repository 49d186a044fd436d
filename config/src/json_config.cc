#include "covor/config/json_config.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

namespace covor::config {

Json loadJsonFile(const std::string& file) {
  // A file or a pipe (--config <(...)); a directory or a device is neither.
  std::error_code ec;
  const auto st = std::filesystem::status(file, ec);
  if (!ec && std::filesystem::is_directory(st)) throw ConfigError(file, "a directory, not a config file");
  if (!ec && (std::filesystem::is_character_file(st) || std::filesystem::is_block_file(st)))
    throw ConfigError(file, "a device, not a config file");
  std::ifstream f(file);
  if (!f) throw ConfigError(file, "cannot open config file");
  try {
    return Json::parse(f, nullptr, true, /*ignore_comments=*/true);
  } catch (const Json::exception& e) {  // parse errors, number overflow (1e400), ...
    throw ConfigError(file, std::string("invalid JSON: ") + e.what());
  } catch (const std::exception& e) {  // the stream failed while it was read
    throw ConfigError(file, std::string("cannot read: ") + e.what());
  }
}

Node::Node(const Json& j, std::string path, EffectiveConfig* effective)
    : j_(j), path_(std::move(path)), effective_(effective) {
  if (!j_.is_object()) throw ConfigError(path_.empty() ? "/" : path_, "expected an object");
}

void EffectiveConfig::set(const std::string& path, Json value) {
  assert(path.compare(0, root_.size(), root_) == 0 && path.size() > root_.size() && path[root_.size()] == '/');
  j_[Json::json_pointer(path.substr(root_.size()))] = std::move(value);
}

void Node::note(const std::string& key, Json value) const {
  if (effective_) effective_->set(pathOf(key), std::move(value));
}

void Node::noteAsGiven(const std::string& key) const {
  if (has(key)) note(key, j_.at(key));
}

std::string Node::pathOf(const std::string& key) const { return path_ + "/" + key; }

bool Node::has(const std::string& key) const { return j_.contains(key); }

const Json& Node::at(const std::string& key) const {
  if (!j_.contains(key)) throw ConfigError(pathOf(key), "required key is missing");
  return j_.at(key);
}

Node Node::child(const std::string& key) const {
  static const Json kEmpty = Json::object();  // immutable
  if (!j_.contains(key)) return Node(kEmpty, pathOf(key), effective_);
  return Node(j_.at(key), pathOf(key), effective_);
}

double Node::number(const std::string& key, double lo, double hi) const {
  const Json& v = at(key);
  if (!v.is_number()) throw ConfigError(pathOf(key), "expected a number, got " + v.dump());
  const double x = v.get<double>();
  if (!std::isfinite(x) || x < lo || x > hi) {
    std::ostringstream os;
    os << "value " << x << " out of range [" << lo << ", " << hi << "]";
    throw ConfigError(pathOf(key), os.str());
  }
  note(key, x);
  return x;
}

double Node::number(const std::string& key, double def, double lo, double hi) const {
  if (has(key)) return number(key, lo, hi);
  note(key, def);
  return def;
}

int Node::integer(const std::string& key, int def, int lo, int hi) const {
  if (!has(key)) {
    note(key, def);
    return def;
  }
  const Json& v = at(key);
  if (!v.is_number_integer()) throw ConfigError(pathOf(key), "expected an integer, got " + v.dump());
  const auto x = v.get<long long>();
  if (x < lo || x > hi)
    throw ConfigError(pathOf(key), "value " + std::to_string(x) + " out of range [" +
                                       std::to_string(lo) + ", " + std::to_string(hi) + "]");
  note(key, x);
  return static_cast<int>(x);
}

bool Node::boolean(const std::string& key, bool def) const {
  bool b = def;
  if (has(key)) {
    const Json& v = at(key);
    if (!v.is_boolean()) throw ConfigError(pathOf(key), "expected true or false, got " + v.dump());
    b = v.get<bool>();
  }
  note(key, b);
  return b;
}

std::string Node::string(const std::string& key) const {
  const Json& v = at(key);
  if (!v.is_string()) throw ConfigError(pathOf(key), "expected a string, got " + v.dump());
  note(key, v);
  return v.get<std::string>();
}

std::string Node::string(const std::string& key, const std::string& def) const {
  if (has(key)) return string(key);
  if (!def.empty()) note(key, def);  // an empty default is none: absent stays absent
  return def;
}

std::vector<double> Node::numbers(const std::string& key, std::size_t n) const {
  const Json& v = at(key);
  if (!v.is_array() || v.size() != n)
    throw ConfigError(pathOf(key), "expected an array of " + std::to_string(n) + " numbers");
  std::vector<double> out;
  for (std::size_t i = 0; i < n; ++i) {
    if (!v[i].is_number() || !std::isfinite(v[i].get<double>()))
      throw ConfigError(pathOf(key) + "/" + std::to_string(i), "expected a finite number");
    out.push_back(v[i].get<double>());
  }
  note(key, out);
  return out;
}

void Node::allowOnly(std::initializer_list<const char*> allowed) const {
  allowOnly(std::vector<std::string>(allowed.begin(), allowed.end()));
}

void Node::allowOnly(const std::vector<std::string>& allowed) const {
  for (auto it = j_.begin(); it != j_.end(); ++it)
    if (std::find(allowed.begin(), allowed.end(), it.key()) == allowed.end())
      throw ConfigError(pathOf(it.key()), "unknown key");
}

std::vector<std::string> graphConfigKeys() {
  return {"max_range",   "min_sigma",    "max_sigma",        "estimate_bias",
          "bias_prior_mean", "bias_prior_sigma", "max_pending", "max_id_gap",
          "max_abs_time", "max_abs_position", "max_abs_log_scale", "max_information"};
}

std::vector<std::string> solverConfigKeys() {
  return {"loss", "loss_scale", "gating", "gate_chi2", "window", "check_chi2",
          "max_keyframes_between_solves", "full_solve_every", "max_iterations", "lm_initial_radius",
          "function_tolerance", "batch_max_iterations", "init_min_ranges", "reinit_chi2",
          "reinit_min_ranges", "reinit_cooldown", "reinit_peer_keyframes", "max_bridge",
          "propagate_chi2", "max_extensions", "covariance_keyframes", "finish_fallback_gated",
          "recover_gated", "recover_ranges", "recover_cooldown", "recover_keyframes",
          "recover_iterations", "whole_graph_max_keyframes"};
}

fusion::GraphConfig parseGraphConfig(const Node& n) {
  n.allowOnly(graphConfigKeys());
  fusion::GraphConfig c;
  c.max_range = n.number("max_range", c.max_range, 1e-3, 1e5);
  c.min_sigma = n.number("min_sigma", c.min_sigma, 1e-6, 1e3);
  c.max_sigma = n.number("max_sigma", c.max_sigma, c.min_sigma, 1e5);
  if (c.min_sigma > c.max_sigma)  // max_sigma left at its default
    throw ConfigError(n.pathOf("min_sigma"), "value " + std::to_string(c.min_sigma) + " exceeds max_sigma (" +
                                                 std::to_string(c.max_sigma) + ")");
  c.estimate_bias = n.boolean("estimate_bias", c.estimate_bias);
  c.bias_prior_mean = n.number("bias_prior_mean", c.bias_prior_mean, -10, 10);
  c.bias_prior_sigma = n.number("bias_prior_sigma", c.bias_prior_sigma, 1e-6, 100);
  c.max_pending = static_cast<std::size_t>(
      n.integer("max_pending", static_cast<int>(c.max_pending), 1, 100'000'000));
  c.max_id_gap = static_cast<std::uint32_t>(
      n.integer("max_id_gap", static_cast<int>(c.max_id_gap), 1, 100'000'000));
  // Upper limits keep timeKey (microseconds in int64) and the solve's
  // arithmetic in range.
  c.max_abs_time = n.number("max_abs_time", c.max_abs_time, 1.0, 1e12);
  c.max_abs_position = n.number("max_abs_position", c.max_abs_position, 1.0, 1e10);
  c.max_abs_log_scale = n.number("max_abs_log_scale", c.max_abs_log_scale, 0.1, 50.0);
  c.max_information = n.number("max_information", c.max_information, 1.0, 1e24);
  return c;
}

fusion::SolverConfig parseSolverConfig(const Node& n) {
  n.allowOnly(solverConfigKeys());
  fusion::SolverConfig c;
  const std::string loss = n.string("loss", "cauchy");
  if (loss == "none") {
    c.loss = fusion::RobustLoss::kNone;
  } else if (loss == "huber") {
    c.loss = fusion::RobustLoss::kHuber;
  } else if (loss == "cauchy") {
    c.loss = fusion::RobustLoss::kCauchy;
  } else {
    throw ConfigError(n.pathOf("loss"), "expected \"none\", \"huber\" or \"cauchy\", got \"" + loss + "\"");
  }
  c.loss_scale = n.number("loss_scale", c.loss_scale, 1e-3, 1e3);
  c.gating = n.boolean("gating", c.gating);
  c.gate_chi2 = n.number("gate_chi2", c.gate_chi2, 1e-3, 1e6);
  c.window = n.integer("window", c.window, 1, 100000);
  c.check_chi2 = n.number("check_chi2", c.check_chi2, 0, 1e6);
  c.max_keyframes_between_solves =
      n.integer("max_keyframes_between_solves", c.max_keyframes_between_solves, 1, 1000000);
  c.full_solve_every = n.integer("full_solve_every", c.full_solve_every, 0, 100000000);
  c.max_iterations = n.integer("max_iterations", c.max_iterations, 1, 10000);
  c.lm_initial_radius = n.number("lm_initial_radius", c.lm_initial_radius, 1e-6, 1e16);
  c.function_tolerance = n.number("function_tolerance", c.function_tolerance, 1e-16, 0.5);
  c.init_min_ranges = n.integer("init_min_ranges", c.init_min_ranges, 1, 100000);
  c.reinit_chi2 = n.number("reinit_chi2", c.reinit_chi2, 1, 1e12);
  c.reinit_min_ranges = n.integer("reinit_min_ranges", c.reinit_min_ranges, 1, 100000);
  c.reinit_cooldown = n.integer("reinit_cooldown", c.reinit_cooldown, 0, 100000000);
  c.reinit_peer_keyframes = n.integer("reinit_peer_keyframes", c.reinit_peer_keyframes, 0, 100000000);
  c.max_bridge = n.integer("max_bridge", c.max_bridge, 1, 100000000);
  c.propagate_chi2 = n.number("propagate_chi2", c.propagate_chi2, 0, 1e12);
  c.max_extensions = n.integer("max_extensions", c.max_extensions, 0, 64);
  c.covariance_keyframes = n.integer("covariance_keyframes", c.covariance_keyframes, 1, 100000000);
  c.finish_fallback_gated = n.number("finish_fallback_gated", c.finish_fallback_gated, 0, 1);
  c.recover_gated = n.number("recover_gated", c.recover_gated, 0, 1);
  c.recover_cooldown = n.integer("recover_cooldown", c.recover_cooldown, 1, 100000000);
  c.recover_ranges = n.integer("recover_ranges", c.recover_ranges, 0, 100000000);
  c.recover_keyframes = n.integer("recover_keyframes", c.recover_keyframes, 0, 100000000);
  c.recover_iterations = n.integer("recover_iterations", c.recover_iterations, 1, 100000);
  c.whole_graph_max_keyframes =
      n.integer("whole_graph_max_keyframes", c.whole_graph_max_keyframes, 0, 100000000);
  c.batch_max_iterations = n.integer("batch_max_iterations", c.batch_max_iterations, 1, 100000);
  return c;
}

Json toJson(const fusion::GraphConfig& c) {
  return Json{{"max_range", c.max_range},
              {"min_sigma", c.min_sigma},
              {"max_sigma", c.max_sigma},
              {"estimate_bias", c.estimate_bias},
              {"bias_prior_mean", c.bias_prior_mean},
              {"bias_prior_sigma", c.bias_prior_sigma},
              {"max_pending", c.max_pending},
              {"max_id_gap", c.max_id_gap},
              {"max_abs_time", c.max_abs_time},
              {"max_abs_position", c.max_abs_position},
              {"max_abs_log_scale", c.max_abs_log_scale},
              {"max_information", c.max_information}};
}

Json toJson(const fusion::SolverConfig& c) {
  const char* loss = c.loss == fusion::RobustLoss::kNone    ? "none"
                     : c.loss == fusion::RobustLoss::kHuber ? "huber"
                                                            : "cauchy";
  return Json{{"loss", loss},
              {"loss_scale", c.loss_scale},
              {"gating", c.gating},
              {"gate_chi2", c.gate_chi2},
              {"window", c.window},
              {"check_chi2", c.check_chi2},
              {"max_keyframes_between_solves", c.max_keyframes_between_solves},
              {"full_solve_every", c.full_solve_every},
              {"max_iterations", c.max_iterations},
              {"lm_initial_radius", c.lm_initial_radius},
              {"function_tolerance", c.function_tolerance},
              {"batch_max_iterations", c.batch_max_iterations},
              {"init_min_ranges", c.init_min_ranges},
              {"reinit_chi2", c.reinit_chi2},
              {"reinit_min_ranges", c.reinit_min_ranges},
              {"reinit_cooldown", c.reinit_cooldown},
              {"reinit_peer_keyframes", c.reinit_peer_keyframes},
              {"max_bridge", c.max_bridge},
              {"propagate_chi2", c.propagate_chi2},
              {"max_extensions", c.max_extensions},
              {"covariance_keyframes", c.covariance_keyframes},
              {"finish_fallback_gated", c.finish_fallback_gated},
              {"recover_gated", c.recover_gated},
              {"recover_ranges", c.recover_ranges},
              {"recover_cooldown", c.recover_cooldown},
              {"recover_keyframes", c.recover_keyframes},
              {"recover_iterations", c.recover_iterations},
              {"whole_graph_max_keyframes", c.whole_graph_max_keyframes}};
}

ranging::UwbModelConfig parseUwbModel(const std::string& file, ranging::UwbModelConfig c) {
  const Json j = loadJsonFile(file);
  const Node root(j, file + ":");
  if (!root.has("model")) throw ConfigError(root.pathOf("model"), "no fitted model (write one with covor-uwb-fit)");
  const Node m = root.child("model");
  c.b0 = m.number("b0", -5, 5);
  c.b_dist = m.number("b_dist", -1, 1);
  if (m.has("true_range_m")) c.b_dist_range = m.numbers("true_range_m", 2)[1];
  c.sigma = m.has("eta_sigma") ? m.number("eta_sigma", 0, 10) : m.number("sigma", 0, 10);
  c.nlos_rate = m.number("outlier_fraction", c.nlos_rate, 0, 1);
  c.b_angle = m.number("b_angle", c.b_angle, 0, 5);
  c.reported_sigma = m.number("reported_sigma", c.reported_sigma, 1e-4, 10);
  if (m.has("multipath")) {
    const Node mp = m.child("multipath");
    const double tau = mp.number("tau_s", 0, 1e6);
    if (tau > 0) {
      c.multipath_tau = tau;
      c.multipath_sigma = mp.number("sigma_rw", 0, 10);
    }
  }
  return c;
}

}  // namespace covor::config
