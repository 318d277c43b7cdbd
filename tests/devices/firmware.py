"""The real grbl 1.1h firmware (grbl-sim) on a pseudo-terminal, for the tests that need it.

The simulator is a developer tool beside the project (``../shared/tools/grbl-sim``, or where
``RLSAR_GRBL_SIM`` says); tests build it when it is there and skip, saying so, when it is not.
:class:`Board` runs it through the tool's own bridge; :class:`SteppedBoard` runs it with its
step log on, so a test sees the carriage move from outside the serial link.
"""

import os
import pty
import select
import signal
import subprocess
import sys
import threading
import time
import tty
from pathlib import Path

import pytest

GRBL_SIM = Path(os.environ.get("RLSAR_GRBL_SIM")
                or Path(__file__).resolve().parents[3] / "shared" / "tools" / "grbl-sim")
STEPS_PER_MM = 250.0  # a fresh EEPROM's $100 = $101


def build_firmware(out: Path) -> Path:
    """Build grbl-sim into ``out`` (or skip the test when the tool is not on this machine)."""
    if not (GRBL_SIM / "build.sh").exists():
        pytest.skip(f"the grbl firmware simulator is not on this machine ({GRBL_SIM})")
    subprocess.run(["bash", str(GRBL_SIM / "build.sh"), str(out)], check=True, capture_output=True,
                   timeout=120)
    return out / "grbl_sim.exe"


class Board:
    """The firmware on a pty, with its EEPROM in ``state``; :meth:`power_cycle` restarts it."""

    def __init__(self, exe, state):
        self.exe, self.state = exe, state
        self.bridge = None
        self.url = self.power_on()

    def power_on(self):
        port_file = self.state / "port"
        port_file.unlink(missing_ok=True)
        self.bridge = subprocess.Popen(
            [sys.executable, str(GRBL_SIM / "grbl_pty.py"), str(self.exe), "--dir", str(self.state),
             "--port-file", str(port_file)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 10
        while not (port_file.exists() and port_file.read_text().strip()):
            assert time.monotonic() < deadline, "grbl-sim did not start"
            time.sleep(0.05)
        self.url = f"serial://{port_file.read_text().strip()}"
        return self.url

    def firmware_pid(self):
        out = subprocess.run(["pgrep", "-P", str(self.bridge.pid)], capture_output=True, text=True)
        return int(out.stdout.split()[0])

    def power_off(self):
        self.bridge.send_signal(signal.SIGTERM)
        try:
            self.bridge.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.bridge.kill()
            self.bridge.wait()

    def power_cycle(self):
        self.power_off()
        return self.power_on()


class SteppedBoard:
    """The firmware with its step log (``-r 0.05 -s FILE``), bridged to a pty by a thread here.

    :meth:`position_mm` is the carriage's last logged machine position: what the motors did,
    whatever the driver on the serial line believes.
    """

    def __init__(self, exe, state: Path):
        state.mkdir(parents=True, exist_ok=True)
        self.steps = state / "steps.log"
        firmware_master, firmware_slave = pty.openpty()
        self.client_master, client_slave = pty.openpty()
        for fd in (firmware_slave, client_slave):
            tty.setraw(fd)
        self.proc = subprocess.Popen([str(exe), "-n", "-r", "0.05", "-s", str(self.steps), "-b",
                                      os.devnull], stdin=firmware_slave, stdout=firmware_slave,
                                     stderr=subprocess.DEVNULL, cwd=state, close_fds=True)
        os.close(firmware_slave)
        self.firmware_master = firmware_master
        self.url = f"serial://{os.ttyname(client_slave)}"
        self._client_slave = client_slave  # held open, so the pty survives between clients
        self._running = True
        self._relay = threading.Thread(target=self._pump, daemon=True)
        self._relay.start()

    def _pump(self):
        pairs = ((self.client_master, self.firmware_master), (self.firmware_master, self.client_master))
        while self._running:
            ready, _, _ = select.select([self.client_master, self.firmware_master], [], [], 0.1)
            for src, dst in pairs:
                if src in ready:
                    try:
                        data = os.read(src, 4096)
                        if data:
                            os.write(dst, data)
                    except OSError:
                        pass

    def position_mm(self) -> tuple[float, float]:
        """The last (x, y) machine position [mm] in the step log; (0, 0) before any motion."""
        last = (0.0, 0.0)
        for line in self.steps.read_text().splitlines() if self.steps.exists() else []:
            parts = line.replace(",", " ").split()
            if len(parts) >= 3 and not line.startswith("#"):
                last = (int(parts[1]) / STEPS_PER_MM, int(parts[2]) / STEPS_PER_MM)
        return last

    def power_off(self):
        try:
            os.write(self.firmware_master, b"\x06")  # grbl-sim's clean exit
            self.proc.wait(timeout=2)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.kill()
            self.proc.wait()
        self._running = False
        self._relay.join(timeout=2)
        for fd in (self.firmware_master, self.client_master, self._client_slave):
            os.close(fd)
