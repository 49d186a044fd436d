"""A hung fusion thread stops the systemd watchdog, and the daemon says so.

Runs covor-agent under NOTIFY_SOCKET and WATCHDOG_USEC (2 s, so the stall limit
is 1 s), stops only its fusion thread ("a1-fusion") with ptrace for 3 s (the
other threads run on), then lets it go. Checks that WATCHDOG=1 stops during
the stall, that STATUS= and the log report it once, that the notifications
come back after it, and that SIGTERM still gives a clean exit.
Usage: watchdog_stall.py AGENT CONFIG SOCKET LOG
"""
import ctypes
import os
import signal
import socket
import subprocess
import sys
import time

PTRACE_DETACH, PTRACE_SEIZE, PTRACE_INTERRUPT, WALL = 17, 0x4206, 0x4207, 0x40000000
STALL_S, LIMIT_S, TICK_S = 3.0, 1.0, 0.2

agent, config, sock_path, log_path = sys.argv[1:5]
libc = ctypes.CDLL(None, use_errno=True)
libc.ptrace.argtypes = [ctypes.c_long, ctypes.c_long, ctypes.c_void_p, ctypes.c_void_p]


def fail(why):
    print("FAIL:", why)
    try:
        print(open(log_path).read())
    except OSError:
        pass
    sys.exit(1)


def ptrace(req, tid):
    if libc.ptrace(req, tid, None, None) != 0:
        fail(f"ptrace({req:#x}, {tid}): errno {ctypes.get_errno()}")


if os.path.exists(sock_path):
    os.unlink(sock_path)
sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
sock.bind(sock_path)
sock.settimeout(0.05)
msgs = []  # (time, line)


def receive(until, stop_at=None):
    while time.monotonic() < until:
        try:
            data = sock.recv(4096).decode()
        except socket.timeout:
            continue
        for line in data.splitlines():
            msgs.append((time.monotonic(), line))
            if stop_at and stop_at(line):
                return True
    return False


env = dict(os.environ, NOTIFY_SOCKET=sock_path, WATCHDOG_USEC="2000000")
with open(log_path, "w") as log:
    proc = subprocess.Popen([agent, "--config", config], stdout=log, stderr=subprocess.STDOUT, env=env)
try:
    fed = lambda: sum(1 for _, m in msgs if m == "WATCHDOG=1")
    deadline = time.monotonic() + 30
    while fed() < 3 and time.monotonic() < deadline:
        receive(time.monotonic() + 0.2)
    if not any(m == "READY=1" for _, m in msgs) or fed() < 3:
        fail("no READY=1 and watchdog notifications before the stall")
    tids = [t for t in os.listdir(f"/proc/{proc.pid}/task")
            if open(f"/proc/{proc.pid}/task/{t}/comm").read().strip() == "a1-fusion"]
    if len(tids) != 1:
        fail(f"fusion thread not found by name: {tids}")
    tid = int(tids[0])
    ptrace(PTRACE_SEIZE, tid)
    ptrace(PTRACE_INTERRUPT, tid)
    os.waitpid(tid, WALL)
    t_stop = time.monotonic()
    receive(t_stop + STALL_S)
    ptrace(PTRACE_DETACH, tid)
    t_go = time.monotonic()
    receive(t_go + 2.0)
    proc.send_signal(signal.SIGTERM)
    receive(time.monotonic() + 20, lambda m: m == "STOPPING=1")
    rc = proc.wait(timeout=60)
finally:
    if proc.poll() is None:
        proc.kill()
    sock.close()
    os.unlink(sock_path)

log_text = open(log_path).read()
late_feeds = [t - t_stop for t, m in msgs if m == "WATCHDOG=1" and t_stop + LIMIT_S + TICK_S + 0.3 < t < t_go]
if late_feeds:
    fail(f"the watchdog was fed during the stall, {late_feeds} s after it began")
after = [t - t_go for t, m in msgs if m == "WATCHDOG=1" and t > t_go]
if not after or after[0] > LIMIT_S:
    fail(f"the watchdog was not fed again within {LIMIT_S} s of the end of the stall: {after[:1]}")
stalled_status = [m for t, m in msgs if m.startswith("STATUS=fusion stalled for") and t_stop < t < t_go + TICK_S + 0.3]
if not stalled_status:
    fail("no STATUS= line reports the stall")
if log_text.count("has shown no progress for") != 1 or "the systemd watchdog is no longer notified" not in log_text:
    fail("the stall is not logged exactly once")
if log_text.count("makes progress again") != 1:
    fail("the end of the stall is not logged exactly once")
if rc != 0:
    fail(f"exit {rc} after SIGTERM")
last_before = max((t - t_stop for t, m in msgs if m == "WATCHDOG=1" and t < t_go), default=float("nan"))
print(f"PASS watchdog stall: fusion thread stopped {STALL_S:.0f} s; last WATCHDOG=1 {last_before:.2f} s into it, "
      f"again {after[0]:.2f} s after; {stalled_status[0]!r}; exit 0")
