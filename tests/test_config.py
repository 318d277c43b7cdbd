import math

import pytest

from rlsar.config import Settings, load_settings
from rlsar.errors import ConfigError


def test_defaults_are_the_thesis_values():
    s = load_settings(None)
    assert s.track.x == (0.0, 3.0) and s.track.y == (0.0, 2.0) and s.track.antenna_z == 2.4
    assert (s.grid.dx, s.grid.dy, s.grid.dz) == (0.1, 0.1, 0.2)
    assert s.region.z == (0.0, 1.6)
    assert (s.convergence.cx, s.convergence.cy, s.convergence.cz, s.convergence.dop) == (
        0.3, 0.3, 0.6, 0.008)
    assert s.radio.phase_range == "pi" and s.sar.combine == "clusters"
    assert s.sar.interval_ratio == pytest.approx(10 ** (-0.75 / 20))
    assert s.radio.wavelength_m == pytest.approx(0.32764, abs=1e-4)


def test_partial_file_keeps_other_defaults(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text('[grid]\ndx = 0.05\n[sar]\ncombine = "channels"\ninterval_scale = "power"\n')
    s = load_settings(p)
    assert s.grid.dx == 0.05 and s.grid.dy == 0.1
    assert s.sar.combine == "channels"
    assert s.sar.interval_ratio == pytest.approx(10 ** (-0.075))


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[grid]\ndxx = 0.1\n", "grid.dxx"),
        ("[gird]\ndx = 0.1\n", "[gird]"),
        ("[grid]\ndx = -0.1\n", "grid.dx"),
        ('[grid]\ndx = "a"\n', "grid.dx"),
        ("[track]\nx = [3.0, 0.0]\n", "track.x"),
        ("[track]\nx = [1.0]\n", "track.x"),
        ('[radio]\nphase_range = "3pi"\n', "radio.phase_range"),
        ('[sar]\ncombine = "all"\n', "sar.combine"),
        ("[sar]\nrefine = 1\n", "sar.refine"),
        ("[convergence]\ndop = 0\n", "convergence.dop"),
        ("[sar]\nmin_cluster_reads = 2.5\n", "sar.min_cluster_reads"),
        ("[grid\n", "not valid TOML"),
    ],
)
def test_bad_keys_name_the_key(tmp_path, text, needle):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_settings(p)
    message = str(info.value)
    assert needle in message and str(p) in message and "\n" not in message


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_settings(tmp_path / "none.toml")


def test_replace_validates():
    s = Settings().replace("sar", max_gap_wavelengths=math.inf)
    assert s.sar.max_gap_wavelengths == math.inf
    with pytest.raises(ConfigError, match="grid.dz"):
        Settings().replace("grid", dz=0.0)
