"""Hatch build hook: the package data goes into a built wheel, not an editable install.

The landing page, the default data set and the HAProxy template live in the
repository's ``web_assets/``, ``recordings/`` and ``deploy/``. A wheel carries copies of them under
``server/_data/``, which ``server.paths`` reads; an editable install reads the
checkout's folders themselves, so it gets no copies.
"""

from __future__ import annotations

from typing import Any

from hatchling.builders.hooks.plugin.interface import BuildHookInterface

#: Repository path → path in the wheel. Only what ``clp serve`` and ``clp deploy`` need (7 MB).
PACKAGE_DATA = {
    "web_assets": "server/_data/web_assets",
    "deploy/haproxy.cfg": "server/_data/deploy/haproxy.cfg",
    "recordings/README.md": "server/_data/recordings/README.md",
    "recordings/paper-protocol": "server/_data/recordings/paper-protocol",
}


class PackageDataHook(BuildHookInterface):
    """Adds :data:`PACKAGE_DATA` to standard wheels."""

    PLUGIN_NAME = "package-data"

    def initialize(self, version: str, build_data: dict[str, Any]) -> None:
        if self.target_name == "wheel" and version == "standard":
            build_data["force_include"].update(PACKAGE_DATA)
