"""Uploaded recordings: limits, names, the API, replay, and writes that survive SIGKILL."""

from __future__ import annotations

import logging
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import httpx
import numpy as np
import pytest

from clp.model_io import save_model_set
from clp.recordings import Recording, format_recording, parse_recording, read_recording
from server.cli.bench.server import stop_server
from server.game.uploads import (
    UploadConflict,
    UploadsFull,
    UploadStore,
    UploadTooLarge,
    upload_name,
)
from server.settings import REPO
from server.viewer.view import ClientView
from server.web.live import free_port


def reach(n: int = 200, dt: float = 0.01, seed: int = 0) -> Recording:
    """A wrist moving from the actor's side toward LO, with both objects seen throughout."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    s = np.linspace(0.0, 1.0, n)[:, None]
    wrist = (1 - s) * [0.4, 0.15, 0.2] + s * [0.0, -0.1, 0.0] + rng.normal(0, 1e-4, (n, 3))
    lo = np.tile([0.0, -0.15, 0.0], (n, 1))
    ro = np.tile([0.0, 0.15, 0.0], (n, 1))
    return Recording(t, wrist, {"LO": lo, "RO": ro})


def csv(rec: Recording) -> bytes:
    return format_recording(rec).encode()


def store_in(folder: Path, **limits: float) -> UploadStore:
    kw: dict = {"max_bytes": 1 << 20, "max_rows": 6000, "max_duration_s": 60.0, "max_files": 200}
    return UploadStore(folder, **{**kw, **limits})


# ---------------------------------------------------------------- the store


def test_a_saved_upload_is_the_canonical_csv_labelled_from_its_name(tmp_path):
    store = store_in(tmp_path / "up")
    raw = csv(reach()).replace(b"\n", b"\r\n").replace(b"0.01,", b"0.0100,")
    entry = store.save("R_LO_mine.csv", raw)
    assert (entry.key, entry.split, entry.label) == ("uploads/R_LO_mine", "upload", "R(LO)")
    assert entry.path.read_bytes() == csv(reach())
    assert [e.key for e in store.list()] == ["uploads/R_LO_mine"]
    rec = store.read("R_LO_mine")
    assert (rec.action, rec.object, rec.name) == ("R", "LO", "R_LO_mine")
    np.testing.assert_allclose(rec.wrist, reach().wrist, atol=1e-6)
    plain = store.save("my-take_2", raw)
    assert plain.label is None and store.get("my-take_2").action is None
    with pytest.raises(ValueError, match="unknown recording 'uploads/nope'"):
        store.get("nope")
    with pytest.raises(ValueError, match="unknown recording"):
        store.get("../up/R_LO_mine")


@pytest.mark.parametrize(
    ("content", "limits", "error", "message"),
    [
        (csv(reach(300)), {"max_bytes": 1000}, UploadTooLarge, "more than the limit of 1000 bytes"),
        (csv(reach(300)), {"max_rows": 299}, ValueError, "300 rows, more than the limit of 299"),
        (
            csv(reach(300, dt=0.1)),
            {"max_duration_s": 20.0},
            ValueError,
            "lasts 29.9 s, longer than the limit of 20 s",
        ),
        (
            b"t,wrist_x,wrist_y,wrist_z\n0,1,2,3\n0.01,1,x,3\n",
            {},
            ValueError,
            "line 3: non-numeric",
        ),
        (b"t,wrist_x\xff\n", {}, ValueError, "R_LO_1.csv: not UTF-8 text"),
        (b"", {}, ValueError, "R_LO_1.csv line 1: empty file"),
    ],
)
def test_an_upload_over_a_limit_or_malformed_is_refused_and_nothing_written(
    tmp_path, content, limits, error, message
):
    store = store_in(tmp_path / "up", **limits)
    with pytest.raises(error, match=message):
        store.save("R_LO_1.csv", content)
    assert list(tmp_path.iterdir()) == []
    assert store.list() == [] and len(store) == 0


BAD_NAMES = [
    "../x",
    "../x.csv",
    "/etc/passwd",
    "a/b",
    "..",
    ".",
    "",
    ".csv",
    ".hidden",
    "a.b",
    "a.csv.csv",
    "a\x00b",
    "a\\b",
    "..\\..\\x.csv",
    "C:x",
    "C:\\x.csv",
    "CON",
    "nul.csv",
    "a b",
    "é",
    "x\n",
    "x" * 65,
]


@pytest.mark.parametrize("name", BAD_NAMES)
def test_a_name_that_could_leave_the_folder_is_refused_and_nothing_written(tmp_path, name):
    store = store_in(tmp_path / "up")
    with pytest.raises(ValueError, match="must be 1 to 64 letters, digits, '_' or '-'"):
        store.save(name, csv(reach()))
    assert list(tmp_path.rglob("*")) == []


@pytest.mark.parametrize(
    ("name", "stored"),
    [
        ("R_LO_01.csv", "R_LO_01"),
        ("R_LO_01.CSV", "R_LO_01"),
        ("a-B_9", "a-B_9"),
        ("x" * 64, "x" * 64),
    ],
)
def test_good_names_are_stored_as_their_stem(tmp_path, name, stored):
    assert upload_name(name) == stored
    assert store_in(tmp_path).save(name, csv(reach())).path == tmp_path / f"{stored}.csv"


def test_a_stored_name_is_never_overwritten_and_a_full_store_refuses(tmp_path):
    store = store_in(tmp_path, max_files=2)
    first = store.save("R_LO_a", csv(reach(seed=1)))
    kept = first.path.read_bytes()
    with pytest.raises(UploadConflict, match="'R_LO_a' is already stored"):
        store.save("R_LO_a.csv", csv(reach(seed=2)))
    assert first.path.read_bytes() == kept
    store.save("R_LO_b", csv(reach(seed=2)))
    with pytest.raises(UploadsFull, match="already stores 2 uploaded recordings"):
        store.save("R_LO_c", csv(reach(seed=3)))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["R_LO_a.csv", "R_LO_b.csv"]


def test_a_deleted_upload_is_gone_and_its_name_free(tmp_path):
    store = store_in(tmp_path, max_files=1)
    store.save("R_LO_1.csv", csv(reach(seed=1)))
    store.delete("R_LO_1")
    assert store.list() == [] and list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="unknown recording 'uploads/R_LO_1'"):
        store.delete("R_LO_1")
    with pytest.raises(ValueError, match="unknown recording"):
        store.delete("../R_LO_1")
    store.save("R_LO_1", csv(reach(seed=2)))  # the name is free again, and the count
    assert (tmp_path / "R_LO_1.csv").read_bytes() == csv(reach(seed=2))


def test_listing_shows_only_complete_csvs_and_start_up_removes_stale_temp_files(tmp_path, caplog):
    store_in(tmp_path).save("R_LO_a", csv(reach()))
    (tmp_path / ".R_LO_b.csv.k3j2.tmp").write_bytes(csv(reach())[:100])
    (tmp_path / "notes.txt").write_text("kept")
    (tmp_path / "bad name.csv").write_text("kept")
    assert [e.name for e in store_in(tmp_path, max_files=1).list()] == ["R_LO_a"]
    assert not list(tmp_path.glob("*.tmp"))
    assert "left by an interrupted upload" in caplog.text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["R_LO_a.csv", "bad name.csv", "notes.txt"]


# ---------------------------------------------------------------- the API


@pytest.fixture
def upload_client(make_client, tmp_path):
    return make_client(uploads_dir=tmp_path / "up", max_upload_bytes=50_000, max_uploads=3)


def post(client, name: str | None, content):
    params = {} if name is None else {"name": name}
    return client.post(
        "/api/recordings", params=params, content=content, headers={"content-type": "text/csv"}
    )


def test_api_upload_is_listed_and_served_by_the_catalogue(upload_client, tmp_path):
    r = post(upload_client, "T_RO_x.csv", csv(reach()))
    assert r.status_code == 201, r.text
    assert r.json() == {
        "dataset": "uploads",
        "name": "T_RO_x",
        "split": "upload",
        "action": "T",
        "object": "RO",
        "label": "T(RO)",
    }
    listed = upload_client.get("/api/recordings").json()
    assert listed[-1] == r.json() and listed[0]["split"] == "test"
    assert upload_client.get("/api/recordings", params={"split": "upload"}).json() == [r.json()]
    assert (tmp_path / "up" / "T_RO_x.csv").read_bytes() == csv(reach())
    catalogue = upload_client.app.state.clp.catalogue
    assert catalogue.get("uploads/T_RO_x").read().label == "T(RO)"
    assert catalogue.get("paper-protocol/test/R_LO_03").label == "R(LO)"


def test_api_upload_refusals_have_their_status_and_write_nothing(upload_client, tmp_path):
    big = csv(reach(1000))
    assert len(big) > 50_000
    cases = [
        (post(upload_client, "R_LO_1", big), 413, "more than the limit of 50000 bytes"),
        (post(upload_client, "R_LO_1", iter([big])), 413, "more than the limit of 50000 bytes"),
        (post(upload_client, "../R_LO_1", csv(reach())), 422, '"loc":["query","name"]'),
        (post(upload_client, "CON", csv(reach())), 422, "not a Windows device name"),
        (post(upload_client, "R_LO_1", b"t,x\n"), 422, "R_LO_1.csv line 1"),
        (post(upload_client, "R_LO_1", b"t,wrist_x\xff\n"), 422, "R_LO_1.csv: not UTF-8 text"),
        (post(upload_client, None, csv(reach())), 422, "name"),
    ]
    for r, status, message in cases:
        assert r.status_code == status, r.text
        assert message in r.text
    assert not (tmp_path / "up").exists() and not (tmp_path / "R_LO_1.csv").exists()


def test_api_upload_limits_rows_and_duration(make_client, tmp_path):
    c = make_client(uploads_dir=tmp_path, max_request_samples=100, max_trajectory_s=1.5)
    r = post(c, "R_LO_rows", csv(reach(101, dt=0.001)))
    assert r.status_code == 422 and "101 rows, more than the limit of 100" in r.text
    r = post(c, "R_LO_long", csv(reach(100, dt=0.02)))
    assert r.status_code == 422 and "lasts 1.98 s, longer than the limit of 1.5 s" in r.text
    assert list(tmp_path.iterdir()) == []


def test_api_upload_conflict_and_full(upload_client):
    assert post(upload_client, "R_LO_1", csv(reach(seed=1))).status_code == 201
    r = post(upload_client, "R_LO_1", csv(reach(seed=2)))
    assert r.status_code == 409 and "already stored" in r.text
    assert post(upload_client, "R_LO_2", csv(reach())).status_code == 201
    assert post(upload_client, "R_LO_3", csv(reach())).status_code == 201
    r = post(upload_client, "R_LO_4", csv(reach()))
    assert r.status_code == 409 and "already stores 3 uploaded recordings" in r.text


def test_api_delete_an_upload(upload_client, tmp_path):
    assert post(upload_client, "R_LO_1", csv(reach(seed=1))).status_code == 201
    r = upload_client.delete("/api/recordings/uploads/R_LO_1")
    assert r.status_code == 204 and r.content == b""
    assert upload_client.get("/api/recordings", params={"split": "upload"}).json() == []
    assert not (tmp_path / "up" / "R_LO_1.csv").exists()
    r = upload_client.delete("/api/recordings/uploads/R_LO_1")
    assert r.status_code == 404 and "unknown recording 'uploads/R_LO_1'" in r.text
    r = upload_client.delete("/api/recordings/uploads/R_LO_1.csv")
    assert r.status_code == 422 and '"loc":["path","name"]' in r.text
    assert upload_client.delete("/api/recordings/uploads/..%2Fx").status_code == 404
    # the data sets' recordings are not uploads: there is no route to delete them
    assert upload_client.delete("/api/recordings/paper-protocol/test/R_LO_03").status_code == 404
    assert (REPO / "recordings" / "paper-protocol" / "test" / "R_LO_03.csv").is_file()
    assert post(upload_client, "R_LO_1", csv(reach(seed=2))).status_code == 201  # name free


def test_an_uploaded_recording_replays_by_its_key(make_client, tmp_path, recognized_right):
    client = make_client(uploads_dir=tmp_path)
    name = f"{recognized_right.action}_{recognized_right.object}_upload"
    assert post(client, name, csv(recognized_right)).status_code == 201
    viewer = client.app.state.clp.sessions.create("viewer")
    r = client.post(f"/api/sessions/{viewer.id}/replay", json={"recording": f"uploads/{name}"})
    assert r.status_code == 202, r.text
    deadline = time.monotonic() + 30
    while (info := client.get(f"/api/sessions/{viewer.id}").json())["last_cycle"] is None:
        assert time.monotonic() < deadline, info
        time.sleep(0.05)
    assert info["last_cycle"]["name"] == name
    assert info["last_cycle"]["truth"] == recognized_right.label
    r = client.post(f"/api/sessions/{viewer.id}/replay", json={"recording": "uploads/../x"})
    assert r.status_code == 404 and "unknown recording" in r.text


def page_view(client) -> ClientView:
    """A ``ClientView`` of the app with stand-ins for the viser handles its callbacks use."""
    view = object.__new__(ClientView)
    view.catalogue = client.app.state.clp.catalogue
    view.client = SimpleNamespace(client_id=1)
    view.mode = SimpleNamespace(value="Mocap replay")
    view.recording = SimpleNamespace(options=(), value=None)
    view.remove = SimpleNamespace(visible=False)
    return view


def test_the_page_upload_button_stores_through_the_store(make_client, tmp_path):
    """``ClientView._on_upload`` with stand-ins for its viser handles."""
    view = page_view(make_client(uploads_dir=tmp_path))
    view.upload = SimpleNamespace(value=SimpleNamespace(name="B_RO_page.csv", content=csv(reach())))
    view._on_upload()
    assert view.recording.value == "uploads/B_RO_page · B(RO)"
    assert view.recording.value in view.recording.options
    assert view._message == "Uploaded B_RO_page.csv as uploads/B_RO_page; press Play."
    assert view._recording_for(view.recording.value).label == "B(RO)"
    assert (tmp_path / "B_RO_page.csv").read_bytes() == csv(reach())
    view.upload.value = SimpleNamespace(name="../evil.csv", content=csv(reach()))
    view._on_upload()
    assert view._message.startswith("Upload refused: name '../evil.csv' must be 1 to 64")
    view.upload.value = SimpleNamespace(name="R_LO_big.csv", content=csv(reach(7000)))
    view._on_upload()
    assert "7000 rows, more than the limit of 6000" in view._message
    assert [p.name for p in tmp_path.iterdir()] == ["B_RO_page.csv"]


def test_the_page_remove_button_deletes_the_selected_upload_only(make_client, tmp_path):
    """``ClientView._on_remove`` with stand-ins for its viser handles."""
    view = page_view(make_client(uploads_dir=tmp_path))
    view.upload = SimpleNamespace(value=SimpleNamespace(name="B_RO_page.csv", content=csv(reach())))
    view._on_upload()
    assert view.remove.visible  # an upload is selected
    view._on_remove()
    assert view._message == "Removed uploads/B_RO_page."
    assert list(tmp_path.iterdir()) == []
    assert not any(o.startswith("uploads/") for o in view.recording.options)
    assert view.recording.value == view.recording.options[0]  # a data set's recording
    assert not view.remove.visible
    view._on_remove()  # nothing selected to remove: nothing happens
    assert view._message == "Removed uploads/B_RO_page."
    assert view._recording_for(view.recording.value).label is not None
    view.mode.value = "Drag the marker"
    view.recording.value = "uploads/gone · unlabelled"
    view._show_remove()
    assert not view.remove.visible  # hidden while dragging
    view.mode.value = "Mocap replay"
    view._on_remove()  # removed meanwhile elsewhere
    assert view._message == "Cannot remove: unknown recording 'uploads/gone'"


# ---------------------------------------------------------------- crashes

_WRITER = """
import sys
from pathlib import Path
from server.game.uploads import UploadStore, write_atomic
folder, run = Path(sys.argv[1]), sys.argv[2]
big, a, b = (Path(p).read_bytes() for p in sys.argv[3:6])
store = UploadStore(folder, len(big), 10**6, 1e6, 10**6)
k = 0
while True:
    for j in range(10):  # overwrites, most of the time spent writing
        write_atomic(folder / "victim.csv", a if j % 2 else b)
    store.save(f"big_{run}_{k}.csv", big)
    print(f"big_{run}_{k}", flush=True)
    k += 1
"""


def test_sigkill_during_writes_loses_nothing_and_leaves_no_visible_partial_file(tmp_path, caplog):
    folder = tmp_path / "up"
    store = store_in(folder)
    for i in range(3):
        store.save(f"R_LO_{i}", csv(reach(seed=i)))
    big = csv(reach(5000, dt=0.002, seed=9))
    a, b = csv(reach(2000, dt=0.005, seed=10)), csv(reach(2000, dt=0.005, seed=11))
    inputs = []
    for label, data in (("big", big), ("a", a), ("b", b)):
        (tmp_path / label).write_bytes(data)
        inputs.append(str(tmp_path / label))
    stored = {p.name: p.read_bytes() for p in folder.iterdir()}
    rng = np.random.default_rng(20240611)
    for run in range(6):
        writer = subprocess.Popen(
            [sys.executable, "-c", _WRITER, str(folder), str(run), *inputs],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        assert writer.stdout is not None and writer.stderr is not None
        first = writer.stdout.readline()  # killed once it has saved one
        assert first == f"big_{run}_0\n", writer.stderr.read()
        time.sleep(rng.uniform(0.05, 0.4))
        writer.send_signal(signal.SIGKILL)
        assert writer.wait(10) == -signal.SIGKILL
        done = [first.strip(), *writer.stdout.read().split()]
        writer.stdout.close()
        writer.stderr.close()
        for name, data in stored.items():
            if name != "victim.csv":
                assert (folder / name).read_bytes() == data, name
        for name in done:
            assert (folder / f"{name}.csv").is_file(), name
        for p in folder.glob("big_*.csv"):
            assert p.read_bytes() == big, p
        assert (folder / "victim.csv").read_bytes() in (a, b)
        for p in folder.glob("*.csv"):
            read_recording(p)
        assert [e.name for e in store.list()] == sorted(p.stem for p in folder.glob("*.csv"))
        stored = {p.name: p.read_bytes() for p in folder.glob("*.csv")}
    (folder / ".big_x.csv.stale.tmp").write_bytes(big[:1000])  # whatever the kills left, one more
    with caplog.at_level(logging.WARNING, logger="server.game.uploads"):
        listed = [e.name for e in UploadStore(folder).list()]
    assert listed == sorted(p.stem for p in folder.glob("*.csv"))
    assert not [p for p in folder.iterdir() if p.suffix != ".csv"]
    assert "left by an interrupted upload" in caplog.text


# ---------------------------------------------------------------- a real server killed


def start_server(env: dict[str, str], log: Path) -> tuple[subprocess.Popen, str]:
    port = free_port()
    with log.open("ab") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--no-scene"],
            cwd=REPO,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    url = f"http://127.0.0.1:{port}/"
    deadline = time.monotonic() + 120
    while True:
        assert proc.poll() is None, log.read_text()
        assert time.monotonic() < deadline, log.read_text()
        try:
            if httpx.get(url + "api/health", timeout=2).json().get("status") == "ok":
                return proc, url
        except httpx.HTTPError:
            pass
        time.sleep(0.2)


def test_a_server_killed_mid_upload_keeps_the_stored_ones_and_no_partial_file(
    tmp_path, small_model_set
):
    uploads = tmp_path / "uploads"
    env = {
        **os.environ,
        "CLP_MODELS": str(save_model_set(small_model_set, tmp_path / "models")),
        "CLP_UPLOADS_DIR": str(uploads),
        "CLP_RECOGNIZE_WORKERS": "0",
        "CLP_SCENE": "0",
    }
    log = tmp_path / "server.log"
    proc, url = start_server(env, log)
    try:
        for name, seed in (("R_LO_one", 1), ("L_RO_two", 2)):
            r = httpx.post(
                url + "api/recordings",
                params={"name": name},
                content=csv(reach(seed=seed)),
                headers={"content-type": "text/csv"},
            )
            assert r.status_code == 201, r.text
        stored = {p.name: p.read_bytes() for p in uploads.iterdir()}
        assert sorted(stored) == ["L_RO_two.csv", "R_LO_one.csv"]
        third = csv(reach(3000, seed=3))
        head = (
            f"POST /api/recordings?name=T_LO_three HTTP/1.1\r\nHost: {url[7:-1]}\r\n"
            f"Content-Type: text/csv\r\nContent-Length: {len(third)}\r\n\r\n"
        ).encode()
        port = int(url.rsplit(":", 1)[1].strip("/"))
        with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
            sock.sendall(head + third[: len(third) // 2])  # then the client goes away
        time.sleep(0.5)
        assert httpx.get(url + "api/health").json()["recordings"] > 2
        assert {p.name: p.read_bytes() for p in uploads.iterdir()} == stored
        with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
            sock.sendall(head + third[: len(third) // 2])
            time.sleep(0.5)  # the server is reading the body
            proc.send_signal(signal.SIGKILL)
            proc.wait(10)
    finally:
        stop_server(proc)
    proc, url = start_server(env, log)
    try:
        listed = httpx.get(url + "api/recordings", params={"split": "upload"}).json()
        assert [r["name"] for r in listed] == ["L_RO_two", "R_LO_one"]
        assert {p.name: p.read_bytes() for p in uploads.iterdir()} == stored
        for name, data in stored.items():
            assert parse_recording(data.decode(), name).n_samples == 200
    finally:
        stop_server(proc)


# ---------------------------------------------------------------- limits while reading


def test_the_reader_stops_at_the_first_row_or_byte_over_the_limit():
    from server.game.uploads import UploadReader

    reader = UploadReader("R_LO_1.csv", max_bytes=10_000, max_rows=3)
    reader.feed(b"t,wrist_x,wrist_y,wrist_z\n0,0,0,0\n")
    reader.feed(b"0.01,0,0,0\n0.02,0,0,0\n")
    with pytest.raises(ValueError, match="4 rows, more than the limit of 3"):
        reader.feed(b"0.03,0,0,0\n")
    reader = UploadReader("R_LO_1.csv", max_bytes=10, max_rows=3)
    with pytest.raises(UploadTooLarge, match="more than the limit of 10 bytes"):
        reader.feed(b"t,wrist_x,wrist_y")
    with pytest.raises(ValueError, match="must be 1 to 64 letters"):
        UploadReader("../x.csv", max_bytes=10, max_rows=3)


def test_a_store_counts_rows_before_parsing(tmp_path, monkeypatch):
    import server.game.uploads as uploads

    def parse(*args: object) -> None:
        raise AssertionError("parsed an upload over the row limit")

    monkeypatch.setattr(uploads, "parse_uploaded", parse)
    store = store_in(tmp_path, max_rows=100)
    with pytest.raises(ValueError, match="200 rows, more than the limit of 100"):
        store.save("R_LO_1.csv", csv(reach(200)))


def _with_wrist(rec: Recording, wrist: np.ndarray) -> bytes:
    return csv(Recording(rec.t, wrist, rec.objects))


def test_upload_values_are_checked_as_the_json_routes_check_them(upload_client, tmp_path):
    rec = reach()
    huge = rec.wrist.copy()
    huge[5, 1] = 1e300
    unseen = np.full_like(rec.wrist, np.nan)
    flat = Recording(rec.t, rec.wrist[:, :2], {k: v[:, :2] for k, v in rec.objects.items()})
    infinite = csv(rec).replace(b"\n0.05,", b"\n0.05,inf,", 1)
    cases = [
        (_with_wrist(rec, huge), "line 7: wrist coordinate 1e+300 is not a finite number"),
        (_with_wrist(rec, unseen), "the wrist is never seen"),
        (csv(flat), "a 2-D recording; the game needs x, y and z"),
    ]
    for content, message in cases:
        r = post(upload_client, "R_LO_1", content)
        assert r.status_code == 422, r.text
        assert message in r.json()["detail"][0]["msg"]
    r = post(upload_client, "R_LO_1", infinite)
    assert r.status_code == 422, r.text
    assert not (tmp_path / "up").exists()


def test_one_upload_at_a_time_per_client_and_a_few_in_all(model_set, tmp_path):
    from server.settings import Settings
    from server.web.live import LiveServer

    settings = Settings(
        scene=False, port=0, viser_port=0, recognize_workers=0, uploads_dir=tmp_path / "up"
    ).replace(max_parallel_uploads=2)
    body = csv(reach())
    headers = {"content-type": "text/csv"}
    with LiveServer(settings, model_set) as live:
        state = live.app.state.clp
        with socket.create_connection(("127.0.0.1", live.settings.port), timeout=10) as sock:
            head = (
                "POST /api/recordings?name=R_LO_a HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                f"Content-Type: text/csv\r\nContent-Length: {len(body)}\r\n\r\n"
            )
            sock.sendall(head.encode() + body[:100])
            deadline = time.monotonic() + 10
            while "127.0.0.1" not in state.uploading:
                assert time.monotonic() < deadline, "the first upload never started"
                time.sleep(0.01)
            r = httpx.post(live.url + "api/recordings?name=R_LO_b", content=body, headers=headers)
            assert r.status_code == 429 and "already has an upload in progress" in r.text
            assert r.headers["retry-after"] == "1"
            sock.sendall(body[100:])
            assert sock.recv(100).startswith(b"HTTP/1.1 201")
        deadline = time.monotonic() + 10
        while state.uploading:
            assert time.monotonic() < deadline
            time.sleep(0.01)
        state.uploading.update({"client-1", "client-2"})  # two other clients uploading
        r = httpx.post(live.url + "api/recordings?name=R_LO_b", content=body, headers=headers)
        assert r.status_code == 429 and "receiving 2 uploads, its limit" in r.text
        state.uploading.clear()
        r = httpx.post(live.url + "api/recordings?name=R_LO_b", content=body, headers=headers)
        assert r.status_code == 201, r.text
    assert sorted(p.name for p in (tmp_path / "up").iterdir()) == ["R_LO_a.csv", "R_LO_b.csv"]


def test_uploads_from_many_clients_are_paced_together(monkeypatch):
    """Every client's uploads share one turn of ``uploads_per_s``: five addresses, each
    under its own rate, still start 1/2 s apart, and a sixth beyond 2 s gets a 429."""
    import asyncio

    from fastapi import HTTPException

    from server.settings import Settings
    from server.web.routers import recordings

    state = SimpleNamespace(
        upload_turns={}, settings=Settings(client_uploads_per_s=1000.0, uploads_per_s=2.0)
    )
    slept: list[float] = []

    async def sleep(seconds: float) -> None:
        slept.append(seconds)

    monkeypatch.setattr(recordings.asyncio, "sleep", sleep)
    monkeypatch.setattr(recordings.time, "monotonic", lambda: 100.0)

    async def five_then_one() -> None:
        for i in range(5):
            await recordings._wait_for_turn(state, f"10.0.0.{i}")
        await recordings._wait_for_turn(state, "10.0.0.9")

    with pytest.raises(HTTPException) as refused:
        asyncio.run(five_then_one())
    assert slept == [0.5, 1.0, 1.5, 2.0, recordings.TARPIT_S]
    assert refused.value.status_code == 429
    assert "all clients together: at most 2 a second" in refused.value.detail


def test_settings_refuse_a_global_upload_rate_that_is_not_positive():
    from server.settings import Settings

    with pytest.raises(ValueError, match="uploads_per_s must be > 0, got 0"):
        Settings(uploads_per_s=0)
