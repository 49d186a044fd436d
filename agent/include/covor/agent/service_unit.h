// covor-agent.service as systemd loads it, for `covor-agent --check`: the unit
// file found first on the manager's load path, then its drop-ins
// (systemd.unit(5), "UNIT FILE LOAD PATH" and the "foo.service.d/" drop-ins).
// An administrator changes the unit with `systemctl edit covor-agent`, which
// writes /etc/systemd/system/covor-agent.service.d/override.conf
// (ReadWritePaths=, LoadCredential=, another ExecStart= …): the check must see
// what systemd will run, not the unit as shipped. It reads the files; it does
// not ask a running manager (there may be none, as in a container or chroot).
#pragma once

#include <optional>
#include <string>
#include <vector>

namespace covor::agent {

/// One assignment of the unit's [Service] section, and where it was made.
struct UnitSetting {
  std::string key;
  std::string value;  ///< as written, continuation lines joined, trimmed
  std::string file;
  int line = 0;
};

/// A service unit as systemd loads it.
struct ServiceUnit {
  std::string name;                   ///< e.g. covor-agent.service
  std::vector<std::string> files;     ///< the unit file, then its drop-ins in the order applied
  std::vector<UnitSetting> settings;  ///< the [Service] assignments, in that order
  std::vector<std::string> unreadable;  ///< "<file>: <why>": files of it that could not be read

  /// The assignments of a list setting that count: those after its last
  /// empty assignment (which resets it), empty ones left out.
  std::vector<UnitSetting> list(const std::string& key) const;
  /// The last assignment of a single-valued setting; nullopt when unset or
  /// reset by an empty assignment.
  std::optional<UnitSetting> last(const std::string& key) const;
};

/// Where a load found the unit.
struct UnitLookup {
  enum class Outcome { kFound, kMasked, kNotFound };
  Outcome outcome = Outcome::kNotFound;
  ServiceUnit unit;  ///< kFound: the unit and its drop-ins
  std::string masked_by;  ///< kMasked: the file that masks it (a link to /dev/null, or empty)
};

/// The system manager's unit load path (systemd.unit(5), table 1), or
/// $SYSTEMD_UNIT_PATH's as the manager takes it (a trailing ":" appends the
/// usual path).
std::vector<std::string> systemUnitPath();

/// Loads the service `name` from `path`: the first directory that holds
/// `name` gives the unit file; drop-ins (*.conf) come from `name`.d/, the
/// dash-prefix directories (covor-.service.d/) and service.d/ in every
/// directory of `path`; of the files of one name, the one in the most specific
/// drop-in directory, then in the earliest directory of `path`, counts. They
/// are applied in the order of their names. A unit file or drop-in linked to /dev/null or empty masks.
UnitLookup loadServiceUnit(const std::string& name, const std::vector<std::string>& path);

/// Adds one unit file or drop-in to `unit`: its name to unit.files and its
/// [Service] assignments, or, when it cannot be read, a line to
/// unit.unreadable.
void addUnitFile(const std::string& file, ServiceUnit& unit);

/// Adds the [Service] assignments of one unit file's text to `unit`
/// (comments, sections, "\" continuation lines and "Key = value" spacing as
/// systemd reads them).
void parseUnitText(const std::string& text, const std::string& file, ServiceUnit& unit);

/// Splits a value into words as systemd does: whitespace separates, double
/// or single quotes group, a backslash escapes the next character.
std::vector<std::string> unitWords(const std::string& value);

/// systemd's boolean: 1/yes/y/true/t/on and 0/no/n/false/f/off, any case.
std::optional<bool> unitBool(const std::string& value);

/// Replaces the specifiers that a path of this unit may hold and that do not
/// depend on the running system (%n %N %p %i %S %C %L %t %T %V %E %%).
/// nullopt when it holds another (%h, %H, …), which only the manager knows.
std::optional<std::string> resolveSpecifiers(const std::string& value, const std::string& unit_name);

}  // namespace covor::agent
