"""Content types and charsets: JSON routes take application/json in UTF-8, uploads text/csv;
anything else is refused before it does anything (no cross-site "simple" request works)."""

from __future__ import annotations

import json

import pytest

GENERATE = {"action": "R", "object": "LO", "start": {"x": [0.4, 0.0, 0.1]}}


@pytest.fixture
def up_client(make_client, tmp_path):
    return make_client(uploads_dir=tmp_path / "up")


def _csv() -> bytes:
    return b"t,wrist_x,wrist_y,wrist_z\n0,0.4,0,0.1\n0.01,0.4,0,0.1\n"


@pytest.mark.parametrize("content_type", [None, "text/plain", "application/x-www-form-urlencoded"])
def test_json_routes_refuse_other_content_types_with_415(client, content_type):
    headers = {} if content_type is None else {"content-type": content_type}
    for path, body in [
        ("/api/sessions", b""),
        ("/api/sessions", b"{}"),
        ("/api/generate", json.dumps(GENERATE).encode()),
        ("/api/recognize", b'{"t": [0, 0.01], "wrist": [null, null]}'),
    ]:
        r = client.post(path, content=body, headers=headers)
        assert r.status_code == 415, (path, r.text)
        assert f"POST {path} takes application/json" in r.json()["detail"]
    assert client.get("/api/sessions").json()["open"] == 0  # none was opened
    assert client.post("/api/sessions", json={}).status_code == 201
    assert client.post("/api/generate", json=GENERATE).status_code == 200


def test_uploads_take_text_csv_only(up_client, tmp_path):
    for content_type in (None, "text/plain", "application/json", "multipart/form-data"):
        headers = {} if content_type is None else {"content-type": content_type}
        r = up_client.post("/api/recordings?name=R_LO_1", content=_csv(), headers=headers)
        assert r.status_code == 415 and "takes text/csv" in r.json()["detail"], r.text
    assert not (tmp_path / "up").exists()
    headers = {"content-type": "text/csv; charset=utf-8"}
    r = up_client.post("/api/recordings?name=R_LO_1", content=_csv(), headers=headers)
    assert r.status_code == 201, r.text


@pytest.mark.parametrize("path", ["/api/sessions", "/api/generate", "/api/recognize"])
@pytest.mark.parametrize("encoding", ["utf-16", "utf-16-le", "utf-32", "utf-32-be"])
def test_one_charset_rule_for_every_json_route(client, path, encoding):
    body = json.dumps({} if path == "/api/sessions" else GENERATE).encode(encoding)
    r = client.post(path, content=body, headers={"content-type": "application/json"})
    assert r.status_code == 400, r.text
    assert "not JSON in UTF-8" in r.json()["detail"]
    headers = {"content-type": f"application/json; charset={encoding}"}
    r = client.post(path, content=b"{}", headers=headers)
    assert r.status_code == 400 and f"got charset {encoding!r}" in r.json()["detail"]
    assert client.get("/api/sessions").json()["open"] == 0
