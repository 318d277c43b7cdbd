"""Fan-out on a real local Ray head: the same results as the local process pool."""

import importlib.util
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from rlsar.cli import main

SMALL_WORLDS = Path(__file__).resolve().parent / "small_worlds.toml"  # cheap training worlds


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ray_head(tmp_path_factory):
    """A local head on loopback only, with token authentication; the test holds the token.

    Ray turns ``--node-ip-address=127.0.0.1`` into the machine's outside address unless
    ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` says this is a one-machine cluster; with both, every
    Ray port listens on 127.0.0.1. The head runs in the foreground (``--block``) in a session of
    its own, so the teardown stops exactly the processes it started, never anyone else's Ray.
    """
    if importlib.util.find_spec("ray") is None:
        pytest.skip("ray is not installed (the rlsar[ray] extra)")
    # Ray reads the variable when it is imported: this process's driver must see it first
    assert "ray" not in sys.modules, "ray was imported before its loopback setting"
    ray_cli = shutil.which("ray") or str(Path(sys.executable).with_name("ray"))
    port = _free_port()
    temp = tmp_path_factory.mktemp("ray")
    pinned = {"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(32),
              "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}
    env = {**os.environ, **pinned}
    head = subprocess.Popen([ray_cli, "start", "--head", "--block", f"--port={port}",
                             "--node-ip-address=127.0.0.1", "--num-cpus=2",
                             "--include-dashboard=false", "--disable-usage-stats",
                             f"--temp-dir={temp}"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=env, start_new_session=True)
    said = []
    for line in head.stdout:  # until it says it is up (or ends)
        said.append(line.strip())
        if "Ray runtime started" in line:
            break
    if head.poll() is not None:
        pytest.skip(f"a local Ray head did not start: {said[-1:]}")
    drain = threading.Thread(target=head.stdout.read, daemon=True)  # never blocks on a full pipe
    drain.start()
    saved = {k: os.environ.get(k) for k in pinned}
    os.environ.update(pinned)
    yield f"127.0.0.1:{port}"
    import ray

    ray.shutdown()
    os.killpg(head.pid, signal.SIGTERM)  # the head's own session: its raylet, GCS and workers
    try:  # a head that takes longer (30 s here, waiting on its workers) is killed: it is ours
        head.wait(timeout=8)
    except subprocess.TimeoutExpired:
        os.killpg(head.pid, signal.SIGKILL)
        head.wait()
    drain.join(timeout=10)
    head.stdout.close()
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


def test_the_ray_head_listens_on_loopback_only(ray_head):
    psutil = pytest.importorskip("psutil")  # Ray's own dependency
    port = int(ray_head.rsplit(":", 1)[1])
    listening = [c.laddr for c in psutil.net_connections("inet") if c.status == psutil.CONN_LISTEN]
    gcs = [a for a in listening if a.port == port]
    assert gcs and all(a.ip in ("127.0.0.1", "::ffff:127.0.0.1") for a in gcs), gcs


def _rounds(folder):
    data = json.loads((folder / "results.json").read_text())
    return sorted(data["results"], key=lambda r: (r["planner"], r["round"]))


@pytest.mark.slow  # a Ray head takes seconds to start
def test_evaluate_through_ray_gives_the_local_results(ray_head, tmp_path):
    args = ["evaluate", "--scene", "random", "--planners", "greedy,spiral", "--rounds", "2",
            "--max-steps", "2", "--config", "realistic"]
    assert main([*args, "--workers", "2", "--out", str(tmp_path / "local")]) == 0
    assert main([*args, "--ray", ray_head, "--out", str(tmp_path / "ray")]) == 0
    local, remote = _rounds(tmp_path / "local"), _rounds(tmp_path / "ray")
    assert len(local) == 4 and local == remote


def test_an_address_without_a_cluster_is_one_line(tmp_path):
    pytest.importorskip("ray")
    done = subprocess.run([sys.executable, "-m", "rlsar.cli", "evaluate", "--scene", "store",
                           "--planners", "spiral", "--rounds", "1", "--max-steps", "1",
                           "--ray", f"127.0.0.1:{_free_port()}", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("rlsar: error: --ray 127.0.0.1:") and "no Ray cluster there" in last


@pytest.mark.slow  # two tiny trainings on the cluster
def test_train_seeds_through_ray_gives_the_local_pick(ray_head, tmp_path):
    import shutil

    from rlsar.planning.ppo import SHIPPED_POLICY

    start = tmp_path / "v1.zip"  # a warm start travels to the tasks as bytes, not as a path
    shutil.copy(SHIPPED_POLICY, start)
    args = ["train", "--seeds", "2", "--timesteps", "128", "--envs", "1", "--scene-pool", "2",
            "--max-steps", "2", "--held-out-rounds", "2", "--config", str(SMALL_WORLDS),
            "--init-from", str(start)]
    assert main([*args, "--out", str(tmp_path / "local")]) == 0
    assert main([*args, "--ray", ray_head, "--out", str(tmp_path / "ray")]) == 0
    local = json.loads((tmp_path / "local" / "policy.json").read_text())
    remote = json.loads((tmp_path / "ray" / "policy.json").read_text())
    assert remote["selection"] == local["selection"]
    assert remote["init_from"] == local["init_from"] == "v1.zip"
    for seed in (0, 1):
        assert (tmp_path / "ray" / f"seed-{seed}" / "policy.zip").stat().st_size > 10_000


@pytest.mark.slow  # two tiny imitations, one of them on the cluster
def test_imitation_through_ray_gives_the_local_data_and_policy(ray_head, tmp_path):
    import numpy as np
    import torch

    from rlsar.config import load_settings
    from rlsar.planning.imitation import imitate

    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    settings = load_settings(str(SMALL_WORLDS))
    kwargs = {"expert": "greedy", "settings": settings, "rounds": 2, "episodes": 2, "max_steps": 2}
    local = imitate(tmp_path / "local", workers=2, **kwargs)
    remote = imitate(tmp_path / "ray", ray_address=ray_head, **kwargs)
    for key in ("obs", "actions", "returns"):
        np.testing.assert_array_equal(np.load(tmp_path / "local" / "imitation.npz")[key],
                                      np.load(tmp_path / "ray" / "imitation.npz")[key])
    a, b = (PPO.load(p, device="cpu").policy.state_dict() for p in (local, remote))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.slow  # a Ray head takes seconds to start
def test_simulate_fanned_out_over_ray_actors_gives_the_one_process_episode(ray_head, tmp_path):
    args = ["simulate", "--scene", "store", "--planner", "greedy", "--max-steps", "1",
            "--config", "realistic", "--no-db", "--quiet"]
    assert main([*args, "--json", str(tmp_path / "one.json")]) == 0
    assert main([*args, "--fan-out", "2", "--ray", ray_head, "--json", str(tmp_path / "ray.json")]) == 0
    one, ray = (json.loads((tmp_path / f"{n}.json").read_text()) for n in ("one", "ray"))
    assert one["tags"] == ray["tags"] and one["total_distance_m"] == ray["total_distance_m"]
