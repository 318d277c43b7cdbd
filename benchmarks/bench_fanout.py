"""A session's localization in one process, over 2 local workers and over 2 Ray actors.

    python benchmarks/bench_fanout.py [TAGS] [TRACK] [STEPS]      # default 400 6x2 3

The realistic preset, greedy, scene seed 7. The time is the localizer's own
(``update``, summed over τ_init and the steps) and the whole episode's; the
estimates of each fan-out are compared with one process's, to the bit. The Ray
cluster is a local head on loopback with two CPUs, started here and stopped by
its process group.
"""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")  # loopback, before ray loads
os.environ.setdefault("RAY_AUTH_MODE", "token")  # the head and this driver share a new token
os.environ.setdefault("RAY_AUTH_TOKEN", secrets.token_hex(32))


def run(n_tags: int, length: float, width: float, steps: int, fan_out: int,
        ray_address: str | None) -> tuple[float, float, list[str]]:
    from rlsar.config import load_settings
    from rlsar.experiments.episode import run_episode
    from rlsar.sim.scene import evaluation_scenes

    scene = evaluation_scenes(1, 7, n_tags, track_x=length, track_y=width)[0]
    spent = [0.0]

    def hook(session) -> None:
        update = session.localizer.update

        def timed(log):
            t = time.perf_counter()
            try:
                return update(log)
            finally:
                spent[0] += time.perf_counter() - t
        session.localizer.update = timed

    started = time.perf_counter()
    ep = run_episode(scene, load_settings("realistic"), "greedy", 7, max_steps=steps,
                     keep_events=False, session_hook=hook, fan_out=fan_out,
                     ray_address=ray_address)
    return spent[0], time.perf_counter() - started, [repr(e) for e in ep.result.estimates]


def _ray_head() -> tuple[subprocess.Popen, str]:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ray_cli = shutil.which("ray") or str(Path(sys.executable).with_name("ray"))
    head = subprocess.Popen([ray_cli, "start", "--head", "--block", f"--port={port}",
                             "--node-ip-address=127.0.0.1", "--num-cpus=2",
                             "--include-dashboard=false", "--disable-usage-stats",
                             f"--temp-dir={tempfile.mkdtemp(prefix='ray-')}"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    said = []
    for line in head.stdout:
        said.append(line.rstrip())
        if "Ray runtime started" in line:
            break
    if head.poll() is not None:
        raise SystemExit("bench_fanout: the local Ray head did not start:\n" + "\n".join(said[-5:]))
    return head, f"127.0.0.1:{port}"


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 400
    length, width = (float(v) for v in (sys.argv[2] if len(sys.argv) > 2 else "6x2").split("x"))
    steps = int(sys.argv[3]) if len(sys.argv) > 3 else 3
    print(f"{n} tags on {length:g} x {width:g} m, realistic, greedy, τ_init and {steps} steps\n")
    print("| localization | update [s] | episode [s] | update speed-up | estimates |")
    print("|---|---|---|---|---|")
    base, base_wall, reference = run(n, length, width, steps, 1, None)
    print(f"| one process | {base:.1f} | {base_wall:.1f} | 1.00× | – |", flush=True)
    spent, wall, got = run(n, length, width, steps, 2, None)
    print(f"| 2 local workers | {spent:.1f} | {wall:.1f} | {base / spent:.2f}× "
          f"| {'identical' if got == reference else 'DIFFER'} |", flush=True)
    head, address = _ray_head()
    try:
        spent, wall, got = run(n, length, width, steps, 2, address)
        print(f"| 2 Ray actors (local head) | {spent:.1f} | {wall:.1f} | {base / spent:.2f}× "
              f"| {'identical' if got == reference else 'DIFFER'} |", flush=True)
    finally:
        os.killpg(head.pid, signal.SIGTERM)
        head.wait(timeout=60)


if __name__ == "__main__":
    main()
