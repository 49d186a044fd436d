// The daemon's output files (status.json, agent_<k>.tum): each is replaced
// whole, through a temporary file and a rename, so that a reader never sees a
// half-written file. A write that fails (a full disk) leaves the previous
// file in place and no temporary behind, and says why; it never throws, so
// a full disk cannot stop the fusion thread. docs/journal.md, "A full disk".
#pragma once

#include <functional>
#include <optional>
#include <string>

namespace covor::agent {

/// Writes `path` anew: `write(tmp)` writes the content to the temporary file
/// `tmp` and throws (any std::exception) when it cannot. Returns the reason
/// when the file was not replaced; nullopt when it was.
std::optional<std::string> replaceFile(const std::string& path, const std::function<void(const std::string& tmp)>& write);

/// replaceFile() with a string as the content.
std::optional<std::string> replaceFileWith(const std::string& path, const std::string& content);

/// Why `dir` (created if need be) cannot take the daemon's files, when no
/// restart would mend it: a read-only file system, no permission, a file in
/// the way. nullopt when a file can be created there, and also when the
/// failure may pass (a full disk: the daemon rides that out).
std::optional<std::string> unwritableDir(const std::string& dir);

/// An exclusive lock on the file `path` (created if need be), held while the
/// object lives. The kernel releases it when the process ends, by kill -9
/// too, so it never goes stale. Two agents on one output directory or one
/// journal would interleave their records and overwrite each other's files
/// (a service and a copy started by hand, say): the second one is refused.
class InstanceLock {
 public:
  /// Throws std::runtime_error, naming the process that holds it, when it is
  /// held; and when the file cannot be opened.
  explicit InstanceLock(const std::string& path);
  ~InstanceLock();
  InstanceLock(const InstanceLock&) = delete;
  InstanceLock& operator=(const InstanceLock&) = delete;

 private:
  int fd_ = -1;
};

/// As unwritableDir(), without creating anything (covor-agent --check): the
/// nearest existing ancestor of `dir` must be a directory this user may write
/// in, on a file system mounted read-write.
std::optional<std::string> unwritableDirProbe(const std::string& dir);

/// The pid written in the lock file `path` when another process holds the
/// lock; nullopt when nobody does (or there is no such file). Takes no lock
/// and creates nothing.
std::optional<std::string> lockHolder(const std::string& path);

/// Whether the outputs were written, over a run: the first failure and the
/// first success after failures are what gets logged.
class OutputHealth {
 public:
  enum class Change { kNone, kFailing, kRecovered };
  /// The result of one round of writes: the first failure's reason, or nullopt.
  Change process(const std::optional<std::string>& failure);
  const std::string& error() const { return error_; }  ///< why the last round failed (empty: written)
  unsigned long long failures() const { return failures_; }  ///< rounds that failed

 private:
  std::string error_;
  unsigned long long failures_ = 0;
};

}  // namespace covor::agent
