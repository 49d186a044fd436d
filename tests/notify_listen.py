#!/usr/bin/env python3
"""Listens on a systemd notify socket (what NOTIFY_SOCKET names) as systemd
does, and prints every line the service sends (READY=1, WATCHDOG=1,
STATUS=..., STOPPING=1) until STOPPING=1 or the time is up.

usage: notify_listen.py SOCKET [SECONDS]   (default 12 s)
"""
import socket
import sys
import time

s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
s.bind(sys.argv[1])
s.settimeout(0.5)
end = time.time() + (float(sys.argv[2]) if len(sys.argv) > 2 else 12.0)
while time.time() < end:
    try:
        msg = s.recv(4096).decode()
    except socket.timeout:
        continue
    for line in msg.splitlines():
        print(line, flush=True)
    if "STOPPING=1" in msg:
        break
