#!/usr/bin/env python3
"""A ROS 2 odometry publisher of another DDS, spoken in RTPS by hand.

Only Cyclone DDS is installed here, but a robot's VO runs on whichever DDS its
ROS 2 uses: Fast DDS (ROS 2's default) or RTI Connext, which say where their
participants run in discovery properties of their own. This participant
announces itself as that DDS would (its vendor id and those properties, in
SPDP), its writer of nav_msgs/msg/Odometry on a topic (SEDP), and writes
poses best-effort, over UDP to 127.0.0.1: what Cyclone DDS (and so
covor-agent) receives from such a VO, as the DDSI-RTPS 2.3 specification
(OMG formal/19-04-03) lays it out.

  foreign_dds_publisher.py --domain D --topic rt/vio/odometry --vendor fastdds \
      --property fastdds.physical_data.host=rover3:0 --count 60 --rate 20

With --type-name and --malformed it writes samples of another type that
cannot be deserialized, e.g. on a topic of CoVOR's own swarm (--keyed
--reliable --transient-local --by-source-timestamp, the QoS its readers ask
for).

It sends its announcements to every participant port of the domain on
127.0.0.1 (Cyclone's unicast discovery with ParticipantIndex auto), again
every 0.5 s, so that discovery need not be instant.
"""
import argparse
import hashlib
import os
import socket
import struct
import sys
import time

VENDORS = {"fastdds": b"\x01\x0f", "connext": b"\x01\x01", "other": b"\x01\x42"}

# Submessage ids and entity ids (DDSI-RTPS 2.3, 9.4.5 and 9.3.1.3).
DATA, HEARTBEAT, INFO_TS = 0x15, 0x07, 0x09
SPDP_WRITER, SPDP_READER = 0x000100C2, 0x000100C7
SEDP_PUB_WRITER, SEDP_PUB_READER = 0x000003C2, 0x000003C7
USER_WRITER, USER_KEYED_WRITER = 0x00000103, 0x00000102  # user writers without and with a key
ODOMETRY = "nav_msgs::msg::dds_::Odometry_"

# Parameter ids (9.6.2.2).
PID_SENTINEL, PID_PARTICIPANT_LEASE_DURATION, PID_TOPIC_NAME, PID_TYPE_NAME = 0x0001, 0x0002, 0x0005, 0x0007
PID_DOMAIN_ID, PID_PROTOCOL_VERSION, PID_VENDORID, PID_RELIABILITY = 0x000F, 0x0015, 0x0016, 0x001A
PID_DESTINATION_ORDER = 0x0025
PID_DURABILITY, PID_DEFAULT_UNICAST_LOCATOR, PID_METATRAFFIC_UNICAST_LOCATOR = 0x001D, 0x0031, 0x0032
PID_UNICAST_LOCATOR, PID_PARTICIPANT_GUID, PID_BUILTIN_ENDPOINT_SET = 0x002F, 0x0050, 0x0058
PID_PROPERTY_LIST, PID_ENDPOINT_GUID, PID_DATA_REPRESENTATION, PID_TYPE_INFORMATION = 0x0059, 0x005A, 0x0073, 0x0075
XCDR1, XCDR2 = 0, 2  # DataRepresentationId (DDS-XTypes 1.3, 7.6.3.1.1)


def pad4(b):
    return b + b"\0" * (-len(b) % 4)


def cdr_string(s):
    raw = s.encode() + b"\0"
    return pad4(struct.pack("<I", len(raw)) + raw)


def param(pid, value):
    value = pad4(value)
    return struct.pack("<HH", pid, len(value)) + value


def locator(port):
    return struct.pack("<iI", 1, port) + b"\0" * 12 + bytes([127, 0, 0, 1])  # UDPv4


def param_list(params):
    return b"\x00\x03\x00\x00" + b"".join(params) + struct.pack("<HH", PID_SENTINEL, 0)  # PL_CDR_LE


# XTypes 1.3 TypeInformation (7.6.3.2.2, Annex B), little-endian XCDR2 as the
# PID_TYPE_INFORMATION of an endpoint carries it: a mutable struct of two
# appendable TypeIdentifierWithDependencies, each with a DHEADER. A type
# identifier is an equivalence kind (0xF1 minimal, 0xF2 complete) and a 14-byte
# hash. For the type ids Cyclone's idlc gives nav_msgs/msg/Odometry this gives
# its bytes exactly.
def type_identifier_with_size(tid, size):
    body = tid + b"\x00" + struct.pack("<I", size)  # 15 bytes, padded to the uint32
    return struct.pack("<I", len(body)) + body


def type_identifier_with_dependencies(tid, size, deps):
    seq = struct.pack("<I", len(deps)) + b"".join(type_identifier_with_size(t, s) for t, s in deps)
    body = type_identifier_with_size(tid, size) + struct.pack("<i", len(deps)) + struct.pack("<I", len(seq)) + seq
    return struct.pack("<I", len(body)) + body


def type_information(minimal, complete):
    def member(member_id, value):  # EMHEADER with LC 4: the length follows
        return struct.pack("<II", 0x40000000 | member_id, len(value)) + value
    body = member(0x1001, type_identifier_with_dependencies(*minimal)) + \
        member(0x1002, type_identifier_with_dependencies(*complete))
    return struct.pack("<I", len(body)) + body


def foreign_type_information(type_name):
    """Type ids of a type of that name as another DDS derives them from type
    objects of its own: ids that this Cyclone does not know and cannot look
    up, since the participant offers no TypeLookup service."""
    h = hashlib.sha256(type_name.encode()).digest()
    return type_information((b"\xf1" + h[:14], 180, []), (b"\xf2" + h[14:28], 420, []))


def data_submessage(reader, writer, seq, payload):
    body = struct.pack("<HH", 0, 16) + struct.pack(">II", reader, writer) + struct.pack("<iI", 0, seq) + payload
    return struct.pack("<BBH", DATA, 0x05, len(body)) + body  # E (little endian) and D (data)


def heartbeat(reader, writer, first, last, count):
    body = struct.pack(">II", reader, writer) + struct.pack("<iIiIi", 0, first, 0, last, count)
    return struct.pack("<BBH", HEARTBEAT, 0x01, len(body)) + body


def info_ts():
    t = time.time()
    body = struct.pack("<iI", int(t), int((t % 1.0) * 2**32))
    return struct.pack("<BBH", INFO_TS, 0x01, len(body)) + body


class Cdr:
    """CDR, little endian, aligned from the start of the body: plain CDR
    (XCDR1), or with xcdr2 XCDR2, whose 8-byte values align to 4 and whose
    appendable structs open with a DHEADER (their length in bytes)."""

    def __init__(self, xcdr2=False):
        self.b = bytearray()
        self.xcdr2 = xcdr2

    def align(self, n):
        self.b += b"\0" * (-len(self.b) % (min(n, 4) if self.xcdr2 else n))

    def put(self, fmt, *v):
        self.align(struct.calcsize("<" + fmt[-1]))  # the size of one element
        self.b += struct.pack("<" + fmt, *v)

    def string(self, s):
        raw = s.encode() + b"\0"
        self.put("I", len(raw))
        self.b += raw

    def struct(self, members):
        """An (appendable, in XCDR2) struct whose members `members()` writes."""
        if not self.xcdr2:
            members()
            return
        self.put("I", 0)
        at = len(self.b)
        members()
        struct.pack_into("<I", self.b, at - 4, len(self.b) - at)


def odometry(stamp, frame, child, p, q_xyzw, xcdr2=False):
    """nav_msgs/msg/Odometry: in XCDR1 (CDR_LE), or as a DDS whose ROS 2 types
    are appendable writes it in XCDR2 (D_CDR2_LE: each struct delimited)."""
    c = Cdr(xcdr2)
    zeros = [0.0] * 36

    def header():
        c.struct(lambda: c.put("iI", int(stamp), int(round((stamp % 1.0) * 1e9)) % 1000000000))
        c.string(frame)

    def pose():
        c.struct(lambda: c.put("3d", *p))
        c.struct(lambda: c.put("4d", *q_xyzw))

    def twist():
        c.struct(lambda: c.put("3d", 0.0, 0.0, 0.0))
        c.struct(lambda: c.put("3d", 0.0, 0.0, 0.0))

    def body():
        c.struct(header)
        c.string(child)
        c.struct(lambda: (c.struct(pose), c.put("36d", *zeros)))
        c.struct(lambda: (c.struct(twist), c.put("36d", *zeros)))

    c.struct(body)
    return (b"\x00\x09\x00\x00" if xcdr2 else b"\x00\x01\x00\x00") + bytes(c.b)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--domain", type=int, required=True)
    ap.add_argument("--topic", required=True, help="the DDS topic, e.g. rt/vio/odometry")
    ap.add_argument("--vendor", choices=sorted(VENDORS), default="fastdds")
    ap.add_argument("--property", action="append", default=[], help="NAME=VALUE of the participant (repeatable)")
    ap.add_argument("--count", type=int, default=60)
    ap.add_argument("--rate", type=float, default=20.0)
    ap.add_argument("--speed", type=float, default=1.0, help="forward along the optical axis [units/s]")
    ap.add_argument("--wait", type=float, default=2.0, help="seconds of announcements before the first pose")
    ap.add_argument("--type-information", action="store_true",
                    help="announce the writer with XTypes type ids of its own (as Fast DDS 3 does)")
    ap.add_argument("--data-representation", choices=["xcdr1", "xcdr2"],
                    help="announce the writer's data representation (default: none, which means XCDR1)")
    ap.add_argument("--malformed", action="store_true",
                    help="write payloads that cannot be deserialized (a string longer than the sample; "
                    "for another type than Odometry, 8 bytes)")
    ap.add_argument("--type-name", default=ODOMETRY,
                    help="the DDS type name; another type than Odometry needs --malformed, e.g. "
                    "covor::msg::KeyframeMsg on the topic covor_keyframes")
    ap.add_argument("--keyed", action="store_true", help="announce a writer of a keyed type")
    ap.add_argument("--reliable", action="store_true", help="announce a reliable writer (default: best effort)")
    ap.add_argument("--transient-local", action="store_true",
                    help="announce a transient-local writer (default: volatile)")
    ap.add_argument("--by-source-timestamp", action="store_true",
                    help="announce destination order by source timestamp (default: by reception)")
    ap.add_argument("--max-index", type=int, default=50, help="Cyclone's MaxAutoParticipantIndex")
    a = ap.parse_args()
    if a.type_name != ODOMETRY and not a.malformed:
        ap.error("--type-name: only Odometry payloads are written; another type needs --malformed")
    writer = USER_KEYED_WRITER if a.keyed else USER_WRITER
    props = []
    for kv in a.property:
        name, sep, value = kv.partition("=")
        if not sep:
            ap.error(f"--property {kv!r}: expected NAME=VALUE")
        props.append((name, value))
    vendor = VENDORS[a.vendor]
    prefix = vendor + struct.pack(">H", os.getpid() & 0xFFFF) + struct.pack(">I", os.getpid()) + b"\xc0\x7a\x00\x01"
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    port = sock.getsockname()[1]
    header = b"RTPS\x02\x03" + vendor + prefix

    spdp = param_list([
        param(PID_PROTOCOL_VERSION, b"\x02\x03"),
        param(PID_VENDORID, vendor),
        param(PID_DOMAIN_ID, struct.pack("<I", a.domain)),
        param(PID_PARTICIPANT_GUID, prefix + struct.pack(">I", 0x000001C1)),
        param(PID_METATRAFFIC_UNICAST_LOCATOR, locator(port)),
        param(PID_DEFAULT_UNICAST_LOCATOR, locator(port)),
        param(PID_BUILTIN_ENDPOINT_SET, struct.pack("<I", 0x3F)),
        param(PID_PARTICIPANT_LEASE_DURATION, struct.pack("<iI", 30, 0)),
        param(PID_PROPERTY_LIST, struct.pack("<I", len(props)) +
              b"".join(cdr_string(n) + cdr_string(v) for n, v in props)),
    ])
    sedp = param_list([
        param(PID_ENDPOINT_GUID, prefix + struct.pack(">I", writer)),
        param(PID_PARTICIPANT_GUID, prefix + struct.pack(">I", 0x000001C1)),
        param(PID_TOPIC_NAME, cdr_string(a.topic)),
        param(PID_TYPE_NAME, cdr_string(a.type_name)),
        param(PID_RELIABILITY, struct.pack("<IiI", 2 if a.reliable else 1, 0, 0)),  # reliable or best effort
        param(PID_DURABILITY, struct.pack("<I", 1 if a.transient_local else 0)),  # transient local or volatile
        param(PID_DESTINATION_ORDER, struct.pack("<I", 1 if a.by_source_timestamp else 0)),
        param(PID_UNICAST_LOCATOR, locator(port)),
        param(PID_PROTOCOL_VERSION, b"\x02\x03"),
        param(PID_VENDORID, vendor),
    ] + ([param(PID_TYPE_INFORMATION, foreign_type_information(a.type_name))]
         if a.type_information else []) +
        ([param(PID_DATA_REPRESENTATION, struct.pack("<Ih", 1, XCDR2 if a.data_representation == "xcdr2" else XCDR1))]
         if a.data_representation else []))
    base = 7400 + 250 * a.domain
    discovery_ports = [base + 10 + 2 * i for i in range(a.max_index + 1)]
    data_ports = [base + 11 + 2 * i for i in range(a.max_index + 1)]
    hb = 0

    def announce():
        nonlocal hb
        hb += 1
        m = header + info_ts() + data_submessage(SPDP_READER, SPDP_WRITER, 1, spdp)
        s = header + info_ts() + data_submessage(SEDP_PUB_READER, SEDP_PUB_WRITER, 1, sedp) + \
            heartbeat(SEDP_PUB_READER, SEDP_PUB_WRITER, 1, 1, hb)
        for p in discovery_ports:
            for msg in (m, s):
                try:
                    sock.sendto(msg, ("127.0.0.1", p))
                except OSError:
                    pass
        try:  # what the peers send us (acknowledgements, their announcements): not needed
            while sock.recv(65536):
                pass
        except (BlockingIOError, OSError):
            pass

    t_end = time.monotonic() + a.wait
    while time.monotonic() < t_end:
        announce()
        time.sleep(0.25)
    next_announce = time.monotonic() + 0.5
    for i in range(a.count):
        t = time.time()
        d = a.speed * i / a.rate
        payload = odometry(t, "odom", "camera", (0.0, 0.0, d), (0, 0, 0, 1), a.data_representation == "xcdr2")
        if a.malformed and a.type_name == ODOMETRY:  # the stamp, then a frame_id that claims 2 GB
            payload = payload[:12] + struct.pack("<I", 0x7FFFFFF0) + b"odom"
        elif a.malformed:  # plain CDR, and a sample that ends after 8 bytes (e.g. a uint16 and a uint32 key)
            payload = b"\x00\x01\x00\x00" + struct.pack("<HHI", 9, 0, i + 1)
        msg = header + info_ts() + data_submessage(0, writer, i + 1, payload)
        if a.reliable:  # the writer's history: what a reliable reader waits for before it delivers
            msg += heartbeat(0, writer, 1, i + 1, i + 1)
        for p in data_ports:
            try:
                sock.sendto(msg, ("127.0.0.1", p))
            except OSError:
                pass
        if time.monotonic() >= next_announce:
            announce()
            next_announce += 0.5
        time.sleep(1.0 / a.rate)
    what = "poses" if a.type_name == ODOMETRY else f"samples of {a.type_name}"
    print(f"{a.count} {what} sent as a {a.vendor} participant with {len(props)} properties", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
