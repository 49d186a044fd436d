// One robot's daemon: odometry, ranging, network and fusion threads joined by
// bounded queues. No global state: several nodes can run in one process.
#pragma once

#include <spdlog/logger.h>

#include <atomic>
#include <chrono>
#include <memory>
#include <string>
#include <thread>

#include "covor/agent/agent_config.h"
#include "covor/agent/bounded_queue.h"
#include "covor/agent/dds_log.h"
#include "covor/agent/pipeline.h"

namespace covor::agent {

class AgentNode {
 public:
  AgentNode(AgentConfig config, std::shared_ptr<spdlog::logger> log);
  ~AgentNode();
  AgentNode(const AgentNode&) = delete;
  AgentNode& operator=(const AgentNode&) = delete;

  /// Starts the threads; returns when the node is set up (DDS up, sources open).
  /// Throws (net::DdsError, std::runtime_error) when DDS refuses the
  /// configuration, the security credentials or the swarm's topics and
  /// endpoints, or a source cannot open.
  void start();
  /// Asks every thread to stop (signal handler path); outputs are flushed.
  void requestStop();
  /// Blocks until the node finished (its data and its peers', or a stop).
  void wait();
  bool finished() const { return finished_.load(); }
  /// After wait(): whether the final outputs (status.json, the trajectories)
  /// were written. False when their disk refused them; the journal still
  /// holds the measurements.
  bool finalOutputsWritten() const;
  /// After wait(): the thread that ended by an exception, and what it threw
  /// (empty: none did). The node then stopped in order (thread_guard.h).
  std::string threadFailure() const;
  /// Before start(): where the samples that DDS could not deserialize are
  /// counted (DdsLogRoute, which main() owns); status.json then gives them
  /// by topic, as `dds_undeserialized`.
  void countDdsDrops(std::shared_ptr<const DdsDrops> drops);
  /// A one-line status for systemd.
  std::string statusLine() const;
  /// Time since the fusion thread last showed progress (a loop turn, an LM
  /// iteration, a replayed measurement); zero before it starts. The daemon
  /// feeds the systemd watchdog only while this stays short.
  std::chrono::steady_clock::duration sinceFusionProgress() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::atomic<bool> finished_{false};
};

}  // namespace covor::agent
