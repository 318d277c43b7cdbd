import math

import pytest

from rlsar.config import Settings, load_settings, settings_from_dict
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
        ("[convergence]\npatience = -1\n", "convergence.patience"),
        ("[sar]\nmin_cluster_reads = 2.5\n", "sar.min_cluster_reads"),
        ("[grid\n", "not valid TOML"),
        ("[sim]\nfeedback_hz = 1e9\n", "sim.feedback_hz"),
        ("[sar]\nrefine = true\nregion_coherence = [0.5]\nregion_sigmas = [1.0]\n",
         "sar.region_sigmas"),
        ("[sar]\nrefine = true\nregion_coherence = [0.7, 0.5]\nregion_sigmas = [1.0, 1.0, 1.0]\n",
         "sar.region_coherence"),
        ('extends = "thesis"\n[sar]\nregion_box = "lobes"\n', "sar.region_box"),
        ('extends = "thesis"\n[sar]\ncombine = "coherent"\n', "sar.combine"),
        ("[sar]\nrefine_candidates = 0\n", "sar.refine_candidates"),
        ("[sar]\nfloor_reflection = 0.9\n", "sar.floor_reflection"),
        ("[region]\nfloor_z = 0.5\n", "region.floor_z"),
        ("[reader]\nchannels_khz = [915250]\nchannel_offsets_rad = [0.1, 0.2]\n",
         "reader.channel_offsets_rad"),
        ("[track]\nspeed_mm_min = 5\n", "track.speed_mm_min: 5 mm/min is below track.min_speed_mm_min"),
        ("[track]\nmin_speed_mm_min = 0.04\nspeed_mm_min = 0.05\n",
         "track.min_speed_mm_min: 0.04 mm/min is below grbl's slowest feed (1 mm/min)"),
        ("[track]\nstall_s = 0\n", "track.stall_s"),
        ("[grid]\ndx = 1e300\n", "grid.dx: 1e+300 is out of range (at most 1e+12 in size)"),
        (f"[grid]\ndx = {10**400}\n", "grid.dx: an integer of about 401 digits is out of range"),
        (f"[sar]\nrefine_factor = {10**400}\n", "sar.refine_factor: an integer of about 401 digits"),
        (f"[convergence]\npatience = {10**20}\n", "convergence.patience: an integer of about 21"),
        ("[grid]\ndx = " + "9" * 5000 + "\n", "not a usable configuration (a number too long"),
        ("[region]\nx = [0, 1e5]\n", "region.x: 100000 m is beyond ±10000 m"),
        ("[track]\nantenna_z = 2e4\n", "track.antenna_z: 20000 m is beyond"),
        ("[grid]\ndx = 2e4\n", "grid.dx: 20000 m is beyond ±10000 m"),
        ("[grid]\ndx = 1e-300\n", "5.7e+302 voxels: this configuration would need about 2.7e+299"),
        ("[track]\nhold_max_s = -1\n", "track.hold_max_s"),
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


@pytest.mark.parametrize(("table", "needle"), [
    ({"grid": {"dx": 0.001, "dy": 0.001, "dz": 0.001}}, "grid.dx, dy, dz"),
    ({"grid": {"dx": 1e-6}}, "grid.dx, dy, dz"),
    ({"track": {"speed_mm_min": 1.0, "min_speed_mm_min": 1.0}}, "track.speed_mm_min"),
    ({"sim": {"read_rate_hz": 1e9}}, "sim.read_rate_hz"),
    ({"sar": {"refine": True, "refine_factor": 100_000}}, "sar.refine_factor"),
])
def test_a_configuration_that_would_need_gigabytes_is_refused_before_allocating(table, needle):
    import resource
    import time

    start, before = time.perf_counter(), resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(ConfigError, match="more than sar.max_memory_mb") as err:
        settings_from_dict(table)
    assert needle in str(err.value).split(": this configuration")[0]  # the key comes first
    assert time.perf_counter() - start < 1.0  # refused at once, nothing allocated
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 100_000  # [KiB]


def test_the_memory_budget_is_a_setting():
    assert settings_from_dict({"grid": {"dx": 0.01, "dy": 0.01}, "sar": {"max_memory_mb": 100_000}})


@pytest.mark.parametrize(("table", "needle"), [
    ({"track": {"antenna_z": 0.5}}, "track.antenna_z: 0.5 m is not above the top of the region"),
    ({"track": {"antenna_z": 1.6}}, "track.antenna_z"),
    ({"region": {"x": [1.0, 1.0]}}, "region.x: [1.0, 1.0] has zero width"),
    ({"region": {"y": [0.5, 0.5]}}, "region.y"),
])
def test_geometry_that_cannot_localize_is_refused(table, needle):
    with pytest.raises(ConfigError) as err:
        settings_from_dict(table)
    assert str(err.value).startswith(needle)


def test_both_presets_give_up_after_four_idle_scans_and_the_thesis_never():
    assert load_settings("realistic").convergence.patience == 4  # docs/benchmarks.md, "Stopping"
    assert load_settings("calibrated").convergence.patience == 4
    assert load_settings("thesis").convergence.patience == 0  # the thesis flies to the step limit


def test_a_file_that_names_no_base_builds_on_the_default_every_command_uses(tmp_path):
    site = tmp_path / "site.toml"
    site.write_text('[site]\nstore = "store-7"\ntrack = "aisle-3"\n')
    settings = load_settings(site)
    calibrated = load_settings("calibrated")
    assert settings.site.store == "store-7"
    assert settings.replace("site", store="default", track="default") == calibrated
    thesis = tmp_path / "thesis.toml"
    thesis.write_text('extends = "thesis"\n[site]\nstore = "store-7"\n')
    assert load_settings(thesis).convergence == load_settings("thesis").convergence


def test_extends_follows_a_chain_of_files_relative_to_each(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "base.toml").write_text('extends = "realistic"\n[sim]\nread_rate_hz = 200\n')
    top = tmp_path / "top.toml"
    top.write_text('extends = "sub/base.toml"\n[convergence]\npatience = 3\n')
    settings = load_settings(top)
    assert settings.sim.preset == "realistic" and settings.sim.hopping
    assert settings.sim.read_rate_hz == 200.0 and settings.convergence.patience == 3


@pytest.mark.parametrize(("files", "needle"), [
    ({"a.toml": 'extends = "b.toml"\n', "b.toml": 'extends = "a.toml"\n'}, "extends itself"),
    ({"a.toml": "extends = 3\n"}, "extends must name a configuration"),
    ({"a.toml": 'extends = "realstic"\n'},
     "realstic: configuration file not found (built-in configurations: thesis, calibrated, "
     "realistic, rough)"),
    ({"a.toml": 'extends = "b.toml"\n', "b.toml": "[grid]\ndx = -1\n"}, "b.toml: grid.dx"),
])
def test_a_bad_chain_is_one_line_naming_the_file(tmp_path, files, needle):
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    with pytest.raises(ConfigError) as info:
        load_settings(tmp_path / "a.toml")
    assert needle in str(info.value) and "\n" not in str(info.value), str(info.value)


def test_config_show_prints_every_value_with_where_it_came_from(tmp_path, capsys):
    from rlsar.cli import main

    site = tmp_path / "site.toml"
    site.write_text('[site]\nstore = "store-7"\n')
    assert main(["config", "show", "--config", str(site)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"# {site}: thesis -> calibrated -> {site}")
    assert f'store = "store-7"  # {site}' in out
    assert "dop = 0.1  # calibrated" in out and "antenna_z = 2.4  # default" in out
    assert main(["config", "show", "--config", "realistic"]) == 0
    assert "hopping = true  # realistic (its preset)" in capsys.readouterr().out


def test_the_store_time_zone_is_an_iana_name_or_empty(tmp_path):
    site = tmp_path / "site.toml"
    site.write_text('[site]\ntimezone = "Asia/Tokyo"\n')
    assert load_settings(site).site.timezone == "Asia/Tokyo"
    site.write_text('[site]\ntimezone = "Mars/Olympus"\n')
    with pytest.raises(ConfigError, match=r"site.timezone: 'Mars/Olympus' is not a time zone"):
        load_settings(site)
    assert load_settings(None).site.timezone == ""


@pytest.mark.parametrize("name", ["thesis", "calibrated", "realistic", "rough"])
def test_settings_written_as_toml_read_back_the_same_over_any_base(tmp_path, name):
    """A recording's settings.toml: every key, so it reproduces the settings whatever it lies over."""
    from rlsar.config.loading import settings_to_toml

    settings = load_settings(name)
    path = tmp_path / "settings.toml"
    path.write_text(settings_to_toml(settings, ("a comment",)))
    for base in ("thesis", "calibrated", "realistic", "rough"):
        assert load_settings(str(path), base=base) == settings, base


def test_an_unbounded_read_range_may_be_written_as_inf_and_other_keys_may_not(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('extends = "realistic"\n[sar]\nread_range_m = inf\n')
    assert load_settings(str(path)).sar.read_range_m == float("inf")
    path.write_text("[grid]\ndx = inf\n")
    with pytest.raises(ConfigError, match="grid.dx: must be finite"):
        load_settings(str(path))
