"""Helpers of the rig tests (loaded by path): start ``dr-rig-emulator``, read its packets.

Not a test module. The emulator runs as the console script, a process of its own, on
127.0.0.1 with a free command port (``--port 0``; the port is read from its first line).
"""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from dr_plant_sim.protocol import RECEIVE_BUFFER, SamplePacket, decode_sample

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / 'config' / 'rig_emulated.yaml'
EMULATOR = Path(sys.executable).with_name('dr-rig-emulator')
RATE = 1000.0
PERIOD = 1.0 / RATE


class EmulatorProcess:
    """``dr-rig-emulator`` sending its samples to ``bridge_port``."""

    def __init__(self, bridge_port: int, tmp: Path, *args: str) -> None:
        self.summary_path = tmp / f'summary-{bridge_port}.json'
        self.process = subprocess.Popen(
            [str(EMULATOR), str(SCENARIO), '--port', '0', '--bridge-port', str(bridge_port),
             '--summary', str(self.summary_path), *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert self.process.stdout is not None
        line = self.process.stdout.readline()
        found = re.search(r'listening on 127\.0\.0\.1:(\d+)', line)
        if found is None:
            self.process.kill()
            _, err = self.process.communicate()
            msg = f'dr-rig-emulator did not start: {line!r} {err!r}'
            raise AssertionError(msg)
        self.port = int(found.group(1))
        self.address = ('127.0.0.1', self.port)

    def finish(self, timeout: float = 30.0) -> tuple[int, str, dict[str, Any]]:
        """Wait for the end; exit code, stdout and the JSON summary."""
        out, err = self.process.communicate(timeout=timeout)
        summary = (json.loads(self.summary_path.read_text())
                   if self.summary_path.exists() else {})
        return self.process.returncode, out + err, summary

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.communicate()


def client_socket(port: int = 0) -> socket.socket:
    """Bind a UDP socket to a loopback port (0: a free one), the test's stand-in bridge."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
    sock.bind(('127.0.0.1', port))
    sock.settimeout(0.5)
    return sock


def receive(sock: socket.socket, deadline: float) -> SamplePacket | None:
    """Return the next sample packet, or None when nothing came before ``deadline``."""
    while time.monotonic() < deadline:
        try:
            return decode_sample(sock.recv(2048))
        except TimeoutError:
            continue
    return None
