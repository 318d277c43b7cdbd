"""Fan-out on a real local Ray head: the same results as the local process pool."""

import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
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
    """A local head with token authentication, as a cluster should run; the test holds the token."""
    pytest.importorskip("ray")
    ray_cli = shutil.which("ray") or str(Path(sys.executable).with_name("ray"))
    port = _free_port()
    temp = tmp_path_factory.mktemp("ray")
    auth = {"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(32)}
    env = {**os.environ, **auth}
    start = subprocess.run([ray_cli, "start", "--head", f"--port={port}", "--num-cpus=2",
                            "--include-dashboard=false", "--disable-usage-stats",
                            f"--temp-dir={temp}"], capture_output=True, text=True, timeout=180, env=env)
    if start.returncode != 0:
        pytest.skip(f"a local Ray head did not start: {start.stderr.strip().splitlines()[-1:]}")
    saved = {k: os.environ.get(k) for k in auth}
    os.environ.update(auth)
    yield f"127.0.0.1:{port}"
    import ray

    ray.shutdown()
    subprocess.run([ray_cli, "stop", "--force"], capture_output=True, timeout=120, env=env)
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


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
