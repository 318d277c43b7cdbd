"""Simulation commands: one episode, the evaluation, the demo."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import click

from rlsar.cli.common import (
    SessionOutputs,
    abort_reason,
    cli,
    echo_progress,
    fan_out_options,
    max_steps_option,
    output_file,
    output_folder,
    output_options,
)
from rlsar.config import load_settings
from rlsar.config.training import DEFAULT_SCENE_POOL
from rlsar.planner import PLANNER_HELP
from rlsar.records import write_json


@cli.command()
@click.option("--scene", "scene_path", required=True,
              help="scene.json, or a built-in scene name (store)")
@click.option("--planner", default="ppo", show_default=True,
              help=f"planner: {PLANNER_HELP}")
@click.option("--seed", default=0, show_default=True, type=int, help="random seed")
@max_steps_option()
@click.option("--record", type=click.Path(path_type=Path), callback=output_folder,
              help="folder for measurements, feedback, trajectory and scene files")
@click.option("--config", "config_path", default="calibrated", show_default=True,
              help="TOML settings, or a built-in name (calibrated, realistic, thesis)")
@click.option("--json", "json_out", required=True, callback=output_file,
              help="output JSON path, or - for stdout")
@click.option("--quiet", is_flag=True, help="no progress lines")
@fan_out_options
@output_options
def simulate(scene_path: str, planner: str, seed: int, max_steps: int, record: Path | None,
             config_path: str, json_out: str, quiet: bool, fan_out: int, ray_address: str | None,
             twin_path: Path | None, twin_live: bool, cloud_path: Path | None, camera: bool,
             no_db: bool, db_path: str | None) -> None:
    """One closed-loop localization episode in the simulator (thesis §4.2)."""
    from rlsar.experiments.episode import run_episode
    from rlsar.planning.registry import make_planner
    from rlsar.sim.scene import check_scene_in_region, load_scene, settings_for_scene

    settings = load_settings(config_path)
    scene = load_scene(scene_path)
    make_planner(planner)  # an unknown name fails before anything runs
    scene_settings = settings_for_scene(settings, scene)
    check_scene_in_region(scene, scene_settings, str(scene_path))
    outputs = SessionOutputs(scene_settings, scene, twin_path=twin_path, twin_live=twin_live,
                       db_path=db_path, no_db=no_db, command="simulate", planner=planner,
                       source=str(scene_path), cloud_path=cloud_path, camera=camera)
    listeners = ([] if quiet else [echo_progress]) + outputs.listeners
    try:
        episode = run_episode(scene, settings, planner, seed, max_steps=max_steps,
                              listeners=listeners, record=record, fan_out=fan_out,
                              ray_address=ray_address)
    except BaseException as exc:  # Ctrl-C or a fault: the run is recorded as ended early, with why
        outputs.finish([], aborted=abort_reason(exc))
        raise
    moved = outputs.finish(episode.result.estimates, episode.result.distance_m,
                           episode.result.all_converged)
    if moved and not quiet:
        click.echo(f"moved since the last run: {', '.join(moved)}", err=True)
    data = episode.to_json()
    data.update(outputs.extras())
    write_json(data, json_out)


@cli.command()
@click.option("--scene", "scene_path", default="store", show_default=True,
              help="scene.json, a built-in scene name (store), or random: "
                   "a new random 15-tag scene per round")
@click.option("--tags", "n_tags", type=click.IntRange(min=1),
              help="tags of each random scene (with --scene random; default 15)")
@click.option("--track-size", help="LENGTHxWIDTH [m] of each random scene's track (with --scene "
                                   "random; default 3x2, the thesis' track), e.g. 6x2")
@click.option("--planners", default="random,spiral", show_default=True,
              help=f"comma-separated planners: {PLANNER_HELP}")
@click.option("--rounds", default=30, show_default=True, type=click.IntRange(min=1),
              help="rounds (episodes) per planner")
@click.option("--seed", default=0, show_default=True, type=int, help="seed of the first round")
@max_steps_option()
@click.option("--config", "config_path", default="calibrated", show_default=True,
              help="TOML settings, or a built-in name (calibrated, realistic, thesis)")
@click.option("--workers", type=click.IntRange(min=1), help="processes (default: every core)")
@click.option("--ray", "ray_address", help="run the rounds on a Ray cluster: auto, or HOST:PORT "
                                           "(extra: ray)")
@click.option("--out", required=True, type=click.Path(path_type=Path), callback=output_folder,
              help="folder for results.json, report.md and the figures")
def evaluate(scene_path: str, n_tags: int | None, track_size: str | None, planners: str,
             rounds: int, seed: int, max_steps: int, config_path: str, workers: int | None,
             ray_address: str | None, out: Path) -> None:
    """Evaluate planners over many simulated rounds (thesis chapters 5 and 6)."""
    from rlsar.experiments.evaluate import evaluate as run_evaluation
    from rlsar.experiments.report import coverage_table, table
    from rlsar.planning.registry import make_planner
    from rlsar.sim.scene import evaluation_scenes, load_scene

    for given, hint in ((n_tags, "--tags"), (track_size, "--track-size")):
        if given is not None and scene_path != "random":
            raise click.BadParameter("applies only to --scene random", param_hint=hint)
    length, width = _track_size(track_size) if track_size is not None else (3.0, 2.0)
    settings = load_settings(config_path)
    scene = (evaluation_scenes(rounds, seed, n_tags or 15, track_x=length, track_y=width)
             if scene_path == "random" else load_scene(scene_path))
    names = [p.strip() for p in planners.split(",") if p.strip()]
    if not names:
        raise click.BadParameter("give at least one planner", param_hint="--planners")
    for name in names:
        make_planner(name)
    with click.progressbar(length=1, label="rounds", file=sys.stderr) as bar:
        def progress(done: int, total: int) -> None:
            bar.length = total
            bar.update(done - bar.pos)

        data = run_evaluation(scene, settings, names, rounds, seed, out, max_steps=max_steps,
                              workers=workers, progress=progress, ray_address=ray_address)
    click.echo(table(data))
    click.echo()
    click.echo(coverage_table(data))
    click.echo(f"wrote {out}/results.json, report.md and figures", err=True)


def _track_size(text: str) -> tuple[float, float]:
    """``6x2`` as (6.0, 2.0) [m]; each side from 1 to 100 m."""
    import math

    parts = text.lower().replace("×", "x").split("x")
    try:
        length, width = (float(v) for v in parts)
    except ValueError:
        raise click.BadParameter(f"{text!r}: expected LENGTHxWIDTH in metres, e.g. 6x2",
                                 param_hint="--track-size") from None
    if not all(math.isfinite(v) and 1.0 <= v <= 100.0 for v in (length, width)):
        raise click.BadParameter(f"{text!r}: each side must be 1 to 100 m", param_hint="--track-size")
    return length, width


def _rerun_command() -> str:
    """How to start rerun's viewer from here: its path when it is not on PATH (a venv's bin)."""
    import shutil

    if shutil.which("rerun"):
        return "rerun"
    beside = Path(sys.executable).parent / "rerun"
    return str(beside) if beside.exists() else "rerun (pip install rerun-sdk)"


DEMO_FILES = ("result.json", "map.png", "twin.rrd", "recording")  # what a demo leaves in OUT


def _demo_files(folder: Path, settings, planner: str, seed: int, db_path) -> dict:
    """Run the demo's session, writing its files into ``folder``; returns its result."""
    import numpy as np

    from rlsar.experiments.episode import run_episode
    from rlsar.mapview import draw_map
    from rlsar.sim.scene import load_scene, settings_for_scene

    scene = load_scene("store")
    click.echo(f"rlsar demo: thesis store scene, {len(scene.tags)} tags, planner {planner}, "
               f"seed {seed}", err=True)
    outputs = SessionOutputs(settings_for_scene(settings, scene), scene, twin_path=folder / "twin.rrd",
                       twin_live=False, db_path=db_path, no_db=False,
                       command="demo", planner=planner, source="store")
    try:
        episode = run_episode(scene, settings, planner, seed,
                              listeners=[echo_progress, *outputs.listeners],
                              record=folder / "recording")
    except BaseException as exc:
        outputs.finish([], aborted=abort_reason(exc))
        raise
    outputs.finish(episode.result.estimates, episode.result.distance_m,
                   episode.result.all_converged)
    result = {**episode.to_json(), **outputs.extras()}
    write_json(result, folder / "result.json")
    flown = np.array([p for i, e in enumerate(episode.result.events)
                      for p in (e.path if i == 0 else e.path[1:])])
    draw_map(folder / "map.png", episode.settings, episode.result.estimates, flown, scene,
             title=f"thesis store, planner {planner}: {result['total_distance_m']:.1f} m")
    return result


@cli.command()
@click.option("--out", default="out/demo", show_default=True, type=click.Path(path_type=Path),
              callback=output_folder,
              help="folder for the results")
@click.option("--planner", default="ppo", show_default=True,
              help=f"planner: {PLANNER_HELP}")
@click.option("--seed", default=0, show_default=True, type=int, help="random seed")
@click.option("--config", "config_path", default="calibrated", show_default=True,
              help="TOML settings, or a built-in name (calibrated, realistic, thesis)")
@click.option("--db", "db_path", help="inventory: a SQLite file or postgresql://… URL "
                                      "(default: OUT/inventory.sqlite)")
def demo(out: Path, planner: str, seed: int, config_path: str, db_path: str | None) -> None:
    """Simulated end-to-end localization of the thesis store, with results in a folder.

    The files are made in a hidden folder inside OUT and moved in at the end, so a
    demo that fails midway leaves OUT as it was (one killed outright leaves that folder,
    which the next demo removes); the inventory (OUT/inventory.sqlite) takes each scan
    as it comes and keeps earlier demos' runs.
    """
    import shutil
    import tempfile

    settings = load_settings(config_path)
    out.mkdir(parents=True, exist_ok=True)
    for left in out.glob(f".{out.name}-partial-*"):  # a demo killed (-9) before its end
        shutil.rmtree(left, ignore_errors=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}-partial-", dir=out))
    try:
        result = _demo_files(staging, settings, planner, seed, db_path or out / "inventory.sqlite")
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    for name in DEMO_FILES:
        target = out / name
        if target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        os.replace(staging / name, target)
    staging.rmdir()
    click.echo("")
    click.echo(f"{'EPC':<26}{'LoS':>5}{'x [m]':>8}{'y [m]':>8}{'z [m]':>8}{'error [m]':>11}"
               f"  converged")
    for t in result["tags"]:
        err = "-" if t["error_m"] is None else f"{t['error_m']:.3f}"
        pos = [("-" if t[k] is None else f"{t[k]:.2f}") for k in "xyz"]
        click.echo(f"{t['epc']:<26}{'yes' if t['los'] else 'no':>5}{pos[0]:>8}{pos[1]:>8}"
                   f"{pos[2]:>8}{err:>11}  {'yes' if t['converged'] else 'no'}")
    errs = [t["error_m"] for t in result["tags"] if t["error_m"] is not None]
    steps = result["steps"]
    click.echo(f"\ndistance {result['total_distance_m']:.2f} m in {steps} "
               f"{'step' if steps == 1 else 'steps'} after "
               f"tau_init; {sum(t['converged'] for t in result['tags'])}/{len(result['tags'])} "
               f"converged; mean 3D error {sum(errs) / max(1, len(errs)):.3f} m")
    inventory = "" if db_path else "inventory.sqlite and "
    click.echo(f"wrote {out}/result.json, map.png, twin.rrd, {inventory}recording/")
    click.echo(f"open the twin with: {_rerun_command()} {out}/twin.rrd")
    click.echo(f"localize the recording again: rlsar replay {out}/recording --json replay.json "
               f"(it keeps the demo's settings in recording/settings.toml)")




@cli.command()
@click.option("--out", required=True, type=click.Path(path_type=Path), callback=output_folder,
              help="folder for policy.zip, policy.json and learning_curve.png")
@click.option("--timesteps", default=150_000, show_default=True, type=click.IntRange(min=0),
              help="PPO's environment interactions (thesis §4.2); after --imitate, those of the "
                   "fine-tune (0: none)")
@click.option("--envs", type=click.IntRange(min=1), help="parallel environments (default: cores)")
@click.option("--seed", default=0, show_default=True, type=int, help="random seed")
@click.option("--scene", "scene_path", help="train on one scene (default: a random scene per episode)")
@max_steps_option(1)
@click.option("--scene-pool", default=DEFAULT_SCENE_POOL, show_default=True, type=click.IntRange(min=0),
              help="drawn scenes kept with their tau_init scan, per worker (0: scan every episode)")
@click.option("--config", "config_path", default="calibrated", show_default=True,
              help="TOML settings, or a built-in name (calibrated, realistic, thesis)")
@click.option("--seeds", default=1, show_default=True, type=click.IntRange(min=1),
              help="train this many seeds (seed, seed+1, …) and keep the best on held-out scenes")
@click.option("--held-out-rounds", default=10, show_default=True, type=click.IntRange(min=1),
              help="held-out random scenes each seed's policy is judged on (with --seeds)")
@click.option("--ray", "ray_address", help="train the seeds and fly the held-out rounds on a Ray "
                                           "cluster: auto, or HOST:PORT (extra: ray)")
@click.option("--init-from", "init_from", type=click.Path(path_type=Path, exists=True, dir_okay=False),
              help="start from this policy.zip's weights (an older observation layout is padded)")
@click.option("--critic-warmup", default=0, show_default=True, type=click.IntRange(min=0),
              help="first interactions in which only the value function learns (for --init-from)")
@click.option("--imitate", "expert",
              type=click.Choice(["greedy", "lookahead", "oracle", "hindsight"]),
              help="first teach the policy this planner's choices (behaviour cloning, then DAgger "
                   "rounds; oracle and hindsight see the truth, hindsight takes one round), then "
                   "fine-tune it with PPO for --timesteps; with --init-from the imitation starts "
                   "from that policy")
@click.option("--imitation-rounds", default=4, show_default=True, type=click.IntRange(min=1),
              help="imitation rounds: the first flown by the expert, each later one more by the policy")
@click.option("--imitation-episodes", default=48, show_default=True, type=click.IntRange(min=1),
              help="episodes flown in each imitation round")
@click.option("--imitation-data", "data_from",
              type=click.Path(path_type=Path, exists=True, dir_okay=False),
              help="an earlier imitation's labelled states (its imitation.npz), fitted with this one's")
@click.option("--action", default="candidate", show_default=True,
              type=click.Choice(["candidate", "setpoint"]),
              help="the policy picks one of the candidate scans (scored by one shared network), "
                   "or a setpoint from the eq. 3.14 state (the thesis' MLP)")
def train(out: Path, timesteps: int, envs: int | None, seed: int, scene_path: str | None,
          max_steps: int, scene_pool: int, config_path: str, seeds: int, held_out_rounds: int,
          ray_address: str | None, init_from: Path | None, critic_warmup: int, expert: str | None,
          imitation_rounds: int, imitation_episodes: int, data_from: Path | None,
          action: str) -> None:
    """Train the PPO trajectory planner in the simulator (thesis §3.3), optionally from an expert."""
    import os

    from rlsar.planning.ppo import train as run_training
    from rlsar.sim.scene import load_scene

    settings = load_settings(config_path)
    scene = load_scene(scene_path) if scene_path else None
    if expert is not None:
        init_from = _imitate(out, expert, settings, scene, imitation_rounds, imitation_episodes,
                             seed=seed, max_steps=max_steps, workers=envs, ray_address=ray_address,
                             action=action, init_from=init_from, data_from=data_from)
        if timesteps == 0:
            for name in ("policy.zip", "policy.json"):
                (out / name).write_bytes(init_from.with_name(name).read_bytes())
            click.echo(f"wrote {out}/policy.zip and policy.json (imitation only)", err=True)
            return
    elif timesteps == 0:
        raise click.BadParameter("0 interactions train nothing (0 is for a fine-tune after "
                                 "--imitate)", param_hint="--timesteps")
    if seeds > 1 or ray_address is not None:
        _train_seeds(out, list(range(seed, seed + seeds)), settings, held_out_rounds, ray_address,
                     timesteps=timesteps, envs=envs or os.cpu_count() or 1, scene=scene,
                     max_steps=max_steps, scene_pool=scene_pool, init_from=init_from,
                     critic_warmup=critic_warmup, action=action)
        return
    with click.progressbar(length=timesteps, label="interactions", file=sys.stderr) as bar:
        def progress(done: int, total: int) -> None:
            bar.update(min(done, total) - bar.pos)

        path = run_training(out, timesteps=timesteps, envs=envs or os.cpu_count() or 1, seed=seed,
                            scene=scene, settings=settings, max_steps=max_steps,
                            scene_pool=scene_pool, init_from=init_from,
                            critic_warmup=critic_warmup, action=action, progress=progress)
    click.echo(f"wrote {path}, {out}/policy.json and {out}/learning_curve.png", err=True)


def _imitate(out: Path, expert: str, settings, scene, rounds: int, episodes: int, **kwargs) -> Path:
    """``train --imitate``: the imitation stage into ``out/imitation/``; the policy it made."""
    from rlsar.planning.imitation import imitate

    with click.progressbar(length=rounds * episodes, label=f"episodes imitating {expert}",
                           file=sys.stderr) as bar:
        def progress(done: int, total: int) -> None:
            bar.update(min(done, total) - bar.pos)

        path = imitate(out / "imitation", expert=expert, settings=settings, scene=scene,
                       rounds=rounds, episodes=episodes, progress=progress, **kwargs)
    click.echo(f"wrote {path} (imitation of {expert}); the PPO fine-tune starts from it", err=True)
    return path


def _train_seeds(out: Path, seeds: list[int], settings, held_out_rounds: int,
                 ray_address: str | None, **kwargs) -> None:
    """``train --seeds K``: every seed, the held-out figures of each, and the pick."""
    from rlsar.experiments.selection import select, train_seeds

    with click.progressbar(length=len(seeds), label="seeds trained", file=sys.stderr) as bar:
        def progress(done: int, total: int) -> None:
            bar.update(done - bar.pos)

        train_seeds(out, seeds, ray_address=ray_address, progress=progress, settings=settings,
                    **kwargs)
    winner, figures = select(out, seeds, settings, rounds=held_out_rounds,
                             max_steps=kwargs["max_steps"], ray_address=ray_address)
    click.echo(f"{'seed':>5}  {'world':<12}{'mean distance [m]':>19}{'every tag converged':>21}"
               f"{'tags converged':>16}{'mean error [m]':>16}")
    for f in figures:
        mean = {"mean_distance_m": f.mean_distance_m, "all_converged_share": f.all_converged_share,
                "converged_tags_mean": f.converged_tags_mean, "mean_error_m": f.mean_error_m}
        for world, v in (f.worlds or {"all": mean}).items():
            click.echo(f"{f.seed:>5}  {world:<12}{v['mean_distance_m']:>19.2f}"
                       f"{100 * v['all_converged_share']:>20.0f}%{v['converged_tags_mean']:>16.1f}"
                       f"{v['mean_error_m']:>16.3f}")
    click.echo(f"picked seed {winner.seed} (the least travel among the seeds that localize, world by "
               f"world, what the best do up to the rounds' noise)" +
               f"; wrote {out}/policy.zip and policy.json, every seed in {out}/seed-N/", err=True)

