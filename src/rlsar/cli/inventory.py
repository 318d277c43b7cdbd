"""The inventory commands: list, show, export, serve."""

from __future__ import annotations

import os
import time
from pathlib import Path

import click

from rlsar.cli.common import cli, db_option, output_file
from rlsar.errors import InputDataError
from rlsar.inventory.records import MISSING_AFTER_RUNS


@cli.group()
def inventory() -> None:
    """The inventory map: runs, tags and their estimates over time."""


def _when(t: float | None) -> str:
    """Unix seconds as this machine's local date and time, ``-`` for none."""
    return "-" if t is None else time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(t))


def _position(values) -> list[str]:
    return ["-" if v is None else f"{v:.2f}" for v in values]


place_options = [click.option("--store", help="only this store (its [site] store name)"),
                 click.option("--track", help="only this track within the store")]
missing_option = click.option(
    "--missing-after", type=click.IntRange(min=1), default=MISSING_AFTER_RUNS, show_default=True,
    help="a localized tag that this many of its track's latest complete runs did not hear is missing")


def _place(fn):
    for option in reversed(place_options):
        fn = option(fn)
    return fn


@inventory.command("list")
@db_option
@_place
@missing_option
@click.option("--json", "json_out", callback=output_file,
              help="write the tags as JSON (the map's /api/tags form) to PATH, or - for stdout")
def inventory_list(db_path: str | None, store: str | None, track: str | None, missing_after: int,
                   json_out: str | None) -> None:
    """Every tag on every track: its item, state, latest position there [m] and when last heard.

    Missing items come first: localized on a track before, not heard in its latest runs.
    """
    from rlsar.inventory import Inventory
    from rlsar.inventory.records import STATES, tag_json
    from rlsar.records import write_json

    inv = Inventory(db_path, readonly=True)
    tags = sorted(inv.tags(store, track, missing_after=missing_after),
                  key=lambda t: STATES.index(t.state))
    inv.close()
    if json_out is not None:
        write_json({"tags": [tag_json(t) for t in tags]}, json_out)
        return
    now = time.time()
    width = max([len(t.label or "") for t in tags] + [4])
    click.echo(f"{'EPC':<26}{'item':<{width + 2}}{'x':>7}{'y':>7}{'z':>7}  {'state':<11}"
               f"{'localized at':<21}{'last heard':<14}store / track")
    for t in tags:
        pos = _position((t.x, t.y, t.z))
        state = t.state.upper() if t.state in ("missing", "moved") else t.state
        click.echo(f"{t.epc:<26}{t.label or '-':<{width + 2}}{pos[0]:>7}{pos[1]:>7}{pos[2]:>7}  "
                   f"{state:<11}{_when(t.converged_at):<21}{ago(t.last_seen, now):<14}"
                   f"{t.store} / {t.track}")


def ago(t: float | None, now: float) -> str:
    """How long ago ``t`` was, as a person says it: "40 s ago", "3 h ago", "2 d ago"."""
    if t is None:
        return "never"
    seconds = max(0.0, now - t)
    for unit, size in (("d", 86400), ("h", 3600), ("min", 60)):
        if seconds >= size:
            return f"{int(seconds // size)} {unit} ago"
    return f"{int(seconds)} s ago"


@inventory.command("moved")
@db_option
@_place
@click.option("--all", "everything", is_flag=True, help="also the moves already cleared")
def inventory_moved(db_path: str | None, store: str | None, track: str | None,
                    everything: bool) -> None:
    """The moved tags: where each was [m], where it was found, by which runs, and when."""
    from rlsar.inventory import Inventory

    inv = Inventory(db_path, readonly=True)
    moves = inv.moves(store, track, open_only=not everything)
    inv.close()
    click.echo(f"{'EPC':<26}{'from (x, y, z)':<21}{'to (x, y, z)':<21}{'runs':<10}{'when':<21}"
               f"{'store / track':<22}cleared")
    for m in moves:
        runs = f"{m.from_run or '?'}→{m.to_run or '?'}"
        cleared = "-" if m.cleared_at is None else f"{m.cleared_by} {_when(m.cleared_at)}"
        click.echo(f"{m.epc:<26}{' '.join(_position(m.from_position)):<21}"
                   f"{' '.join(_position(m.to_position)):<21}{runs:<10}{_when(m.t):<21}"
                   f"{m.store + ' / ' + m.track:<22}{cleared}")


@inventory.command("show")
@click.argument("epc")
@db_option
def inventory_show(epc: str, db_path: str | None) -> None:
    """The estimate history of one tag."""
    from rlsar.inventory import Inventory

    inv = Inventory(db_path, readonly=True)
    rows = inv.history(epc)
    inv.close()
    if not rows:
        raise click.BadParameter(f"no tag {epc} in the inventory", param_hint="EPC")
    click.echo(f"{'run':>4}{'step':>5}{'x':>7}{'y':>7}{'z':>7}{'cx':>6}{'cy':>6}{'cz':>6}"
               f"{'dop':>8}{'reads':>8}  converged")
    for r in rows:
        f = ["-" if r[k] is None else f"{r[k]:.2f}" for k in ("x", "y", "z", "cx", "cy", "cz")]
        dop = "-" if r["dop"] is None else f"{r['dop']:.3f}"
        click.echo(f"{r['run_id']:>4}{r['step']:>5}{f[0]:>7}{f[1]:>7}{f[2]:>7}{f[3]:>6}{f[4]:>6}"
                   f"{f[5]:>6}{dop:>8}{r['reads']:>8}  {'yes' if r['converged'] else 'no'}")


@inventory.command("export")
@click.option("--csv", "csv_out", required=True, callback=output_file, help="CSV path, or - for stdout")
@click.option("--current", "--stock", "current", is_flag=True,
              help="what is where now: one row per tag and track (item, state, furniture it lies "
                   "on, position, region, when localized and last heard), missing items first, "
                   "instead of every estimate")
@db_option
@_place
@missing_option
def inventory_export(csv_out: str, current: bool, db_path: str | None, store: str | None,
                     track: str | None, missing_after: int) -> None:
    """Every stored estimate as CSV, or with --current the current stock."""
    from rlsar.inventory import Inventory
    from rlsar.inventory.export import STOCK_HEADER, estimate_rows, stock_rows, write_csv

    inv = Inventory(db_path, readonly=True)
    if current:
        header, rows = list(STOCK_HEADER), stock_rows(inv.tags(store, track,
                                                              missing_after=missing_after))
        what = "tags"
    else:
        (header, rows), what = estimate_rows(inv, store, track), "estimates"
    inv.close()
    write_csv(csv_out, header, rows)
    if csv_out != "-":
        click.echo(f"wrote {len(rows)} {what} to {csv_out}", err=True)


@inventory.command("ack")
@click.argument("epcs", nargs=-1, required=True)
@db_option
@_place
def inventory_ack(epcs: tuple[str, ...], db_path: str | None, store: str | None,
                  track: str | None) -> None:
    """Acknowledge moved tags (someone has seen them where they are now): clear their moves."""
    from rlsar.inventory import Inventory

    inv = Inventory(db_path)
    known = {t.epc for t in inv.tags(store, track)}
    unknown = [e for e in epcs if e not in known]
    if unknown:
        inv.close()
        where = "" if store is None and track is None else f" on {store or '*'} / {track or '*'}"
        raise click.BadParameter(f"no tag {', '.join(unknown)} in the inventory{where}",
                                 param_hint="EPC")
    cleared = inv.acknowledge(epcs, store, track)
    inv.close()
    for epc in epcs:
        click.echo(f"{epc}: {'acknowledged, no longer moved' if epc in cleared else 'was not moved'}")


@inventory.command("serve")
@db_option
@click.option("--bind", default="127.0.0.1:8000", show_default=True, help="HOST:PORT to listen on")
@click.option("--token-file", type=click.Path(path_type=Path),
              help="a file holding the token every request must carry; required beyond loopback")
@missing_option
def inventory_serve(db_path: str | None, bind: str, token_file: Path | None,
                    missing_after: int) -> None:
    """The web map of the inventory for the shop floor, with a JSON API under /api/."""
    from rlsar.inventory import Inventory, default_path, is_postgres_url
    from rlsar.inventory.web import read_token, serve
    from rlsar.netaddr import is_loopback_host

    host, _, port_text = bind.rpartition(":")
    host = host.strip("[]")
    if not host or not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise click.BadParameter(f"{bind!r}: expected HOST:PORT", param_hint="--bind")
    token = read_token(token_file) if token_file is not None else None
    if token is None and not is_loopback_host(host):
        raise click.BadParameter(f"{host}: serving beyond loopback needs --token-file",
                                 param_hint="--bind")
    target = db_path or os.environ.get("RLSAR_DB")
    if not is_postgres_url(target):  # serving makes no new inventory
        path = Path(target) if target else default_path()
        if not path.is_file():
            raise InputDataError(f"{path}: no inventory here")
    try:
        inv = Inventory(db_path)  # writable: the page's "seen it" button acknowledges moves
        mode = ""
    except InputDataError as exc:
        inv = Inventory(db_path, readonly=True)
        mode = "read-only, "
        click.echo(f"rlsar inventory: acknowledging from the page is off: {exc}", err=True)
    click.echo(f"rlsar inventory: serving http://{bind}/ ({mode}"
               f"{'token required' if token else 'no token'})", err=True)
    try:
        serve(inv, host, int(port_text), token=token, missing_after=missing_after)
    finally:
        inv.close()
