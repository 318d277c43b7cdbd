"""``rlsar inventory serve``: the JSON API, the token beyond loopback, and the page in a real browser."""

import re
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
from rlsar.records import FurnitureBox, Scene, SceneTag, write_scene

ITEMS = {"A1": "sweater", "B2": "shoebox", "C3": "umbrella"}
FURNITURE = (FurnitureBox((0.9, 1.5), (0.6, 1.0), (0.0, 0.6), "table", "front table"),
             FurnitureBox((1.7, 2.4), (1.15, 1.45), (0.0, 1.2), "shelf", "shelf-b", (0.0, 0.6, 1.2)))
BEFORE = Scene((SceneTag("A1", 1.2, 0.8, 0.6), SceneTag("B2", 2.0, 1.3, 0.2)), extra={"items": ITEMS},
               furniture=FURNITURE)
AFTER = Scene((SceneTag("A1", 1.2, 0.8, 0.6), SceneTag("B2", 0.8, 1.6, 0.2)), extra={"items": ITEMS},
              furniture=FURNITURE)
LATER = Scene((*AFTER.tags, SceneTag("C3", 2.2, 0.5, 0.3)), extra={"items": ITEMS},
              furniture=FURNITURE)  # a new item arrives while the map is open
GONE = Scene((LATER.tags[1], SceneTag("C3", 2.0, 1.3, 0.6)), extra={"items": ITEMS},
             furniture=FURNITURE)  # the sweater is taken away, the umbrella put on shelf-b


def _two_runs(folder, db):
    """Two simulated runs on one track into ``db``; between them B2 was moved."""
    calibrated = Path(__file__).resolve().parents[2] / "src" / "rlsar" / "data" / "calibrated.toml"
    (folder / "site.toml").write_text(calibrated.read_text() + '\n[site]\nstore = "store-7"\n'
                                      'track = "aisle-3"\ntimezone = "Asia/Tokyo"\n')
    for name, scene in (("before", BEFORE), ("after", AFTER)):
        _run(folder, db, name, scene)
    return db


def _run(folder, db, name, scene, track=None):
    """One simulated run of ``scene`` on store-7 / aisle-3 (or ``track``) into ``db``."""
    write_scene(scene, folder / f"{name}.json")
    config = folder / "site.toml"
    if track is not None:
        config = folder / f"{track}.toml"
        config.write_text((folder / "site.toml").read_text().replace('"aisle-3"', f'"{track}"'))
    assert main(["simulate", "--scene", str(folder / f"{name}.json"), "--planner", "greedy",
                 "--seed", "1", "--max-steps", "6", "--db", str(db), "--quiet",
                 "--config", str(config),
                 "--json", str(folder / f"{name}.out.json")]) == 0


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
        assert tags["A1"]["on"] == "front table" and tags["B2"]["on"] is None  # B2 left shelf-b
        assert (tags["A1"]["state"], tags["B2"]["state"]) == ("localized", "moved")
        assert tags["A1"]["region_source"] == "simulation"  # calibrated's region: no site fit
        assert tags["B2"]["localized"] and abs(tags["B2"]["x"] - 0.8) < 0.3
        assert [t["epc"] for t in client.get("/api/tags?q=shoe").json()] == ["B2"]  # by label
        assert [t["epc"] for t in client.get("/api/tags?q=a1").json()] == ["A1"]  # by EPC
        (move,) = client.get("/api/moved?store=store-7&track=aisle-3").json()
        assert move["epc"] == "B2" and move["label"] == "shoebox" and move["from_run"] < move["to_run"]
        assert abs(move["from"][0] - 2.0) < 0.3 and abs(move["to"][0] - 0.8) < 0.3
        assert client.get("/api/moved?store=store-8").json() == []  # per store and track
        assert site["timezone"] == "Asia/Tokyo"
        assert [f["name"] for f in site["furniture"]] == ["front table", "shelf-b"]
        history = client.get("/api/tags/B2").json()["history"]
        assert len({h["run_id"] for h in history}) == 2
        assert client.get("/api/tags/NOPE").status_code == 404
        assert all(r["finished"] for r in client.get("/api/runs").json())
        stock = client.get("/api/stock.csv?store=store-7&track=aisle-3")
        assert stock.headers["content-type"].startswith("text/csv")
        assert 'filename="stock-store-7-aisle-3.csv"' in stock.headers["content-disposition"]
        lines = stock.text.splitlines()
        assert lines[0].startswith("epc,item,store,track,state,on,x,y,z")
        assert [line.split(",")[:5] for line in lines[1:]] == [  # moved first, then by item
            ["B2", "shoebox", "store-7", "aisle-3", "moved"],
            ["A1", "sweater", "store-7", "aisle-3", "localized"]]
        odd = client.get("/api/stock.csv", params={"store": 'st"ore\r\nX-Evil: 1'})
        assert odd.headers["content-disposition"] == 'attachment; filename="stock-st_ore_X-Evil_1.csv"'
        assert "x-evil" not in odd.headers and odd.text.count("\n") == 1  # a header row, no tag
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
        assert missing.status_code == 404
        assert "no such API path: GET /api/nothing/here" in missing.json()["error"]
        assert "no such API path: POST /api/tags" in client.post("/api/tags").json()["error"]
        assert client.delete("/api/nothing").json()["error"].startswith("no such API path: DELETE")
    inv.close()


def test_acknowledging_over_the_api_clears_the_move_and_changes_the_stamp(tmp_path):
    from starlette.testclient import TestClient

    from rlsar.inventory import Inventory
    from rlsar.inventory.web import create_app

    db = _two_runs(tmp_path, tmp_path / "inv.sqlite")
    readonly = Inventory(db, readonly=True)
    with TestClient(create_app(readonly)) as client:
        assert client.get("/api/state").json()["can_ack"] is False
        refused = client.post("/api/ack", json={"epcs": ["B2"]})
        assert refused.status_code == 403 and "rlsar inventory ack" in refused.json()["error"]
    readonly.close()
    inv = Inventory(db)
    with TestClient(create_app(inv)) as client:
        before = client.get("/api/state").json()
        assert before["can_ack"] is True
        form = client.post("/api/ack", data={"epcs": "B2"})  # a form, as another site could send
        assert form.status_code == 415
        sneaky = client.post("/api/ack", content=b'{"epcs": ["B2"]}',  # a simple request's type
                             headers={"Content-Type": "text/plain; application/json"})
        assert sneaky.status_code == 415
        elsewhere = client.post("/api/ack", json={"epcs": ["B2"]},
                                headers={"Origin": "http://evil.example:8000"})
        assert elsewhere.status_code == 403 and "another site" in elsewhere.json()["error"]

        def endless():  # chunked, no Content-Length: refused once it passes the limit
            for _ in range(1000):
                yield b" " * 65536

        huge = client.post("/api/ack", content=endless(), headers={"Content-Type": "application/json"})
        assert huge.status_code == 413
        assert client.get("/api/moved").json() != []  # nothing above cleared the move
        for bad in ({"epcs": "B2"}, {"epcs": []}, {"epcs": [3]}, {"epcs": ["B2"], "store": 7}, [1]):
            answer = client.post("/api/ack", json=bad)
            assert answer.status_code == 400 and "error" in answer.json(), bad
        assert client.post("/api/ack", json={"epcs": ["B2"], "store": "store-7",
                                             "track": "aisle-3"}).json() == {"cleared": ["B2"]}
        assert client.get("/api/moved").json() == []
        assert client.get("/api/moved?all=1").json()[0]["cleared_by"] == "ack"
        assert client.get("/api/state").json()["stamp"] != before["stamp"]
        assert client.post("/api/ack", json={"epcs": ["B2"]}).json() == {"cleared": []}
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


CROSS_SITE_ACK = """async (target) => {
  const body = JSON.stringify({epcs: ["B2"]});
  const out = [];
  try {  // a "simple" request: no preflight; the map must refuse what arrives
    await fetch(target, {method: "POST", mode: "no-cors", body,
                         headers: {"Content-Type": "text/plain; application/json"}});
    out.push("simple: sent");
  } catch (e) { out.push("simple: blocked"); }
  try {  // JSON from another origin needs a preflight, which the map never grants
    await fetch(target, {method: "POST", body, headers: {"Content-Type": "application/json"}});
    out.push("json: answered");
  } catch (e) { out.push("json: blocked"); }
  return out;
}"""


def _other_origin():
    """A second origin (another port on loopback) serving a page of its own, in a thread."""
    import http.server
    import threading

    class Page(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            body = b"<!doctype html><title>another site</title><p>another site"
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Page)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


SCREENSHOTS = "RLSAR_SCREENSHOTS"  # a folder to keep the browser's screenshots in (docs/images)


def _screenshot(page, tmp_path, name):
    """A screenshot, kept in $RLSAR_SCREENSHOTS when set (how docs/images/map-*.png are made)."""
    import os

    folder = Path(os.environ.get(SCREENSHOTS) or tmp_path)
    folder.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(folder / f"{name}.png"), full_page=True)


@pytest.mark.slow  # a real browser
def test_the_page_in_a_real_browser_on_a_desktop_and_a_phone(tmp_path):
    """Labels without hovering, furniture, a new run drawn without a reload, ack, the phone."""
    sync_api = pytest.importorskip("playwright.sync_api")
    chromium = _chromium()
    db = _two_runs(tmp_path, tmp_path / "inv.sqlite")
    proc, url = _serve(db, f"127.0.0.1:{_free_port()}")
    token_file = tmp_path / "token"
    token_file.write_text("tablet-token-0123456789\n")
    guarded, guarded_url = _serve(db, f"0.0.0.0:{_free_port()}", "--token-file", str(token_file))
    try:
        with sync_api.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, args=["--no-sandbox"])
            errors: list[str] = []
            page = browser.new_page(viewport={"width": 1024, "height": 768})
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(url + "/")
            page.wait_for_selector("body[data-ready=yes]", timeout=20_000)
            assert page.locator("#map g.tag").count() == 2
            assert page.locator("#map g.tag.localized").get_attribute("data-epc") == "A1"
            assert page.locator("#map g.tag.moved").get_attribute("data-epc") == "B2"
            # every item's name is on the map, beside its dot, without hovering
            labels = page.locator("#map g.tag text.label")
            assert sorted(labels.all_text_contents()) == ["shoebox", "sweater"]
            assert all(labels.nth(i).is_visible() for i in range(labels.count()))
            # the furniture, the axes in metres and the scale
            assert page.locator("#map g.furniture").count() == 2
            assert page.locator("#map g.furniture[data-name='front table'] rect").is_visible()
            assert "x [m]" in page.locator("#map").text_content()
            assert page.locator("#map g.scale text").count() == 1
            # the moved tag: an arrow from its old place, and the list for this track
            assert page.locator("#map g.move[data-epc=B2] line").count() == 1
            assert page.locator("#moved li").all_inner_texts()[0].startswith("shoebox (B2): from (")
            assert "GMT+9" in page.inner_text("#moved")  # the store's time zone, Asia/Tokyo
            # search, then a tap shows the tag and where each run left it
            page.fill("#search", "sweat")
            page.wait_for_selector("#results li[data-epc=A1]", timeout=10_000)
            assert page.locator("#map g.tag.hit").get_attribute("data-epc") == "A1"
            page.click("#results li[data-epc=A1]")
            page.wait_for_selector("#history tbody tr", timeout=10_000)
            assert "sweater (A1)" in page.inner_text("#history-title")
            assert page.locator("#history tbody tr").count() == 2  # one row per run
            assert "sweater (A1)" in page.inner_text("#card")
            page.fill("#search", "")
            # a page on another origin cannot clear the move: neither a simple request (the
            # browser sends it, the map refuses it) nor a JSON one (no CORS: never sent)
            evil = _other_origin()
            try:
                other = browser.new_page()
                other.goto(f"http://127.0.0.1:{evil.server_port}/")
                outcome = other.evaluate(CROSS_SITE_ACK, url + "/api/ack")
                assert outcome == ["simple: sent", "json: blocked"], outcome
                other.close()
            finally:
                evil.shutdown()
                evil.server_close()
            from rlsar.inventory import Inventory

            inv = Inventory(db, readonly=True)
            assert [m.epc for m in inv.moves()] == ["B2"]  # still open
            inv.close()
            # "seen it there" clears the move, on the page and in the inventory
            page.locator("#moved li[data-epc=B2] button.ack").click()
            page.wait_for_selector("#map g.tag.moved", state="detached", timeout=8_000)
            assert page.locator("#map g.tag[data-epc=B2]").get_attribute("class").startswith("tag localized")
            assert "No tag has moved here." in page.inner_text("#moved")
            inv = Inventory(db, readonly=True)
            assert inv.moves() == [] and inv.moves(open_only=False)[0].cleared_by == "ack"
            inv.close()
            # a new run while the page is open: drawn within a few seconds, no reload
            _run(tmp_path, db, "later", LATER)
            page.wait_for_selector("#map g.tag[data-epc=C3]", timeout=8_000)
            assert "umbrella" in page.locator("#map g.tag[data-epc=C3] text.label").text_content()
            # a phone: 375 px wide, a tap (touch) on a dot shows the tag
            phone = browser.new_context(viewport={"width": 375, "height": 740}, has_touch=True,
                                        is_mobile=True, device_scale_factor=2).new_page()
            phone.on("pageerror", lambda e: errors.append(str(e)))
            phone.goto(url + "/")
            phone.wait_for_selector("body[data-ready=yes]", timeout=20_000)
            assert phone.evaluate("document.documentElement.scrollWidth") <= 375  # no sideways scroll
            box = phone.locator("#map").bounding_box()
            assert box["x"] >= 0 and box["x"] + box["width"] <= 375  # the whole track in view
            assert phone.locator("#map g.tag text.label").count() == 3
            phone.locator("#map g.tag[data-epc=C3] circle.touch").tap()
            phone.wait_for_selector("#card:not([hidden])", timeout=5_000)
            assert "umbrella (C3)" in phone.inner_text("#card")
            # at 375 px the search's results sit directly under the search box
            phone.fill("#search", "umbr")
            phone.wait_for_selector("#results li[data-epc=C3]", timeout=10_000)
            search_box = phone.locator("#search").bounding_box()
            gap = phone.locator("#results li").first.bounding_box()["y"] - search_box["y"]
            assert 0 < gap < 200, gap
            phone.fill("#search", "")
            # the sweater is taken away: the next run misses it; it is listed first, in its colour
            _run(tmp_path, db, "gone", GONE)
            page.wait_for_selector("#map g.tag.missing[data-epc=A1]", timeout=8_000)
            assert page.locator("#missing li").first.inner_text().startswith("sweater (A1): last at (")
            assert page.inner_text("#missing-count") == "(1)" and "1 missing" in page.inner_text("#status")
            assert page.locator("#stock-table tbody tr").first.get_attribute("data-epc") == "A1"
            assert page.locator("#map g.tag.moved").get_attribute("data-epc") == "C3"
            page.locator("#missing li[data-epc=A1]").click()
            page.wait_for_selector("#card:not([hidden])", timeout=5_000)
            card = page.inner_text("#card")
            assert "Missing:" in card and "on front table" in card, card
            assert "a fit in simulation, not on this site" in card, card
            assert re.search(r"Last heard \d+ (s|min) ago", card), card
            _screenshot(page, tmp_path, "map-desktop")
            phone.wait_for_selector("#map g.tag.missing[data-epc=A1]", timeout=8_000)
            _screenshot(phone, tmp_path, "map-phone")
            # paper: no dark header and no controls, and every item listed
            page.emulate_media(media="print")
            assert page.evaluate("getComputedStyle(document.querySelector('header')).backgroundColor"
                                 ) == "rgba(0, 0, 0, 0)"
            assert not page.locator("#search").is_visible() and not page.locator("#site").is_visible()
            assert page.locator("#stock-table tbody tr").count() == 3
            assert page.locator("#stock-table").is_visible() and page.locator("#map").is_visible()
            page.emulate_media(media="screen")
            # another track: the header counts the track chosen, not the first one
            _run(tmp_path, db, "other", Scene((SceneTag("D4", 1.5, 1.0, 0.4),)), track="aisle-4")
            page.wait_for_selector("#site option:nth-child(2)", state="attached", timeout=8_000)
            page.select_option("#site", label="store-7 / aisle-4")
            page.wait_for_selector("#map g.tag[data-epc=D4]", timeout=8_000)
            assert page.inner_text("#status").startswith("1 tag here"), page.inner_text("#status")
            page.select_option("#site", label="store-7 / aisle-3")
            page.wait_for_selector("#map g.tag[data-epc=A1]", timeout=8_000)
            assert page.inner_text("#status").startswith("3 tags here · 1 missing")
            assert errors == []
            # the token page, then the token once
            refused = page.goto(guarded_url + "/")
            assert refused.status == 401 and "/?token=YOUR-TOKEN" in page.inner_text("body")
            page.goto(guarded_url + "/?token=tablet-token-0123456789")
            page.wait_for_selector("body[data-ready=yes]", timeout=20_000)
            assert page.locator("#map g.tag").count() == 3
            browser.close()
        with pytest.raises(urllib.error.HTTPError) as refused_api:
            urllib.request.urlopen(guarded_url + "/api/tags", timeout=5)
        assert refused_api.value.code == 401
        refused_api.value.close()
    finally:
        for server in (proc, guarded):
            server.terminate()
            server.communicate(timeout=10)


def test_an_acknowledgement_sent_too_slowly_is_dropped_with_408(sqlite_db, monkeypatch):
    """A body that trickles in (a slowloris) does not hold the server: 408 after REQUEST_WAIT_S."""
    import asyncio

    from rlsar.inventory import Inventory, web

    monkeypatch.setattr(web, "REQUEST_WAIT_S", 0.3)
    inv = Inventory(sqlite_db)
    app = web.create_app(inv)
    sent: list[dict] = []

    async def receive():
        if not sent:
            sent.append({})
            return {"type": "http.request", "body": b'{"epcs": [', "more_body": True}
        await asyncio.sleep(3600)  # the rest never comes

    async def send(message):
        sent.append(message)

    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "POST",
             "scheme": "http", "path": "/api/ack", "raw_path": b"/api/ack", "query_string": b"",
             "root_path": "", "headers": [(b"host", b"127.0.0.1"),
                                          (b"content-type", b"application/json")],
             "client": ("127.0.0.1", 5000), "server": ("127.0.0.1", 8000)}
    asyncio.run(asyncio.wait_for(app(scope, receive, send), timeout=10))
    inv.close()
    start = next(m for m in sent if m.get("type") == "http.response.start")
    assert start["status"] == 408
