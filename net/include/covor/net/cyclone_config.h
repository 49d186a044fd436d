// What a Cyclone DDS configuration string is made of, as dds_create_domain()
// reads it (Cyclone 0.10): a list split at every ',', blanks before each
// element skipped, empty elements ignored. An element that starts with '<' is
// XML; any other names a file, with or without "file://" (no environment
// variables are expanded). Later elements win. Of the <Domain> elements of
// all of them, only those whose Id is "any" (the default) or the domain's id
// apply: a configuration written for another domain is ignored without a
// word, and that domain runs on Cyclone's defaults. Pure: it reads no file.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace covor::net {

struct CycloneConfigPart {
  bool is_xml = false;  ///< text is XML; otherwise the path of a file
  std::string text;
};

/// The elements of a configuration list, in order.
std::vector<CycloneConfigPart> cycloneConfigParts(const std::string& list);

/// The Id of each <Domain> element of an XML text (comments left out), in
/// lower case; "any" for one without an Id.
std::vector<std::string> cycloneDomainIds(const std::string& xml);

/// Whether a <Domain> of that Id applies to `domain_id`.
bool cycloneDomainApplies(const std::string& id, std::uint32_t domain_id);

/// The Ids of the <Domain> elements of several XML texts, in order.
std::vector<std::string> cycloneDomainIds(const std::vector<std::string>& xml_texts);

/// Whether a configuration with <Domain> elements of these Ids applies to
/// `domain_id`: one of them does, or there are none (nothing to ignore).
bool cycloneConfigApplies(const std::vector<std::string>& ids, std::uint32_t domain_id);

/// The file Cyclone traces `domain_id` to, given the XML texts of a
/// configuration list in order (files read by the caller): nullopt when
/// tracing is off (Tracing/Verbosity "none" and no Tracing/Category, the
/// default). Of the <Domain> elements that apply, the last Verbosity,
/// Category and OutputFile set win; OutputFile defaults to "cyclonedds.log",
/// relative to the working directory. Cyclone opens it for writing when the
/// domain is created (truncating it), and the domain fails to open when it
/// cannot ("<file>: cannot open for writing"); "stdout" and "stderr" are
/// those streams.
std::optional<std::string> cycloneTraceFile(const std::vector<std::string>& texts, std::uint32_t domain_id);

/// The configuration list `list` with tracing sent to /dev/null: one more
/// element at its end, which wins over the list's own Tracing/OutputFile.
/// For a trial or a probe that opens the domain beside (or instead of) the
/// agent: Cyclone would truncate the agent's trace file when it creates it.
std::string cycloneWithoutTrace(const std::string& list);

/// Whether a message of Cyclone's log says that it refuses its configuration
/// ("config: ..." of an element or value it does not take, "can't open
/// configuration file ...", "<trace file>: cannot open for writing"): a start
/// with it can never work, unlike one on an interface that is not up yet.
bool cycloneConfigRefusal(const std::string& message);

}  // namespace covor::net
