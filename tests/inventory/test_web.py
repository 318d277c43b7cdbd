"""``rlsar inventory serve``: the JSON API, the token beyond loopback, and the page in a real browser."""

import shutil
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from rlsar.cli import main
from rlsar.records import Scene, SceneTag, write_scene

ITEMS = {"A1": "sweater", "B2": "shoebox"}
BEFORE = Scene((SceneTag("A1", 1.2, 0.8, 0.6), SceneTag("B2", 2.0, 1.3, 0.2)), extra={"items": ITEMS})
AFTER = Scene((SceneTag("A1", 1.2, 0.8, 0.6), SceneTag("B2", 0.8, 1.6, 0.2)), extra={"items": ITEMS})


def _two_runs(folder, db):
    """Two simulated runs on one track into ``db``; between them B2 was moved."""
    calibrated = Path(__file__).resolve().parents[2] / "src" / "rlsar" / "data" / "calibrated.toml"
    (folder / "site.toml").write_text(calibrated.read_text() +
                                      '\n[site]\nstore = "store-7"\ntrack = "aisle-3"\n')
    for name, scene in (("before", BEFORE), ("after", AFTER)):
        write_scene(scene, folder / f"{name}.json")
        assert main(["simulate", "--scene", str(folder / f"{name}.json"), "--planner", "greedy",
                     "--seed", "1", "--max-steps", "6", "--db", str(db), "--quiet",
                     "--config", str(folder / "site.toml"),
                     "--json", str(folder / f"{name}.out.json")]) == 0
    return db


@pytest.fixture(scope="module")
def sqlite_db(tmp_path_factory):
    folder = tmp_path_factory.mktemp("web")
    return _two_runs(folder, folder / "inv.sqlite")


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def inventory_db(request, tmp_path_factory):
    """The two runs on each engine."""
    if request.param == "sqlite":
        return request.getfixturevalue("sqlite_db")
    url = request.getfixturevalue("postgres_server").new_database()
    return _two_runs(tmp_path_factory.mktemp("web-pg"), url)


def test_the_api_serves_sites_tags_search_history_and_moved(inventory_db):
    from starlette.testclient import TestClient

    from rlsar.inventory import Inventory
    from rlsar.inventory.web import create_app

    inv = Inventory(inventory_db, readonly=True)
    with TestClient(create_app(inv)) as client:
        (site,) = client.get("/api/sites").json()
        assert (site["store"], site["track"], site["runs"]) == ("store-7", "aisle-3", 2)
        tags = {t["epc"]: t for t in client.get("/api/tags?store=store-7&track=aisle-3").json()}
        assert set(tags) == {"A1", "B2"} and tags["A1"]["label"] == "sweater"
        assert tags["B2"]["localized"] and abs(tags["B2"]["x"] - 0.8) < 0.3
        assert [t["epc"] for t in client.get("/api/tags?q=shoe").json()] == ["B2"]  # by label
        assert [t["epc"] for t in client.get("/api/tags?q=a1").json()] == ["A1"]  # by EPC
        assert [t["epc"] for t in client.get("/api/moved").json()] == ["B2"]
        history = client.get("/api/tags/B2").json()["history"]
        assert len({h["run_id"] for h in history}) == 2
        assert client.get("/api/tags/NOPE").status_code == 404
        assert all(r["finished"] for r in client.get("/api/runs").json())
    inv.close()


def test_the_api_gives_millimetres_iso_times_one_word_for_the_store_and_json_errors(inventory_db):
    import re

    from starlette.testclient import TestClient

    from rlsar.inventory import Inventory
    from rlsar.inventory.web import create_app

    iso = re.compile(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ")
    inv = Inventory(inventory_db, readonly=True)
    with TestClient(create_app(inv)) as client:
        tags = client.get("/api/tags").json()
        for t in tags:
            for value in (t["x"], t["y"], t["z"], *t["region"], *t["interval"]):
                assert value is None or round(value, 3) == value, value
            assert iso.fullmatch(t["last_seen_iso"]) and t["store"] == "store-7"
        detail = client.get("/api/tags/B2").json()
        assert all(iso.fullmatch(h["t_iso"]) and h["store"] == "store-7" for h in detail["history"])
        assert all(round(h["x"], 3) == h["x"] for h in detail["history"])
        runs = client.get("/api/runs").json()
        assert all(iso.fullmatch(r["started_at_iso"]) and "site" not in r for r in runs)
        missing = client.get("/api/nothing/here")
        assert missing.status_code == 404 and "no such API path: /api/nothing/here" in missing.json()["error"]
    inv.close()


def test_a_token_is_required_when_one_is_set(inventory_db):
    from starlette.testclient import TestClient

    from rlsar.inventory import Inventory
    from rlsar.inventory.web import create_app

    inv = Inventory(inventory_db, readonly=True)
    with TestClient(create_app(inv, token="s3cret-token-0123456789")) as client:
        denied = client.get("/api/tags")
        assert denied.status_code == 401 and "Authorization: Bearer TOKEN" in denied.json()["error"]
        page = client.get("/")
        assert page.status_code == 401 and "/?token=YOUR-TOKEN" in page.text
        assert client.get("/api/tags", headers={"Authorization": "Bearer wrong"}).status_code == 401
        ok = client.get("/api/tags", headers={"Authorization": "Bearer s3cret-token-0123456789"})
        assert ok.status_code == 200 and len(ok.json()) == 2
        page = client.get("/?token=s3cret-token-0123456789")  # once; the cookie carries it after
        assert page.status_code == 200 and client.get("/api/moved").status_code == 200
    inv.close()


def test_binding_beyond_loopback_without_a_token_is_refused(sqlite_db, capsys):
    assert main(["inventory", "serve", "--db", str(sqlite_db), "--bind", "0.0.0.0:8123"]) == 2
    assert "needs --token-file" in capsys.readouterr().err


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(db, bind, *extra):
    proc = subprocess.Popen([sys.executable, "-m", "rlsar.cli", "inventory", "serve", "--db", str(db),
                             "--bind", bind, *extra], stderr=subprocess.PIPE, text=True)
    url = f"http://127.0.0.1:{bind.rsplit(':', 1)[1]}"
    deadline = time.monotonic() + 30
    while True:
        try:
            with urllib.request.urlopen(url + "/api/sites", timeout=1):
                return proc, url
        except urllib.error.HTTPError as exc:  # 401: up, and guarded
            exc.close()
            return proc, url
        except OSError:
            assert proc.poll() is None, proc.stderr.read()
            assert time.monotonic() < deadline, "the server did not start"
            time.sleep(0.2)


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    pytest.skip("no Chromium on this machine (Debian: apt-get install chromium)")


@pytest.mark.slow  # a real browser
def test_the_page_in_a_real_browser_shows_the_map_finds_a_tag_and_lists_the_moved_one(sqlite_db,
                                                                                        tmp_path):
    inventory_db = sqlite_db
    sync_api = pytest.importorskip("playwright.sync_api")
    chromium = _chromium()
    proc, url = _serve(inventory_db, f"127.0.0.1:{_free_port()}")
    token_file = tmp_path / "token"
    token_file.write_text("tablet-token-0123456789\n")
    guarded, guarded_url = _serve(inventory_db, f"0.0.0.0:{_free_port()}", "--token-file",
                                  str(token_file))
    try:
        with sync_api.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1024, "height": 768})
            page.goto(url + "/")
            page.wait_for_selector("body[data-ready=yes]", timeout=20_000)
            assert page.locator("#map g.tag").count() == 2
            assert page.locator("#map g.tag.localized").count() == 1  # A1; B2 is moved (orange)
            assert page.locator("#map g.tag.moved").get_attribute("data-epc") == "B2"
            assert page.locator("#moved li").all_inner_texts()[0].startswith("shoebox (B2)")
            page.fill("#search", "sweat")
            page.wait_for_selector("#results li[data-epc=A1]", timeout=10_000)
            assert page.locator("#map g.tag.hit").get_attribute("data-epc") == "A1"
            page.click("#results li[data-epc=A1]")
            page.wait_for_selector("#history tbody tr", timeout=10_000)
            assert "sweater (A1)" in page.inner_text("#history-title")
            refused = page.goto(guarded_url + "/")
            assert refused.status == 401
            page.goto(guarded_url + "/?token=tablet-token-0123456789")
            page.wait_for_selector("body[data-ready=yes]", timeout=20_000)
            assert page.locator("#map g.tag").count() == 2
            browser.close()
        with pytest.raises(urllib.error.HTTPError) as refused_api:
            urllib.request.urlopen(guarded_url + "/api/tags", timeout=5)
        assert refused_api.value.code == 401
        refused_api.value.close()
    finally:
        for server in (proc, guarded):
            server.terminate()
            server.communicate(timeout=10)
