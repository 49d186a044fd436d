// covor-agent.service as systemd loads it, for `covor-agent --check`: the unit
// file found first on the manager's load path, then its drop-ins
// (systemd.unit(5), "UNIT FILE LOAD PATH" and the "foo.service.d/" drop-ins).
// An administrator changes the unit with `systemctl edit covor-agent`, which
// writes /etc/systemd/system/covor-agent.service.d/override.conf
// (ReadWritePaths=, LoadCredential=, another ExecStart= …): the check must see
// what systemd will run, not the unit as shipped. It reads the files; it does
// not ask a running manager (there may be none, as in a container or chroot).
#pragma once

#include <map>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace covor::agent {

/// One assignment of the unit's [Service] section, and where it was made.
struct UnitSetting {
  std::string key;
  std::string value;  ///< as written, continuation lines joined, trimmed
  std::string file;
  int line = 0;
};

/// What the specifiers that depend on the host resolve to for the system
/// manager (systemd.unit(5), "SPECIFIERS"). An empty field is unknown, and its
/// specifier stays unresolved; with `known`, an os-release field that is not
/// set resolves to "", as systemd has it.
struct SpecifierHost {
  bool known = false;           ///< read from a host (hostSpecifiers())
  std::string hostname;         ///< %H; %l is it up to the first dot
  std::string pretty_hostname;  ///< %q (/etc/machine-info); empty: the short host name
  std::string machine_id;       ///< %m
  std::string boot_id;          ///< %b, 32 hex digits
  std::string kernel_release;   ///< %v
  std::string architecture;     ///< %a, systemd's name (x86-64, arm64 …)
  std::string root_shell;       ///< %s: root's login shell in the user database (/bin/sh without one)
  /// /etc/os-release: ID (%o), VERSION_ID (%w), VARIANT_ID (%W), BUILD_ID
  /// (%B), IMAGE_ID (%M), IMAGE_VERSION (%A).
  std::map<std::string, std::string> os_release;
};

/// This host's values (gethostname, uname, /etc/machine-id, the boot id,
/// /etc/os-release or /usr/lib/os-release, /etc/machine-info, root's passwd
/// entry).
SpecifierHost hostSpecifiers();

/// A service unit as systemd loads it.
struct ServiceUnit {
  std::string name;                   ///< e.g. covor-agent.service
  std::vector<std::string> files;     ///< the unit file, then its drop-ins in the order applied
  std::vector<UnitSetting> settings;  ///< the [Service] assignments, in that order
  std::vector<std::string> unreadable;  ///< "<file>: <why>": files of it that could not be read
  SpecifierHost host;  ///< what its host-dependent specifiers resolve to (loadServiceUnit: this host's)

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

/// Loads the service `name` from `path`, with this host's specifiers: the first directory that holds
/// `name` gives the unit file; drop-ins (*.conf) come from `name`.d/, the
/// dash-prefix directories (covor-.service.d/) and service.d/ in every
/// directory of `path`. Of the files of one name, the one in the earliest
/// directory of `path` counts, and in it the one in the most specific of the
/// unit's own and dash-prefix directories; one in service.d/ only when no
/// such directory holds the name (systemd 252's DropInPaths). They are
/// applied in the order of their names. A unit file or drop-in linked to /dev/null or empty masks.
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

/// The same words, each split into its fields at ":" that is neither quoted
/// nor escaped ("\:"), as BindPaths=SOURCE:DEST:OPTIONS and the like are.
std::vector<std::vector<std::string>> unitWordFields(const std::string& value);

/// systemd's boolean: 1/yes/y/true/t/on and 0/no/n/false/f/off, any case.
std::optional<bool> unitBool(const std::string& value);

/// Replaces the specifiers of `value` as the system manager does when it
/// loads `unit`: the unit's names (%n %N %p %P %i %I %j %J %f), the manager's
/// directories and user (%S %C %L %t %T %V %E %d %h %u %U %g %G), the unit
/// file (%y %Y), and the host's (%H %l %q %m %b %v %a %s %o %w %W %B %M %A,
/// from unit.host). nullopt when it holds one that stays unknown here (a host
/// value not filled in) or one that is none ("%Z", a "%" at the end).
std::optional<std::string> resolveSpecifiers(const std::string& value, const ServiceUnit& unit);

/// The *Directory= settings of a system service (systemd.exec(5)): where
/// systemd makes each directory, the variable that names them, and whether it
/// is made the service user's own (all but ConfigurationDirectory=).
struct UnitDirectorySetting {
  const char* key;
  const char* base;
  const char* variable;
  bool own;
};
inline constexpr UnitDirectorySetting kUnitDirectorySettings[] = {
    {"StateDirectory", "/var/lib/", "STATE_DIRECTORY", true},
    {"CacheDirectory", "/var/cache/", "CACHE_DIRECTORY", true},
    {"LogsDirectory", "/var/log/", "LOGS_DIRECTORY", true},
    {"RuntimeDirectory", "/run/", "RUNTIME_DIRECTORY", true},
    {"ConfigurationDirectory", "/etc/", "CONFIGURATION_DIRECTORY", false}};

/// The environment that the unit gives its commands, as far as the unit
/// sets it: what the manager sets for its settings ($STATE_DIRECTORY,
/// $CACHE_DIRECTORY, $LOGS_DIRECTORY, $RUNTIME_DIRECTORY,
/// $CONFIGURATION_DIRECTORY, $CREDENTIALS_DIRECTORY, $USER and $LOGNAME for a
/// User=), then Environment=, then the files of EnvironmentFile= (read from
/// this host, later ones winning), as systemd.exec(5) orders them.
struct UnitEnvironment {
  std::map<std::string, std::string> vars;
  std::vector<std::string> files;     ///< the EnvironmentFile= files read
  std::vector<std::string> passed;    ///< PassEnvironment=: from the manager, not known here
  std::vector<std::string> problems;  ///< a file without "-" that is missing or unreadable: every start fails
  std::vector<std::string> ignored;   ///< assignments systemd ignores (a name that is not a variable's), files not read here (a pipe)
};
UnitEnvironment unitEnvironment(const ServiceUnit& unit);

/// The assignments of an EnvironmentFile= text, in order, quoted and escaped
/// as systemd.exec(5) describes (comments, "\" continuations, single and
/// double quotes that may span lines). Assignments of a name that is not a
/// variable's are left out.
std::vector<std::pair<std::string, std::string>> parseEnvironmentFile(const std::string& text);

/// A command line's words with the environment substituted as
/// systemd.service(5) has it: a word "$FOO" becomes FOO's value split into
/// words (zero or more), "${FOO}" anywhere in a word is replaced by the value
/// as it is, "$$" is "$". Each name used that `env` does not hold is added to
/// `unset` (it expands to nothing).
std::vector<std::string> expandCommand(const std::vector<std::string>& words,
                                       const std::map<std::string, std::string>& env,
                                       std::vector<std::string>& unset);

}  // namespace covor::agent
