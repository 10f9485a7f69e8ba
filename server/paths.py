"""Where the program reads its package data and where it writes.

Package data is read-only and ships with the package: the landing page's files
(``web_assets``), the default data set (``recordings/paper-protocol``) and the
HAProxy template of ``clp deploy`` (``deploy/haproxy.cfg``). In an installed
wheel they sit in ``server/_data/`` (copied there from the repository's
``web_assets/``, ``recordings/`` and ``deploy/`` when the wheel is built); in a
source checkout they are those folders themselves.

Everything the program writes goes to one data folder, :func:`data_home`:
``$CLP_HOME`` if set, else the user's data folder ``$XDG_DATA_HOME/clp-game``
(``~/.local/share/clp-game``). It holds ``models/`` (the model set ``clp serve``
trains on first use) and ``uploads/`` (recordings uploaded to the game). A
user folder rather than the working directory: a model set takes 15–30 s to
train and is then found from whatever folder ``clp serve`` starts in, and
starting it leaves nothing behind there. Never inside the installed package.

Caches that can be rebuilt (the compiled MuJoCo scene, and numba's compiled
kernels when an installed ``clp`` runs) go to :func:`cache_dir`:
``$CLP_CACHE_DIR``, else ``$XDG_CACHE_HOME/clp-game`` (``~/.cache/clp-game``);
``CLP_CACHE_DIR=off`` disables them.
"""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path

#: The folder holding ``server/``: the repository root in a source checkout.
SOURCE_ROOT = Path(__file__).resolve().parents[1]

#: Name of the folders under the user's data and cache folders.
APP_NAME = "clp-game"


def package_data(name: str) -> Path:
    """The packaged folder ``name`` (``"web_assets"``, ``"recordings"`` or ``"deploy"``).

    Raises:
        FileNotFoundError: neither the installed copy nor a source checkout has it.
    """
    installed = files("server") / "_data" / name
    if isinstance(installed, Path) and installed.is_dir():
        return installed
    checkout = SOURCE_ROOT / name
    if checkout.is_dir():
        return checkout
    raise FileNotFoundError(f"package data {name!r} is missing: reinstall clp-game")


def default_dataset() -> Path:
    """The data set the default models are trained from and the game replays."""
    return package_data("recordings") / "paper-protocol"


def data_home() -> Path:
    """The folder everything the program writes goes to (``$CLP_HOME``)."""
    configured = os.environ.get("CLP_HOME")
    if configured:
        return Path(configured).expanduser()
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / APP_NAME


def is_checkout() -> bool:
    """Whether the code runs from a source checkout (an editable install) rather than a wheel."""
    return (SOURCE_ROOT / "pyproject.toml").is_file()


def numba_cache_dir() -> Path | None:
    """Where an installed ``clp`` keeps numba's compiled kernels, instead of the package.

    None in a source checkout, where numba keeps them beside the sources
    (``clp/__pycache__``, shared with the tests), or when caches are off.
    """
    folder = cache_dir()
    return None if folder is None or is_checkout() else folder / "numba"


def cache_dir() -> Path | None:
    """Folder of the rebuildable caches, or None when disabled (``CLP_CACHE_DIR=off``)."""
    configured = os.environ.get("CLP_CACHE_DIR")
    if configured is not None:
        return None if configured.lower() in ("", "0", "off", "none") else Path(configured)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / APP_NAME
