"""Reading scenario files (TOML) into validated :class:`~.schema.Scenario` objects.

Errors are one line naming the field and the value, e.g.
``reference.omega: field required`` or ``controllers.LADRC.wc: expected 6 values, got 5``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from pydantic import ValidationError

from ..errors import ScenarioError
from .schema import Scenario

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

_TAGGED = {"reference": "kind", "disturbance": "kind"}


@dataclass(frozen=True)
class LoadedScenario:
    """A validated scenario and the folder its relative paths are resolved against."""

    scenario: Scenario
    base_dir: Path
    source: str


def builtin_names() -> list[str]:
    """Names of the scenarios shipped with the package."""
    folder = resources.files("ladrc.scenario").joinpath("builtin")
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def builtin_text(name: str) -> str:
    """The TOML text of a built-in scenario."""
    if name not in builtin_names():
        raise ScenarioError(f"scenario: unknown built-in {name!r} (available: {', '.join(builtin_names())})")
    return resources.files("ladrc.scenario").joinpath("builtin", f"{name}.toml").read_text()


def _field_path(loc: tuple) -> str:
    parts: list[str] = []
    skip_next = False
    for i, item in enumerate(loc):
        if skip_next:
            skip_next = False
            continue
        parts.append(str(item))
        # Discriminated unions put the tag into the location: drop it.
        if item in _TAGGED and i == 0:
            skip_next = True
        if i == 1 and loc[0] == "controllers":
            skip_next = True
    return ".".join(parts) or "scenario"


def format_validation_error(exc: ValidationError, source: str) -> str:
    """One line for the first error of a pydantic ``ValidationError``."""
    err = exc.errors()[0]
    loc = tuple(err["loc"])
    typ = err["type"]
    if typ == "union_tag_invalid":
        ctx = err.get("ctx", {})
        key = ctx.get("discriminator", "kind").strip("'")
        where = ".".join(str(x) for x in loc + (key,))
        return f"{where}: expected one of {ctx.get('expected_tags')}, got {ctx.get('tag')!r}"
    if typ == "union_tag_not_found":
        key = err.get("ctx", {}).get("discriminator", "kind").strip("'")
        return f"{'.'.join(str(x) for x in loc + (key,))}: field required"
    path = _field_path(loc)
    if typ == "missing":
        return f"{path}: field required"
    if typ == "extra_forbidden":
        return f"{path}: unknown key (value {err.get('input')!r})"
    msg = err["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
        return f"{path}: {msg}"
    return f"{path}: {msg[0].lower() + msg[1:]}, got {err.get('input')!r}"


def parse_scenario(data: dict, source: str = "<dict>") -> Scenario:
    """Validate a scenario given as a dict (e.g. parsed TOML).

    Raises
    ------
    ScenarioError
        With a one-line message naming the first invalid field.
    """
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(f"{source}: {format_validation_error(exc, source)}") from None


def load_scenario_text(text: str, source: str, base_dir: Path) -> LoadedScenario:
    """Parse and validate TOML text."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML ({exc})") from None
    return LoadedScenario(parse_scenario(data, source), base_dir, source)


def load_scenario(spec: str | Path) -> LoadedScenario:
    """Load a scenario from a file path or a built-in name.

    Parameters
    ----------
    spec : str or Path
        A path to a ``.toml`` file, or a built-in name such as ``"paper-tracking"``.
    """
    p = Path(spec)
    if p.suffix == ".toml" or p.exists():
        try:
            text = p.read_text()
        except OSError as exc:
            raise ScenarioError(f"scenario: cannot read {str(p)!r} ({exc.strerror})") from None
        return load_scenario_text(text, str(p), p.resolve().parent)
    return load_scenario_text(builtin_text(str(spec)), f"builtin:{spec}", Path.cwd())
