"""The OpenAPI document, with the names the loaded model set knows.

The request models accept any well-formed action or object name, and the
routes refuse the ones the models do not know (a 422 naming them). The
document served at ``/openapi.json`` states those names as enums, so that a
client, or a generator of test requests, knows them from the schema.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

Schema = dict[str, Any]


def _named_positions(names: Sequence[str], position: Schema, *, all_required: bool) -> Schema:
    """An object mapping exactly these names (all, or at least one) to positions."""
    out: Schema = {
        "type": "object",
        "properties": {name: copy.deepcopy(position) for name in names},
        "additionalProperties": False,
    }
    if all_required:
        out["required"] = list(names)
    else:
        out["minProperties"] = 1
    return out


def _position_of(mapping: Schema) -> Schema:
    """The value schema of a ``dict[ObjectName, Vec3]`` schema."""
    (position,) = mapping["patternProperties"].values()
    return position


def _restrict(
    doc: Schema,
    actions: Sequence[str],
    objects: Sequence[str],
    scene: Mapping[str, Sequence[float]],
    reach: float,
) -> None:
    parts = doc["components"]["schemas"]
    generate = parts["GenerateRequest"]["properties"]
    generate["action"]["enum"] = list(actions)
    for branch in generate["object"]["anyOf"]:
        if branch.get("type") == "string":
            branch.pop("pattern", None)
            branch["enum"] = list(scene)
    recognize = doc["paths"]["/api/recognize"]["post"]["requestBody"]["content"]
    props = recognize["application/json"]["schema"]["properties"]
    info = {k: props["objects"][k] for k in ("title", "description") if k in props["objects"]}
    props["objects"] = {
        **_named_positions(objects, _position_of(props["objects"]), all_required=False),
        **info,
    }
    create = parts["SessionCreate"]["properties"]["objects"]
    for i, branch in enumerate(create["anyOf"]):
        if branch.get("type") == "object":
            table = _named_positions(list(scene), _position_of(branch), all_required=True)
            for name, home in scene.items():
                table["properties"][name]["prefixItems"] = [
                    {"type": "number", "minimum": c - reach, "maximum": c + reach} for c in home
                ]
            create["anyOf"][i] = table


def install(
    app: FastAPI,
    actions: Sequence[str],
    objects: Sequence[str],
    scene: Mapping[str, Sequence[float]],
    reach: float,
) -> None:
    """Serve the app's OpenAPI document with the names as enums.

    Args:
        actions: the model set's actions (``POST /api/generate``).
        objects: the model set's objects (``POST /api/recognize``).
        scene: the game table's objects and their places (generate by name,
            session objects).
        reach: how far a session may move them (``Settings.object_range_m``).
    """

    def openapi() -> Schema:
        if app.openapi_schema is None:
            doc = get_openapi(
                title=app.title,
                version=app.version,
                description=app.description,
                routes=app.routes,
            )
            _restrict(doc, actions, objects, scene, reach)
            app.openapi_schema = doc
        return app.openapi_schema

    app.openapi_schema = None
    app.openapi = openapi  # type: ignore[method-assign]
