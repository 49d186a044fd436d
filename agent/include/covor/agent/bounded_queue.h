// A bounded multi-producer multi-consumer queue between threads.
#pragma once

#include <chrono>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <optional>

namespace covor::agent {

template <typename T>
class BoundedQueue {
 public:
  explicit BoundedQueue(std::size_t capacity) : capacity_(capacity) {}

  /// Waits up to `timeout` for room; false (and counted) when still full.
  bool push(T v, std::chrono::milliseconds timeout = std::chrono::milliseconds(1000)) {
    std::unique_lock<std::mutex> lk(m_);
    if (!not_full_.wait_for(lk, timeout, [&] { return q_.size() < capacity_ || closed_; }) || closed_) {
      ++dropped_;
      return false;
    }
    q_.push_back(std::move(v));
    not_empty_.notify_one();
    return true;
  }

  /// Never waits: when full, the oldest item gives way (counted by
  /// evicted()). For a camera, where only the newest frame matters.
  void pushLatest(T v) {
    std::lock_guard<std::mutex> lk(m_);
    if (closed_) return;
    while (q_.size() >= capacity_ && !q_.empty()) {
      q_.pop_front();
      ++evicted_;
    }
    q_.push_back(std::move(v));
    not_empty_.notify_one();
  }

  std::optional<T> pop(std::chrono::milliseconds timeout) {
    std::unique_lock<std::mutex> lk(m_);
    if (!not_empty_.wait_for(lk, timeout, [&] { return !q_.empty() || closed_; }) || q_.empty())
      return std::nullopt;
    T v = std::move(q_.front());
    q_.pop_front();
    not_full_.notify_one();
    return v;
  }

  void close() {
    std::lock_guard<std::mutex> lk(m_);
    closed_ = true;
    not_empty_.notify_all();
    not_full_.notify_all();
  }
  std::size_t size() const {
    std::lock_guard<std::mutex> lk(m_);
    return q_.size();
  }
  std::size_t dropped() const {
    std::lock_guard<std::mutex> lk(m_);
    return dropped_;
  }
  std::size_t evicted() const {
    std::lock_guard<std::mutex> lk(m_);
    return evicted_;
  }

 private:
  mutable std::mutex m_;
  std::condition_variable not_empty_, not_full_;
  std::deque<T> q_;
  std::size_t capacity_;
  std::size_t dropped_ = 0, evicted_ = 0;
  bool closed_ = false;
};

}  // namespace covor::agent
