// When a secure swarm's credentials stop being valid (`covor-agent --check`):
// the X.509 certificates' validity (PEM: the identity certificate, the CAs),
// a CRL's next update, and the <validity> of a signed permissions document
// (S/MIME clear-signed, as scripts/swarm-certs writes it). Once one ends, the
// DDS Security plugins refuse the credentials, or the handshakes with peers
// fail, so a start fails. Pure parsing of the texts given (the DER needed
// for the dates only, no signature checked: the plugins do that).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "covor/net/dds.h"

namespace covor::agent {

/// How many days before a credential ends --check and a start warn of it.
inline constexpr int kCredentialWarnDays = 30;

/// A validity window [s since the Unix epoch, UTC].
struct Validity {
  std::optional<std::int64_t> not_before, not_after;
};

/// Each certificate of a PEM text ("-----BEGIN CERTIFICATE-----" blocks), in
/// order; a block that is not a certificate's DER is left out.
std::vector<Validity> pemCertificateValidity(const std::string& pem);

/// The nextUpdate of the first CRL of a PEM text ("X509 CRL"); nullopt when
/// there is none, or it has no nextUpdate.
std::optional<std::int64_t> pemCrlNextUpdate(const std::string& pem);

/// The earliest not_after and the latest not_before of the <validity> of a
/// permissions document's grants (the XML as text, e.g. a clear-signed .p7s);
/// empty when none can be read.
Validity permissionsValidity(const std::string& text);

/// The validity of each of a secure swarm's credential files, read from
/// them, by name: "the identity certificate", "the identity CA", "the
/// permissions CA", "the permissions", and with a CRL "the CRL's next
/// update" (as its not_after). A file that cannot be read has an empty one.
std::vector<std::pair<std::string, Validity>> credentialValidities(const net::SecurityFiles& files);

/// Of those, the one that ends first; nullptr when none has an end.
const std::pair<std::string, Validity>* firstToEnd(const std::vector<std::pair<std::string, Validity>>& v);

/// "2036-12-22" for a time [s since the epoch, UTC].
std::string utcDate(std::int64_t t);

}  // namespace covor::agent
