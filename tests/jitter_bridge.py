#!/usr/bin/python3
"""A radio whose every frame takes a random time: an Ethernet bridge between two
interfaces (run it in a network namespace of its own) that holds each frame for
a delay drawn uniformly from [MIN, MAX] ms, independently of the others, so
that frames overtake each other. The kernel here has no netem; this does in
user space what `tc qdisc ... netem delay` would, plus the reordering that
independent delays bring. With --loss P it also drops each frame with
probability P, independently (netem's `loss P`). swarm_two_hosts runs a
swarm through it.

Frames pass unchanged except for the UDP checksum of IPv4 datagrams, which is
zeroed ("none", RFC 768): a veth leaves it to be completed by offload, and a
frame taken off one veth and put on another would arrive with a wrong one.

SIGTERM or SIGINT ends it; it writes what it did to --stats as JSON: frames
and bytes each way, frames that arrived out of order, frames dropped, the
delays it drew.
"""
import argparse
import heapq
import json
import random
import select
import signal
import socket
import struct
import sys
import time

ETH_P_ALL = 0x0003
PACKET_OUTGOING = 4


def zero_udp_checksum(frame):
    """The frame with the UDP checksum of an IPv4 datagram's first fragment zeroed."""
    if len(frame) < 34 or frame[12:14] != b"\x08\x00":
        return frame
    ihl = (frame[14] & 0x0F) * 4
    frag_offset = struct.unpack_from("!H", frame, 20)[0] & 0x1FFF
    if frame[23] != 17 or frag_offset != 0 or len(frame) < 14 + ihl + 8:
        return frame
    f = bytearray(frame)
    f[14 + ihl + 6:14 + ihl + 8] = b"\x00\x00"
    return bytes(f)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("if_a")
    ap.add_argument("if_b")
    ap.add_argument("--delay-ms", nargs=2, type=float, metavar=("MIN", "MAX"), required=True)
    ap.add_argument("--loss", type=float, default=0.0, metavar="P", help="drop each frame with probability P")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--stats", required=True, help="where to write what it did (JSON), at the end")
    a = ap.parse_args()
    lo, hi = a.delay_ms
    if not 0 <= lo <= hi:
        ap.error("--delay-ms: expected 0 <= MIN <= MAX")
    if not 0 <= a.loss < 1:
        ap.error("--loss: expected 0 <= P < 1")
    print("jitter bridge %s <-> %s: %.0f-%.0f ms each frame, %.1f %% dropped, seed %d"
          % (a.if_a, a.if_b, lo, hi, 100 * a.loss, a.seed), flush=True)
    rng = random.Random(a.seed)
    loss_rng = random.Random(a.seed + 1)  # the delays drawn do not depend on the loss
    socks = []
    for name in (a.if_a, a.if_b):
        s = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        s.bind((name, 0))
        s.setblocking(False)
        socks.append(s)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    names = ["%s->%s" % (a.if_a, a.if_b), "%s->%s" % (a.if_b, a.if_a)]
    stats = {n: {"frames": 0, "bytes": 0, "out_of_order": 0, "dropped": 0} for n in names}
    delays = []
    heap = []  # (due, arrival number, direction, frame)
    arrived = 0
    last_sent = [-1, -1]  # arrival number of the last frame sent, each way
    while not stop:
        timeout = max(0.0, heap[0][0] - time.monotonic()) if heap else 0.5
        try:
            readable, _, _ = select.select(socks, [], [], timeout)
        except InterruptedError:
            continue
        for s in readable:
            d = socks.index(s)
            while True:
                try:
                    frame, addr = s.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                if addr[2] == PACKET_OUTGOING:  # what this bridge (or the namespace) sent
                    continue
                if a.loss > 0 and loss_rng.random() < a.loss:
                    stats[names[d]]["dropped"] += 1
                    continue
                delay = rng.uniform(lo, hi) / 1000.0
                delays.append(delay)
                heapq.heappush(heap, (time.monotonic() + delay, arrived, d, zero_udp_checksum(frame)))
                arrived += 1
        now = time.monotonic()
        while heap and heap[0][0] <= now:
            _, n, d, frame = heapq.heappop(heap)
            try:
                socks[1 - d].send(frame)
            except OSError:
                continue  # the other side is down: the frame is lost, as on a radio
            st = stats[names[d]]
            st["frames"] += 1
            st["bytes"] += len(frame)
            if n < last_sent[d]:
                st["out_of_order"] += 1
            last_sent[d] = max(last_sent[d], n)
    delays.sort()
    out = {"delay_ms": [lo, hi], "loss": a.loss, "seed": a.seed, "directions": stats,
           "delay_drawn_ms": {"n": len(delays),
                              "median": 1000 * delays[len(delays) // 2] if delays else None,
                              "max": 1000 * delays[-1] if delays else None}}
    with open(a.stats, "w") as f:
        json.dump(out, f, indent=1)
    print("jitter bridge: " + "; ".join("%s %d frames, %d out of order, %d dropped"
                                        % (n, s["frames"], s["out_of_order"], s["dropped"])
                                        for n, s in stats.items()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
