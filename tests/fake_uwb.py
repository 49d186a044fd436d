#!/usr/bin/env python3
"""A UWB device on a pseudo-terminal, for tests.

fake_uwb.py LINK SECONDS [covor|dwm1001|linktrack|linktrack-tag]: makes a pty, points LINK at it (as
/dev/serial/by-id/... would) and writes for SECONDS, 10 times a second:
- covor (the default): the CoVOR line protocol, a line per peer: anchor 7 at
  about 12 m, anchor 9 at about 3 m, agent 2 at about 4 m, and one line with a
  bad checksum. The device clock starts at 1000 s.
- dwm1001: the PANS shell's lec output, anchors 022E at 3.44 m and 9280 at
  5.68 m.
- linktrack: Nooploop LinkTrack NodeFrame2 frames of tag 1 (the binary NLink
  protocol, written here from its layout, independently of CoVOR's decoder):
  anchor 7 at about 12 m, anchor 9 at about 3 m, agent 2 at about 4 m, the
  rangings 20 ms before each frame; of every 10 frames one follows bytes of
  another kind, and one has a bad checksum. The modules' clock starts at
  1000 s.
- linktrack-tag: TagFrame0 frames of a tag of the anchor-based mode (128 bytes,
  no length field): anchor 0 at about 12 m, anchor 3 at 3.2 m, the others not
  ranged (0); of every 10 frames one has a bad checksum.
Then LINK is removed.
"""
import os
import signal
import struct
import sys
import time


def cvr(t_ms, kind, peer, r):
    body = "CVR,%d,%s,%d,%.3f,-80.0,-81.0" % (t_ms, kind, peer, r)
    s = 0
    for ch in body:
        s ^= ord(ch)
    return "$%s*%02X\r\n" % (body, s)


def node_frame2(t_ms, nodes):
    """nodes: (role, id, distance_m); 1 = anchor, 2 = tag."""
    fixed = bytearray(119)
    fixed[0:2] = b"\x55\x04"
    fixed[4] = 2  # a tag
    fixed[5] = 1
    struct.pack_into("<I", fixed, 6, t_ms)
    fixed[118] = len(nodes)
    body = bytes(fixed)
    for role, ident, d in nodes:
        mm = int(round(d * 1000)).to_bytes(3, "little", signed=True)
        body += bytes([role, ident]) + mm + bytes([180, 160]) + struct.pack("<I", t_ms - 20) + b"\0\0"
    n = len(body) + 1
    body = body[:2] + struct.pack("<H", n) + body[4:]
    return body + bytes([sum(body) % 256])


def tag_frame0(t_ms, distances):
    """distances: 8 distances [m] to anchors 0-7, 0 for none."""
    f = bytearray(128)
    f[0:2] = b"\x55\x01"
    f[2] = 1  # id
    f[3] = 2  # a tag
    for i, d in enumerate(distances):
        f[22 + 3 * i:25 + 3 * i] = int(round(d * 1000)).to_bytes(3, "little", signed=True)
    struct.pack_into("<I", f, 112, t_ms)
    f[127] = sum(f[:127]) % 256
    return bytes(f)


def main():
    link, seconds = sys.argv[1], float(sys.argv[2])
    # A test that kills it (SIGTERM) gets LINK removed too.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    kind = sys.argv[3] if len(sys.argv) > 3 else "covor"
    dwm = kind == "dwm1001"
    master, slave = os.openpty()
    os.symlink(os.ttyname(slave), link)
    t0 = time.monotonic()
    i = 0
    try:
        while time.monotonic() - t0 < seconds:
            t = 0.1 * i
            ms = 1000e3 + t * 1e3
            if kind in ("linktrack", "linktrack-tag"):
                if kind == "linktrack-tag":
                    frame = tag_frame0(int(ms), [12.0 + 0.01 * (i % 7), 0, 0, 3.2, 0, 0, 0, 0])
                else:
                    frame = node_frame2(int(ms), [(1, 7, 12.0 + 0.01 * (i % 7)), (1, 9, 3.2), (2, 2, 4.3)])
                    if i % 10 == 0:
                        frame = b"\x55\x07\x10\x00 another frame" + frame  # an AoA frame's start
                if i % 10 == 5:
                    frame = frame[:-1] + bytes([(frame[-1] + 1) % 256])
                os.write(master, frame)
                i += 1
                time.sleep(max(0.0, t0 + 0.1 * i - time.monotonic()))
                continue
            if dwm:
                lines = ("DIST,2,AN0,022E,7.94,8.03,0.00,3.44,AN1,9280,7.95,0.00,0.00,5.68,"
                         "POS,6.95,5.37,-1.97,52\r\n")
            else:
                lines = cvr(ms, "N", 7, 12.0 + 0.01 * (i % 7)) + cvr(ms + 1, "N", 9, 3.2) + cvr(ms + 2, "A", 2, 4.3)
                if i == 5:
                    lines += "$CVR,zz,A*00\r\n"
            os.write(master, lines.encode())
            i += 1
            time.sleep(max(0.0, t0 + 0.1 * i - time.monotonic()))
    finally:
        os.remove(link)


if __name__ == "__main__":
    main()
