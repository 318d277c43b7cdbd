"""The inventory commands: list, show, export, serve."""

from __future__ import annotations

import time
from pathlib import Path

import click

from rlsar.cli.common import cli, db_option


@cli.group()
def inventory() -> None:
    """The inventory map: runs, tags and their estimates over time."""


@inventory.command("list")
@db_option
def inventory_list(db_path: str | None) -> None:
    """Every known tag, its latest converged position, and whether it moved."""
    from rlsar.inventory import Inventory

    inv = Inventory(db_path, readonly=True)
    click.echo(f"{'EPC':<26}{'x':>7}{'y':>7}{'z':>7}  {'moved':<6}{'converged at':<21}store / track")
    for t in inv.tags():
        pos = ["-" if v is None else f"{v:.2f}" for v in (t.x, t.y, t.z)]
        when = "-" if t.converged_at is None else time.strftime(
            "%Y-%m-%d %H:%M:%S", time.localtime(t.converged_at))
        click.echo(f"{t.epc:<26}{pos[0]:>7}{pos[1]:>7}{pos[2]:>7}  "
                   f"{'MOVED' if t.moved else '':<6}{when:<21}{t.site or '-'} / {t.track or '-'}")
    inv.close()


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
@click.option("--csv", "csv_out", required=True, help="CSV path, or - for stdout")
@db_option
def inventory_export(csv_out: str, db_path: str | None) -> None:
    """Every stored estimate as CSV."""
    from rlsar.inventory import Inventory

    inv = Inventory(db_path, readonly=True)
    n = inv.export_csv(csv_out)
    inv.close()
    if csv_out != "-":
        click.echo(f"wrote {n} estimates to {csv_out}", err=True)




@inventory.command("ack")
@click.argument("epcs", nargs=-1, required=True)
@db_option
def inventory_ack(epcs: tuple[str, ...], db_path: str | None) -> None:
    """Acknowledge moved tags: clear their MOVED flag once someone has seen them."""
    from rlsar.inventory import Inventory

    inv = Inventory(db_path)
    known = {t.epc: t for t in inv.tags()}
    unknown = [e for e in epcs if e not in known]
    if unknown:
        inv.close()
        raise click.BadParameter(f"no tag {', '.join(unknown)} in the inventory", param_hint="EPC")
    cleared = inv.acknowledge(epcs)
    inv.close()
    for epc in epcs:
        click.echo(f"{epc}: {'acknowledged, no longer moved' if epc in cleared else 'was not moved'}")


@inventory.command("serve")
@db_option
@click.option("--bind", default="127.0.0.1:8000", show_default=True, help="HOST:PORT to listen on")
@click.option("--token-file", type=click.Path(path_type=Path),
              help="a file holding the token every request must carry; required beyond loopback")
def inventory_serve(db_path: str | None, bind: str, token_file: Path | None) -> None:
    """A read-only web map of the inventory, with a JSON API under /api/."""
    from rlsar.inventory import Inventory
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
    inv = Inventory(db_path, readonly=True)
    click.echo(f"rlsar inventory: serving http://{bind}/ (read-only{', token required' if token else ''})",
               err=True)
    try:
        serve(inv, host, int(port_text), token=token)
    finally:
        inv.close()
