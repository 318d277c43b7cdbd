import math

import numpy as np
import pytest

from rlsar.config import Settings
from rlsar.records import Feedback, Reads
from rlsar.sar.preprocess import (
    fold_phase,
    gap_cluster_starts,
    prepare,
    synchronise,
    unwrap_segments,
)


def test_unwrap_restores_a_ramp_with_pi_jumps():
    ramp = np.linspace(0.0, 6 * math.pi, 400)
    wrapped = np.mod(ramp, math.pi)
    out = unwrap_segments(wrapped, np.array([0]), math.pi)
    np.testing.assert_allclose(out - out[0], ramp - ramp[0], atol=1e-12)
    falling = np.mod(-ramp, math.pi)
    out = unwrap_segments(falling, np.array([0]), math.pi)
    np.testing.assert_allclose(out - out[0], -ramp, atol=1e-12)


def test_unwrap_restarts_in_each_segment_and_handles_2pi():
    ramp = np.linspace(0.0, 5 * math.pi, 300)
    both = np.concatenate([np.mod(ramp, 2 * math.pi), np.mod(ramp + 1.0, 2 * math.pi)])
    out = unwrap_segments(both, np.array([0, 300]), 2 * math.pi)
    np.testing.assert_allclose(out[:300], ramp, atol=1e-12)
    np.testing.assert_allclose(out[300:], ramp + 1.0, atol=1e-12)


def test_gap_filter_splits_where_it_should():
    lam8 = 0.3276 / 8
    x = np.array([0.0, 0.01, 0.02, 0.02 + lam8 * 1.01, 0.07, 0.08])
    xy = np.column_stack([x, np.zeros_like(x)])
    change = np.array([True, False, False, False, False, True])
    starts = gap_cluster_starts(xy, change, np.full(6, lam8))
    assert starts.tolist() == [0, 3, 5]


def test_synchronise_interpolates_and_drops_outside_span():
    fb = Feedback.from_columns([10.0, 11.0, 12.0], [0.0, 1.0, 1.0], [0.0, 0.0, 2.0])
    xy, placed = synchronise(np.array([9.0, 10.5, 11.25, 12.0, 12.5]), fb)
    assert placed.tolist() == [False, True, True, True, False]
    np.testing.assert_allclose(xy, [[0.5, 0.0], [1.0, 0.5], [1.0, 2.0]])


def test_fold_removes_pi_flips():
    phase = np.array([0.3, 0.3 + math.pi, 2.0 + math.pi])
    np.testing.assert_allclose(fold_phase(phase, math.pi), [0.3, 0.3, 2.0])


def test_prepare_drops_small_clusters_and_counts_unplaced():
    n = 12
    t = np.arange(n, dtype=float)
    # two runs of 6 reads on one channel, 1 m apart: 2 clusters; reads at t=11 fall outside.
    x = np.array([0.0] * 6 + [1.0] * 6) + 0.001 * np.arange(n)
    fb = Feedback.from_columns(t[:-1], x[:-1], np.zeros(n - 1))
    reads = Reads.from_columns(t, ["A"] * 8 + ["B"] * 4, np.full(n, -50.0),
                               np.full(n, 1.0), np.full(n, 915e6))
    out = prepare(reads, fb, Settings())
    assert out.unplaced_reads == 1
    assert out.reads_per_tag == {"A": 8, "B": 3}
    assert out.groups["A"].sizes.tolist() == [6, 2]  # split at the 1 m gap
    assert out.groups["B"].sizes.tolist() == [3]
    only_b = prepare(reads, fb, Settings(), targets=["B", "C"])
    assert only_b.reads_per_tag == {"B": 3} and set(only_b.groups) == {"B"}
    # the last read of each key is the tail a later scan may continue
    assert out.tails[("A", 1, 915000)].xy == pytest.approx((1.007, 0.0))


def test_a_later_scan_continues_the_open_cluster_and_unwraps_onward():
    t = np.arange(20, dtype=float)
    x = 0.002 * np.arange(20)
    ramp = 40.0 * x  # rad, grows past pi
    fb = Feedback.from_columns(t, x, np.zeros(20))
    reads = Reads.from_columns(t, ["A"] * 20, np.full(20, -50.0), np.mod(ramp, math.pi),
                               np.full(20, 915e6))
    first = prepare(reads.take(np.arange(10)), fb, Settings())
    second = prepare(reads.take(np.arange(10, 20)), fb, Settings(), tails=first.tails)
    assert second.groups["A"].continues.tolist() == [True]
    joined = np.concatenate([first.groups["A"].phase_rad, second.groups["A"].phase_rad])
    np.testing.assert_allclose(np.diff(joined), np.diff(ramp), atol=1e-12)
    far = Reads.from_columns([30.0], ["A"], [-50.0], [0.1], [915e6])
    fb_far = Feedback.from_columns([29.0, 31.0], [1.0, 1.0], [1.0, 1.0])
    assert not prepare(far, fb_far, Settings(), tails=first.tails).groups["A"].continues[0]


def test_unwrap_does_not_slip_under_the_thesis_noise():
    rng = np.random.default_rng(0)
    n = 20000
    k = 4 * math.pi / 0.3276
    r = 2.0 + 0.0017 * np.arange(n) * 0.1  # slow range change, as a passing antenna
    noisy = k * (r + rng.uniform(-0.015, 0.015, n)) + rng.normal(0, 0.087, n)
    out = unwrap_segments(np.mod(noisy, math.pi), np.array([0]), math.pi)
    residual = (out - out[0]) - (noisy - noisy[0])
    assert np.all(np.abs(residual) < 1e-9)  # no read is off by a multiple of pi


def test_factorize_equals_numpy_unique():
    from rlsar.sar.preprocess import factorize

    rng = np.random.default_rng(0)
    names = np.array(["E28011", "E2801", "30083", "E28011A", "A"])  # prefixes of each other
    text = names[rng.integers(0, names.size, 500)]
    for got, want in zip(factorize(text), np.unique(text, return_inverse=True), strict=True):
        np.testing.assert_array_equal(got, want)
