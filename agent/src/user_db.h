// Reentrant lookups in the user database (getpwuid_r, getgrnam_r, …), for the
// service check: private to covor_agent.
#pragma once

#include <array>
#include <optional>
#include <utility>

namespace covor::agent::userdb {

/// `take` of the entry that `get(key, …)` finds, or nothing.
template <typename Entry, typename Key, typename Get, typename Take>
auto lookup(Get get, Key key, Take take) -> std::optional<decltype(take(std::declval<const Entry&>()))> {
  Entry e{};
  Entry* res = nullptr;
  std::array<char, 4096> buf{};
  if (get(key, &e, buf.data(), buf.size(), &res) == 0 && res) return take(*res);
  return std::nullopt;
}

}  // namespace covor::agent::userdb
