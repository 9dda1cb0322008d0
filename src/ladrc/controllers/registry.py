"""The controller types, registered in one place.

Every part of the package that must know what kind of controller it holds (the
simulators, the compiled engine, the scenario builder, the reports) asks this
registry instead of testing classes or attributes. An entry says:

* ``name``: the scenario's ``type = "..."`` and ``SimulationResult.kind``;
* ``cls``: the class (its ``update``/``reset`` contract, its ``params`` and
  ``_state`` arrays);
* ``sample``: the per-sample function (in Numba's subset, see :mod:`ladrc._subset`)
  that ``cls.update`` calls and the studies' batch kernel compiles, with the signature
  of :func:`~.ladrc.ladrc_sample` (the single-run kernel calls LADRC's parts,
  :func:`~.ladrc.ladrc_observe` and :func:`~.ladrc.ladrc_law`, itself, for its model modes);
* ``code``: its number in the compiled kernel (the position in :data:`CONTROLLER_TYPES`);
* ``observer``: whether it has a LESO whose ``z``, ``f`` and ``b0`` are logged.

Adding a type: ``docs/controllers.md``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from .ladrc import LADRC, ladrc_sample
from .pid import PID, pid_sample


@dataclass(frozen=True)
class ControllerType:
    """One registered controller type (see the module doc)."""

    name: str
    cls: type
    sample: Callable
    observer: bool

    @property
    def code(self) -> int:
        """The type's number in the compiled kernel."""
        return CONTROLLER_TYPES.index(self)


#: Every controller type, in kernel-code order (:func:`register` appends).
CONTROLLER_TYPES: tuple[ControllerType, ...] = (
    ControllerType("ladrc", LADRC, ladrc_sample, observer=True),
    ControllerType("pid", PID, pid_sample, observer=False),
)
LADRC_CODE, PID_CODE = 0, 1


def register(entry: ControllerType) -> ControllerType:
    """Add a controller type (e.g. from a plug-in module; the built-in ones are listed above).

    Raises
    ------
    ValueError
        A type of that name or class is already registered.
    """
    global CONTROLLER_TYPES
    for t in CONTROLLER_TYPES:
        if t.name == entry.name or t.cls is entry.cls:
            raise ValueError(f"controller type {entry.name!r}: already registered as {t.name!r} ({t.cls.__name__})")
    CONTROLLER_TYPES = CONTROLLER_TYPES + (entry,)
    return entry


def controller_types() -> tuple[ControllerType, ...]:
    """Every registered controller type, in kernel-code order."""
    return CONTROLLER_TYPES


def controller_type(controller: object) -> ControllerType | None:
    """The registered type of ``controller`` (exactly its class; a subclass is not assumed to keep
    the per-sample function), or ``None``."""
    for entry in CONTROLLER_TYPES:
        if type(controller) is entry.cls:
            return entry
    return None


def type_named(name: str) -> ControllerType:
    """The registered type called ``name`` (``"ladrc"``, ``"pid"``).

    Raises
    ------
    KeyError
        No such type.
    """
    for entry in CONTROLLER_TYPES:
        if entry.name == name:
            return entry
    raise KeyError(f"no controller type {name!r} (known: {', '.join(t.name for t in CONTROLLER_TYPES)})")


def is_observer_kind(kind: str) -> bool:
    """True when results of controller type ``kind`` carry the observer's ``z``, ``f`` and ``b0``."""
    return type_named(kind).observer
