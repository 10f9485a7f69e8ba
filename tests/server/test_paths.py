"""Where package data is read and user data written (``server/paths.py``)."""

from __future__ import annotations

import pytest

from server import paths
from server.settings import Settings


def test_package_data_in_a_checkout_is_the_repositorys_folders():
    assert (paths.package_data("web_assets") / "index.html").is_file()
    assert (paths.default_dataset() / "manifest.json").is_file()
    assert paths.default_dataset().parent == paths.package_data("recordings")
    with pytest.raises(FileNotFoundError, match="package data 'nothing' is missing"):
        paths.package_data("nothing")


def test_the_data_folder_is_clp_home_else_the_users_data_folder(monkeypatch, tmp_path):
    monkeypatch.setenv("CLP_HOME", str(tmp_path / "home"))
    assert paths.data_home() == tmp_path / "home"
    monkeypatch.delenv("CLP_HOME")
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "share"))
    assert paths.data_home() == tmp_path / "share" / "clp-game"


def test_settings_write_under_the_data_folder_and_read_package_data(monkeypatch, tmp_path):
    monkeypatch.setenv("CLP_HOME", str(tmp_path))
    s = Settings()
    assert s.models_dir == tmp_path / "models" / "paper-protocol"
    assert s.uploads_dir == tmp_path / "uploads"
    assert s.web_assets_dir == paths.package_data("web_assets")
    assert s.dataset_dir == paths.default_dataset()


def test_numba_caches_beside_the_sources_in_a_checkout_else_in_the_cache_folder(
    monkeypatch, tmp_path
):
    monkeypatch.setenv("CLP_CACHE_DIR", str(tmp_path / "cache"))
    assert paths.is_checkout() and paths.numba_cache_dir() is None
    monkeypatch.setattr(paths, "SOURCE_ROOT", tmp_path / "site-packages")
    assert paths.numba_cache_dir() == tmp_path / "cache" / "numba"
    monkeypatch.setenv("CLP_CACHE_DIR", "off")
    assert paths.numba_cache_dir() is None
