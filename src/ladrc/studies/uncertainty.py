"""A scenario's ``[uncertainty]`` set and its members: the plants a controller is certified on.

The set (:class:`~ladrc.scenario.schema.UncertaintySpec`) is a box: ``payload_mass`` (kg, at the payload's
frame), ``mass_scale`` (the plant's link masses and inertias against the controller's model),
``delay_samples`` (the sensor's delay, integers), ``friction_scale`` (every friction coefficient), each an
interval ``[lo, hi]`` (absent: the nominal value), and ``encoder_bits`` (every member's encoder, a
``2**bits``-count one). Its members (:func:`members`) are the nominal plant, the box's corners (every
combination of the ends of the intervals with ``lo < hi``) and a seeded uniform sample of its interior.

A member is applied to the nominal scenario's resolved dict (:meth:`ladrc.scenario.Setup.resolved`: the
controllers keep the nominal design, ``b0`` resolved on the nominal plant) the way the robustness study
varies its plants (:func:`.robustness.robustness_variants`: the payload, the friction), plus the sensor's
delay and encoder; the mass scale multiplies every link's mass and inertia in the arm's URDF
(:func:`scaled_urdf_text`, the arm the plant is built on), while a controller that knows a model gets
``model_mass_scale / mass_scale`` so that its model stays the nominal one. :func:`write_member` writes a
member as a scenario file (with, for ``mass_scale != 1``, the arm's URDF with its masses scaled beside
it) that ``ladrc run`` simulates as :func:`member_setup` builds it.
"""

from __future__ import annotations

import itertools
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..robot import Robot
from ..scenario import build, parse_scenario
from ..scenario.build import Setup, load_arm
from ..scenario.load import LoadedScenario
from ..scenario.schema import UncertaintySpec
from .robustness import robustness_variants
from .sweep import _stream

#: The varied quantities, in order (a member's parameters; the keys of ``[uncertainty]`` intervals).
QUANTITIES = ("payload_mass", "mass_scale", "delay_samples", "friction_scale")
#: Bounds on the number of interior samples a certification may ask for.
MAX_INTERIOR = 4096


@dataclass(frozen=True)
class Member:
    """One plant of the set.

    Attributes
    ----------
    kind : {"nominal", "corner", "interior"}
    index : int
        Its place in :func:`members`' list.
    payload_mass : float, kg
    mass_scale : float
        The plant's link masses over the controller's model's.
    delay_samples : int
    friction_scale : float
    encoder_counts : int or None
        Counts per revolution (``None``: an ideal encoder).
    """

    kind: str
    index: int
    payload_mass: float
    mass_scale: float
    delay_samples: int
    friction_scale: float
    encoder_counts: int | None

    def values(self) -> dict:
        """The member's parameters as a plain dict (JSON, the certificate's worst member)."""
        return {"payload_mass": self.payload_mass, "mass_scale": self.mass_scale,
                "delay_samples": self.delay_samples, "friction_scale": self.friction_scale,
                "encoder_counts": self.encoder_counts}

    def label(self) -> str:
        """``corner 3 (payload_mass 1 kg, mass_scale 1.3, delay 1, friction_scale 1, encoder 65536)``."""
        enc = "ideal" if self.encoder_counts is None else str(self.encoder_counts)
        return (f"{self.kind} {self.index} (payload_mass {self.payload_mass:g} kg, mass_scale {self.mass_scale:g}, "
                f"delay {self.delay_samples} samples, friction_scale {self.friction_scale:g}, encoder {enc})")


def nominal_member(resolved: dict) -> Member:
    """The nominal plant of a resolved scenario as a :class:`Member` (index 0)."""
    sens = resolved["sensors"]
    return Member("nominal", 0, float(resolved["robot"]["payload_mass"]), 1.0, int(sens.get("delay_samples", 0)),
                  1.0, sens.get("encoder_counts"))


def members(resolved: dict, uncertainty: UncertaintySpec | None, *, interior: int = 16, seed: int = 0) -> list[Member]:
    """The nominal plant, the corners of the set and ``interior`` seeded samples of its inside.

    Parameters
    ----------
    resolved : dict
        The nominal scenario (:meth:`~ladrc.scenario.Setup.resolved`).
    uncertainty : UncertaintySpec or None
        ``None``: the nominal plant alone.
    interior : int
        Uniform draws inside the box (``delay_samples``: uniform over its integers), 0 to
        :data:`MAX_INTERIOR`; none when no interval is wider than a point.
    seed : int
        Each quantity draws from its own stream (:func:`.sweep._stream`): the same seed, the same members.

    Returns
    -------
    list of Member
        Nominal first (index 0), then the corners (``2**k`` for ``k`` intervals with ``lo < hi``), then the
        interior samples.
    """
    if not 0 <= interior <= MAX_INTERIOR:
        raise ValueError(f"interior: expected 0 to {MAX_INTERIOR} samples, got {interior}")
    nom = nominal_member(resolved)
    if uncertainty is None:
        return [nom]
    enc = nom.encoder_counts if uncertainty.encoder_bits is None else 2 ** uncertainty.encoder_bits
    base = {"payload_mass": nom.payload_mass, "mass_scale": 1.0, "delay_samples": nom.delay_samples,
            "friction_scale": 1.0}
    ranges = {k: getattr(uncertainty, k) for k in QUANTITIES if getattr(uncertainty, k) is not None}
    fixed = {**base, **{k: r[0] for k, r in ranges.items() if r[0] == r[1]}}
    wide = [k for k, r in ranges.items() if r[0] < r[1]]

    def member(kind: str, values: dict) -> Member:
        v = {**fixed, **values}
        return Member(kind, 0, float(v["payload_mass"]), float(v["mass_scale"]), int(v["delay_samples"]),
                      float(v["friction_scale"]), enc)

    out = [nom]
    for ends in itertools.product(*[(ranges[k][0], ranges[k][1]) for k in wide]):
        out.append(member("corner", dict(zip(wide, ends))))
    if wide and interior:
        draws = {}
        for k in wide:
            lo, hi = ranges[k]
            u = _stream(seed, f"uncertainty.{k}", interior)
            draws[k] = (lo + np.minimum(np.floor(u * (hi - lo + 1)), hi - lo)).astype(int) if k == "delay_samples" \
                else lo + u * (hi - lo)
        for i in range(interior):
            out.append(member("interior", {k: draws[k][i] for k in wide}))
    return [Member(m.kind, i, m.payload_mass, m.mass_scale, m.delay_samples, m.friction_scale, m.encoder_counts)
            for i, m in enumerate(out)]


def member_scenario(resolved: dict, member: Member) -> dict:
    """The resolved scenario dict of ``member`` (without ``[uncertainty]``; the arm's link masses are
    scaled where it is built, :func:`member_setup`): payload and friction as the robustness study sets
    them, the sensor's delay and encoder, and ``model_mass_scale / mass_scale`` for every controller that
    has one (its model stays the nominal arm's)."""
    d = robustness_variants(resolved, "payload_mass", member.payload_mass)
    if member.friction_scale != 1.0:
        d = robustness_variants(d, "friction_scale", member.friction_scale)
    d.pop("uncertainty", None)
    d["sensors"]["delay_samples"] = int(member.delay_samples)
    if member.encoder_counts is None:
        d["sensors"].pop("encoder_counts", None)
    else:
        d["sensors"]["encoder_counts"] = int(member.encoder_counts)
    if member.mass_scale != 1.0:
        for c in d["controllers"].values():
            if "model_mass_scale" in c:
                c["model_mass_scale"] = float(c["model_mass_scale"]) / member.mass_scale
    return d


def member_setup(resolved: dict, member: Member, arm: Robot, base_dir: Path, source: str,
                 arms: dict | None = None) -> Setup:
    """The :class:`~ladrc.scenario.build.Setup` of ``member``: :func:`member_scenario` built on ``arm`` (the
    nominal arm ``[robot]`` loads, :func:`ladrc.scenario.build.load_arm`), or, when ``mass_scale != 1``, on
    the arm loaded from :func:`scaled_urdf_text` of its URDF (the file :func:`write_member` writes, so that
    ``ladrc run`` of it builds the same plant bit for bit). ``arms``: a cache ``{mass_scale: Robot}``."""
    d = member_scenario(resolved, member)
    links = arm if member.mass_scale == 1.0 else None
    if links is None and arms is not None:
        links = arms.get(member.mass_scale)
    if links is None:
        links = scaled_arm(resolved, member.mass_scale)
        if arms is not None:
            arms[member.mass_scale] = links
    return build(LoadedScenario(parse_scenario(d, f"{source} ({member.kind} {member.index})"), base_dir, source),
                 links=links)


def member_substeps(members: list[Member], setups: list[Setup]) -> list[Setup]:
    """``setups`` (the members', in order) with ``simulation.substeps = "auto"`` resolved: once per distinct
    plant of the nominal member and the corners (members that differ only in their sensor, delay or
    encoder, share a plant and its count), and every interior member given the largest of those
    counts (inside the box; more RK4 steps per sample only integrate more finely), which spares one
    pilot integration (:func:`ladrc.simulation.plant.auto_substeps`) per interior member. A member with
    a set count keeps it."""
    import dataclasses

    counts: dict = {}
    ks: list = []
    for m, s in zip(members, setups):
        sim = s.scenario.simulation
        if sim.substeps != "auto":
            ks.append(int(sim.substeps))
            continue
        if m.kind == "interior":
            ks.append(None)
            continue
        key = (m.payload_mass, m.mass_scale, m.friction_scale)
        if key not in counts:
            counts[key] = s.timing.substeps
        ks.append(counts[key])
    top = max(counts.values()) if counts else None
    out = []
    for s, k in zip(setups, ks):
        k = top if k is None else k
        sim = s.scenario.simulation
        out.append(s if sim.substeps == k else dataclasses.replace(
            s, scenario=s.scenario.model_copy(update={"simulation": sim.model_copy(update={"substeps": int(k)})})))
    return out


def _urdf_text(resolved: dict) -> str:
    from ..robot.model import builtin_urdf_text

    rob = resolved["robot"]
    return Path(rob["urdf"]).read_text() if "urdf" in rob else builtin_urdf_text(rob["model"])


def scaled_arm(resolved: dict, scale: float) -> Robot:
    """The arm of a resolved scenario with every link's mass and inertia times ``scale``, loaded from
    :func:`scaled_urdf_text` (its ``controlled`` and ``locked`` joints kept)."""
    from ..robot.model import load_urdf_string

    rob = resolved["robot"]
    return load_urdf_string(scaled_urdf_text(_urdf_text(resolved), scale), source=f"mass_scale {scale:g}",
                            controlled=rob.get("controlled"), locked=rob.get("locked"))


def nominal_arm(setup: Setup) -> Robot:
    """The arm ``setup``'s ``[robot]`` loads, before payload, friction and drives."""
    return load_arm(setup.scenario.robot, setup.base_dir)


def scaled_urdf_text(text: str, scale: float) -> str:
    """A URDF's text with every link's ``<mass value>`` and ``<inertia>`` moments times ``scale``
    (centres of mass kept): the arm :func:`ladrc.scenario.build.scaled_links` makes, to rounding, as a file."""
    root = ET.fromstring(text)
    for inertial in root.iter("inertial"):
        mass = inertial.find("mass")
        if mass is not None and "value" in mass.attrib:
            mass.set("value", repr(float(mass.get("value")) * scale))
        inertia = inertial.find("inertia")
        if inertia is not None:
            for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
                if key in inertia.attrib:
                    inertia.set(key, repr(float(inertia.get(key)) * scale))
    return ET.tostring(root, encoding="unicode")


def write_member(folder: Path, stem: str, resolved: dict, member: Member, description: str,
                 substeps: int | None = None) -> Path:
    """Write ``member`` as the scenario ``folder/stem.toml`` (and, when ``mass_scale != 1``, the scaled arm
    ``folder/stem.urdf`` it names) that ``ladrc run`` simulates as :func:`member_setup` builds it (with
    ``substeps``: that ``simulation.substeps``, the count :func:`member_substeps` gave it). Returns the
    scenario's path."""
    from ..escaping import toml_document
    from ..files import write_output

    d = member_scenario(resolved, member)
    d["description"] = description
    if substeps is not None:
        d["simulation"] = {**d.get("simulation", {}), "substeps": int(substeps)}
    rob = d["robot"]
    if member.mass_scale != 1.0:
        urdf = folder / f"{stem}.urdf"
        write_output(urdf, scaled_urdf_text(_urdf_text(resolved), member.mass_scale))
        rob.pop("model", None)
        rob["urdf"] = urdf.name
    path = folder / f"{stem}.toml"
    return write_output(path, toml_document(d))


__all__ = ["Member", "QUANTITIES", "MAX_INTERIOR", "members", "member_scenario", "member_setup", "member_substeps",
           "nominal_arm",
           "nominal_member", "scaled_arm", "scaled_urdf_text", "write_member"]
