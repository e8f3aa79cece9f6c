#!/usr/bin/env python3
"""A Hokuyo scanner for the test suite: speaks SCIP 2.0 (Hokuyo's "Communication Protocol
Specification SCIP 2.0") over loopback TCP, as the Ethernet models do, or over a pseudo-terminal,
as the USB models do. Written from the specification, independently of the Rust reader.

It answers SCIP2.0, VV, PP, II, BM, QT, RS and streams MD scans at the model's rate. The ranges
are a known function of the scan number and the step (`range_mm`), with the scan number in the
first step, so a test can check every decoded value. Faults on request: a wrong checksum every
N scans, a scan cut short mid-stream, the connection dropped mid-scan, and a reboot (the port
refuses connections for a while, the clock starts over).

    scip_emulator.py --tcp [--model ust-10lx] [--corrupt-every N] [--truncate-at K]
                     [--drop-at K] [--reboot-at K --reboot-s S]
    scip_emulator.py --pty [--model urg-04lx]

Prints "tcp PORT" or "pty PATH" on its first line, then one line per event ("connected",
"scan K", "corrupted K", "truncated K", "dropped K", "rebooting"). Stops after --max-s seconds.
"""

import argparse
import os
import select
import socket
import sys
import time
import tty

MODELS = {
    # UST-10LX: 1081 steps over 270 degrees at 40 Hz, 30 m.
    "ust-10lx": dict(MODL="UST-10LX(Hokuyo Automatic Co.,Ltd.)", DMIN=20, DMAX=30000, ARES=1440, AMIN=0, AMAX=1080, AFRT=540, SCAN=2400),
    # URG-04LX: 682 steps over 240 degrees at 10 Hz, 5.6 m.
    "urg-04lx": dict(MODL="URG-04LX(Hokuyo Automatic Co.,Ltd.)", DMIN=20, DMAX=5600, ARES=1024, AMIN=44, AMAX=725, AFRT=384, SCAN=600),
}

# The clock starts 3 s before its 24-bit wrap, so every test run crosses it.
CLOCK_START_MS = (1 << 24) - 3000


def checksum(data: bytes) -> bytes:
    return bytes([(sum(data) & 0x3F) + 0x30])


def encode(value: int, chars: int) -> bytes:
    return bytes(((value >> (6 * (chars - 1 - i))) & 0x3F) + 0x30 for i in range(chars))


def line(content: bytes) -> bytes:
    return content + checksum(content) + b"\n"


def range_mm(scan: int, step: int, p: dict) -> int:
    """The emulator's scene: step 0 carries the scan number, every 97th step is an error code
    (no return), every 101st is beyond DMAX; the rest is a known pattern within DMIN..DMAX."""
    if step == 0:
        return p["DMIN"] + scan % 4000
    if step % 97 == 0:
        return 1  # SCIP error code: no echo
    if step % 101 == 0:
        return p["DMAX"] + 1
    span = min(p["DMAX"], 8000) - 500
    return 500 + (step * 37 + scan * 11) % span


class Sensor:
    def __init__(self, args):
        self.args = args
        self.p = MODELS[args.model]
        self.steps = self.p["AMAX"] - self.p["AMIN"] + 1
        self.period = 60.0 / self.p["SCAN"]
        self.scan = 0
        self.boot = time.monotonic()
        self.faults_done = set()

    def clock_ms(self) -> int:
        return (CLOCK_START_MS + int((time.monotonic() - self.boot) * 1000)) & 0xFFFFFF

    def answer(self, cmd: bytes, status: bytes, lines=()) -> bytes:
        out = cmd + b"\n" + line(status)
        for l in lines:
            out += l
        return out + b"\n"

    def params(self):
        # Parameter lines: "KEY:value;" and the checksum of the part before ';'.
        return [f"{k}:{v}".encode() + b";" + checksum(f"{k}:{v}".encode()) + b"\n" for k, v in self.p.items()]

    def handle(self, cmd: bytes):
        """The answer to one command line, and whether it starts (True) or stops (False) streaming."""
        name = cmd[:2]
        if cmd == b"SCIP2.0":
            return self.answer(cmd, b"0E"), None  # already in SCIP 2.0
        if name == b"VV":
            return self.answer(cmd, b"00", [b"VEND:Hokuyo Automatic Co.,Ltd.;" + checksum(b"VEND:Hokuyo Automatic Co.,Ltd.") + b"\n"]), None
        if name == b"PP":
            return self.answer(cmd, b"00", self.params()), None
        if name == b"II":
            return self.answer(cmd, b"00", [b"STAT:sensor is working normally;" + checksum(b"STAT:sensor is working normally") + b"\n"]), None
        if name in (b"BM", b"RS"):
            return self.answer(cmd, b"00"), None
        if name == b"QT":
            return self.answer(cmd, b"00"), False
        if name == b"MD" and len(cmd) >= 15:
            start, end = int(cmd[2:6]), int(cmd[6:10])
            if start != self.p["AMIN"] or end != self.p["AMAX"] or cmd[10:15] != b"00000":
                return self.answer(cmd, b"10"), None  # this emulator streams the full range only
            self.md_echo = cmd[:15]
            return self.answer(cmd, b"00"), True
        return self.answer(cmd, b"0E"), None

    def scan_block(self, k: int) -> bytes:
        data = b"".join(encode(range_mm(k, i, self.p), 3) for i in range(self.steps))
        out = self.md_echo + b"\n" + line(b"99") + line(encode(self.clock_ms(), 4))
        for i in range(0, len(data), 64):
            out += line(data[i : i + 64])
        return out + b"\n"


def say(*words):
    print(*words, flush=True)


def serve(sensor, read, write, args, can_drop):
    """One client session; returns 'closed', 'dropped' or 'reboot'."""
    buf = b""
    streaming = False
    next_due = time.monotonic()
    while time.monotonic() < args.deadline:
        timeout = max(0.0, next_due - time.monotonic()) if streaming else 0.05
        data = read(timeout)
        if data is None:
            return "closed"
        buf += data
        while b"\n" in buf:
            raw, buf = buf.split(b"\n", 1)
            cmd = raw.rstrip(b"\r")
            if not cmd:
                continue
            reply, stream = sensor.handle(cmd)
            write(reply)
            if stream is not None:
                streaming = stream
                next_due = time.monotonic() + sensor.period
        if not streaming or time.monotonic() < next_due:
            continue
        k = sensor.scan
        sensor.scan += 1
        next_due += sensor.period
        block = sensor.scan_block(k)
        if can_drop and args.drop_at == k and "drop" not in sensor.faults_done:
            sensor.faults_done.add("drop")
            write(block[: len(block) // 2])
            say("dropped", k)
            return "dropped"
        if can_drop and args.reboot_at == k and "reboot" not in sensor.faults_done:
            sensor.faults_done.add("reboot")
            say("rebooting")
            return "reboot"
        if args.truncate_at == k:
            write(block[: len(block) // 2])
            say("truncated", k)
            continue
        if args.corrupt_every and k % args.corrupt_every == args.corrupt_every - 1:
            i = len(block) // 2
            while block[i : i + 1] in (b"\n", b""):
                i += 1
            flipped = bytes([0x30 + ((block[i] - 0x30 + 1) % 64)])
            block = block[:i] + flipped + block[i + 1 :]
            say("corrupted", k)
        else:
            say("scan", k)
        write(block)
    return "closed"


def run_tcp(sensor, args):
    def listen(port=0):
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", port))
        s.listen(1)
        s.settimeout(0.1)
        return s

    server = listen()
    port = server.getsockname()[1]
    say("tcp", port)
    while time.monotonic() < args.deadline:
        try:
            conn, _ = server.accept()
        except socket.timeout:
            continue
        say("connected")
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

        def read(timeout, conn=conn):
            r, _, _ = select.select([conn], [], [], timeout)
            if not r:
                return b""
            try:
                data = conn.recv(4096)
            except ConnectionError:
                return None
            return data or None

        def write(data, conn=conn):
            try:
                conn.sendall(data)
            except (BrokenPipeError, ConnectionError):
                pass

        how = serve(sensor, read, write, args, can_drop=True)
        conn.close()
        if how == "reboot":
            server.close()
            time.sleep(args.reboot_s)  # connections are refused meanwhile
            sensor.boot = time.monotonic()  # the clock starts over
            server = listen(port)
            say("rebooted")


def run_pty(sensor, args):
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    say("pty", os.ttyname(slave))

    def read(timeout):
        r, _, _ = select.select([master], [], [], timeout)
        if not r:
            return b""
        try:
            return os.read(master, 4096)
        except OSError:
            return b""  # no client has the terminal open right now

    def write(data):
        os.write(master, data)

    while time.monotonic() < args.deadline:
        serve(sensor, read, write, args, can_drop=False)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--tcp", action="store_true")
    mode.add_argument("--pty", action="store_true")
    ap.add_argument("--model", choices=sorted(MODELS), default="ust-10lx")
    ap.add_argument("--corrupt-every", type=int, default=0)
    ap.add_argument("--truncate-at", type=int, default=-1)
    ap.add_argument("--drop-at", type=int, default=-1)
    ap.add_argument("--reboot-at", type=int, default=-1)
    ap.add_argument("--reboot-s", type=float, default=1.0)
    ap.add_argument("--max-s", type=float, default=60.0)
    args = ap.parse_args()
    args.deadline = time.monotonic() + args.max_s
    sensor = Sensor(args)
    (run_tcp if args.tcp else run_pty)(sensor, args)


if __name__ == "__main__":
    main()
