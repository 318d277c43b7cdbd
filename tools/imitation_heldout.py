"""How well a network predicts the expert's setpoint on states it was not fitted on.

    python tools/imitation_heldout.py IMITATION.npz [TRACK_X TRACK_Y]

Takes the labelled states of an imitation (``OUT/imitation/imitation.npz``
of ``rlsar train --imitate``), fits on the first 80 % of them with their
mirror images and tests on the last 20 % (the last DAgger round's states,
the ones the policy led itself into). Two 64 × 64 networks: a regression
of the setpoint (what the policy's Gaussian mean does) and a classifier
over a 13 × 9 grid of setpoints (a choice among candidates). Prints, for
each, the held-out miss in metres on a TRACK_X × TRACK_Y track (default
3 × 2 m) and the share within 0.25 m.
"""

from __future__ import annotations

import sys

import numpy as np
import torch
from torch import nn

from rlsar.planning.imitation import with_mirrors

GRID = (13, 9)  # setpoints of the classifier across x and y
EPOCHS = 60
HELD_OUT = 0.2


def _cells(actions: np.ndarray) -> np.ndarray:
    gx, gy = GRID
    ix = np.clip(np.round((actions[:, 0] + 1) / 2 * (gx - 1)), 0, gx - 1).astype(int)
    iy = np.clip(np.round((actions[:, 1] + 1) / 2 * (gy - 1)), 0, gy - 1).astype(int)
    return ix * gy + iy


def _centres(cells: np.ndarray) -> np.ndarray:
    gx, gy = GRID
    return np.stack([cells // gy / (gx - 1) * 2 - 1, cells % gy / (gy - 1) * 2 - 1], axis=1)


def main() -> None:
    data = np.load(sys.argv[1])
    half = np.array([float(sys.argv[2]) / 2, float(sys.argv[3]) / 2]) if len(sys.argv) > 3 \
        else np.array([1.5, 1.0])
    torch.manual_seed(0)
    torch.set_num_threads(1)
    obs, actions, returns = data["obs"], data["actions"], data["returns"]
    cut = int(len(obs) * (1 - HELD_OUT))
    fit_obs, fit_actions, _ = with_mirrors(obs[:cut], actions[:cut], returns[:cut])
    test_obs, test_actions = torch.as_tensor(obs[cut:]), actions[cut:]
    x = torch.as_tensor(fit_obs)
    for kind, outputs in (("regression", 2), ("classifier", GRID[0] * GRID[1])):
        net = nn.Sequential(nn.Linear(obs.shape[1], 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh(),
                            nn.Linear(64, outputs))
        optimiser = torch.optim.Adam(net.parameters(), 1e-3)
        y = torch.as_tensor(fit_actions) if kind == "regression" else \
            torch.as_tensor(_cells(fit_actions))
        for _ in range(EPOCHS):
            order = torch.randperm(len(x))
            for start in range(0, len(x), 256):
                i = order[start:start + 256]
                out = net(x[i])
                loss = ((out - y[i]) ** 2).mean() if kind == "regression" else \
                    nn.functional.cross_entropy(out, y[i])
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
        with torch.no_grad():
            out = net(test_obs).numpy()
        predicted = np.clip(out, -1, 1) if kind == "regression" else _centres(out.argmax(axis=1))
        miss = np.hypot(*((predicted - test_actions) * half).T)
        print(f"{kind}: {len(test_actions)} held-out states, miss median {np.median(miss):.2f} m, "
              f"90th percentile {np.percentile(miss, 90):.2f} m, within 0.25 m {np.mean(miss < 0.25):.1%}")


if __name__ == "__main__":
    main()
