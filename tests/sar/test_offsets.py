"""Channel offsets fitted from a session's own reads (``[sar] combine = "coherent"``)."""

import numpy as np
import pytest

from rlsar.config import load_settings
from rlsar.paths import tau_init
from rlsar.sar.localizer import Localizer
from rlsar.sar.offsets import MIN_ALIGNMENT, fit_offsets
from rlsar.sim.radio import FCC_CHANNELS_HZ
from rlsar.sim.scanner import SimScanner
from rlsar.sim.scene import random_scene, settings_for_scene


def test_the_fit_recovers_channel_offsets_from_sums_with_a_phase_per_tag():
    rng = np.random.default_rng(4)
    theta_c = rng.uniform(-np.pi, np.pi, 20)
    theta_m = rng.uniform(-np.pi, np.pi, 6)
    phasors = {f"T{m}": {(1, c): rng.uniform(5, 50) * np.exp(-1j * (theta_m[m] + theta_c[c]
                                                                      + rng.normal(0, 0.05)))
                         for c in range(20) if rng.random() < 0.8}
               for m in range(6)}
    table = fit_offsets(phasors)
    assert table.usable and table.alignment > 0.99
    fitted = np.array([np.angle(table.rotation[(1, c)]) for c in range(20)])
    error = np.angle(np.exp(1j * (fitted - (theta_c - theta_c[0]))))
    assert np.abs(error).max() < 0.1


def test_too_few_tags_give_no_table():
    phasors = {"A": {(1, 915250): 3 + 1j, (1, 915750): 1 - 2j}, "B": {(1, 915250): 1j}}
    assert not fit_offsets(phasors).usable


def test_offsets_that_do_not_hold_across_tags_are_refused():
    rng = np.random.default_rng(5)  # every tag with its own phases: no shared table exists
    phasors = {f"T{m}": {(1, c): np.exp(1j * rng.uniform(-np.pi, np.pi)) for c in range(30)}
               for m in range(8)}
    table = fit_offsets(phasors)
    assert table.alignment < MIN_ALIGNMENT and not table.usable


@pytest.mark.parametrize("index", [0, 1])
def test_coherent_mode_fits_the_simulated_reader_after_tau_init(index):
    scene = random_scene(15, rng=np.random.default_rng([0xDE7E, index]))
    settings = settings_for_scene(load_settings("realistic"), scene).replace(
        "sar", combine="coherent")
    scanner = SimScanner(scene, settings, rng=np.random.default_rng(index))
    localizer = Localizer(settings, scene.epcs)
    estimates = localizer.update(scanner.scan(tau_init(settings.track)))
    table = localizer.offsets
    assert table.usable and len(table.rotation) == 50
    assert {e.combine for e in estimates} == {"coherent"}
    # the π-ambiguous reader's phases are doubled, so are the offsets compared
    true = {round(f / 1e3): 2 * o for f, o in zip(FCC_CHANNELS_HZ, scanner._channel_offset,
                                                  strict=True)}
    diff = np.array([np.angle(u) - true[key[1]] for key, u in sorted(table.rotation.items())])
    diff = np.angle(np.exp(1j * (diff - np.angle(np.mean(np.exp(1j * diff))))))
    assert np.sqrt(np.mean(diff**2)) < 0.05, diff
    truth = {t.epc: (t.x, t.y, t.z) for t in scene.tags}
    errors = [np.linalg.norm(np.subtract(e.position, truth[e.epc])) for e in estimates]
    assert np.median(errors) < 0.08


def test_a_calibrated_table_from_the_config_sums_a_lone_tag_coherently():
    """One tag cannot fit a table (three are needed); ``[reader] channel_offsets_rad`` gives it."""
    scene = random_scene(1, rng=np.random.default_rng([0xDE7E, 3]), hidden_share=0.0)
    settings = settings_for_scene(load_settings("realistic"), scene).replace(
        "sar", combine="coherent")
    scanner = SimScanner(scene, settings, rng=np.random.default_rng(3))
    log = scanner.scan(tau_init(settings.track))
    (alone,) = Localizer(settings, scene.epcs).update(log)
    assert alone.combine == "channels"  # no table could be fitted from one tag
    khz = tuple(float(round(f / 1e3)) for f in FCC_CHANNELS_HZ)
    given = settings.replace("reader", channels_khz=khz,
                             channel_offsets_rad=tuple(float(o) for o in scanner._channel_offset))
    (calibrated,) = Localizer(given, scene.epcs).update(log)
    assert calibrated.combine == "coherent"
    wrong = settings.replace("reader", channels_khz=khz, channel_offsets_rad=tuple(
        float(v) for v in np.random.default_rng(1).uniform(-np.pi, np.pi, khz.__len__())))
    (scrambled,) = Localizer(wrong, scene.epcs).update(log)
    assert calibrated.coherence > 0.8 > scrambled.coherence  # the right table lines the channels up
    tag = scene.tags[0]
    assert np.linalg.norm(np.subtract(calibrated.position, (tag.x, tag.y, tag.z))) < 0.1


@pytest.mark.slow  # two realistic sessions
def test_a_coherent_session_localizes_reports_its_mode_and_repeats_bit_for_bit():
    from rlsar.experiments.episode import run_episode
    from rlsar.sim.scene import evaluation_scenes

    scene = evaluation_scenes(1, 777)[0]
    settings = load_settings("realistic").replace("sar", combine="coherent")
    first = run_episode(scene, settings, "greedy", 5, max_steps=4).to_json()
    again = run_episode(scene, settings, "greedy", 5, max_steps=4).to_json()
    assert first == again
    converged = [t for t in first["tags"] if t["converged"]]
    assert len(converged) >= 10 and {t["combine"] for t in converged} == {"coherent"}
    assert np.mean([t["error_m"] for t in converged]) < 0.1
