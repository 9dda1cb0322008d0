"""``ladrc certify``: does a controller hold on every plant of the scenario's ``[uncertainty]`` set?

For each controller (docs/certify.md):

1. **Coupled stability along the whole reference**, at the nominal plant and the set's corners
   (:func:`.uncertainty.members`): the slowest mode's ``Re(s)`` of the frozen-time linearized loop
   (:func:`ladrc.analysis.coupled.loop_at`, what ``ladrc analyze`` uses) at the start pose and at poses
   refined where the eigenvalues move (:func:`ladrc.analysis.along.stability_along`).
2. **A Monte Carlo over the set**: every member (nominal, corners, seeded interior) simulated, on the batch
   kernel's lanes where they can share a call (:func:`.batch.run_lanes`), else on the single-run kernel
   (``engine="pinocchio"``: the Python reference loop).
3. **The worst numbers**: summed rms error (rad), peak ``|tau|`` over the torque limit, share of samples at
   the torque limit, peak ``|v|`` over the velocity limit (:mod:`ladrc.analysis.limits`), each with the
   member that gave it.
4. **The exported C** against the Python controller on the nominal plant (:func:`ladrc.export.verify.verify_c`).

It holds (:attr:`ControllerCertificate.holds`) when every criterion of :class:`Criteria` does; each failed
criterion is one line of :attr:`ControllerCertificate.failures`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..analysis import rms_error
from ..analysis.along import COARSE_STEP, MIN_STEP, THRESHOLD, PoseLimitError, stability_along
from ..analysis.coupled import start_pose_stability
from ..analysis.limits import saturated_share, speed_ratio
from ..errors import InputError
from ..scenario.build import Setup
from .uncertainty import MAX_INTERIOR, Member, member_setup, member_substeps, members, nominal_arm

#: The most members a certification runs: the nominal plant, 2**4 corners and the interior's bound.
MAX_MEMBERS = 1 + 2 ** 4 + MAX_INTERIOR


@dataclass(frozen=True)
class Criteria:
    """What a certificate requires (defaults: the issue's done-when).

    Attributes
    ----------
    nominal_rms_sum : float, rad
        Summed rms error on the nominal plant, at most.
    worst_rms_sum : float, rad
        Summed rms error on every member, at most.
    saturated_share : float
        Share of samples at the torque limit on any joint of any member, at most.
    speed_ratio : float
        Peak ``|v| / v_max`` on any joint of any member, at most.
    c_exact : bool
        Require the exported C to match the Python controller.
    """

    nominal_rms_sum: float = 1e-3
    worst_rms_sum: float = 1e-2
    saturated_share: float = 0.01
    speed_ratio: float = 1.0
    c_exact: bool = True


@dataclass(frozen=True)
class MemberRun:
    """One controller's run on one member.

    Attributes
    ----------
    member : Member
    rms_sum : float, rad
        Summed rms error (``inf`` when it diverged).
    torque_ratio, saturated, speed : float
        Largest over the joints of peak ``|tau| / tau_max``, the share of samples at the limit, and peak
        ``|v| / v_max`` (0 on joints without a limit; ``inf`` when it diverged).
    torque_joint, saturated_joint, speed_joint : int
        The joints (1-based) that gave them.
    diverged : str or None
    """

    member: Member
    rms_sum: float
    torque_ratio: float
    saturated: float
    speed: float
    torque_joint: int
    saturated_joint: int
    speed_joint: int
    diverged: str | None = None


def member_run(member: Member, setup: Setup, result) -> MemberRun:
    """The :class:`MemberRun` of a :class:`~ladrc.simulation.SimulationResult` on ``member``'s setup."""
    if result.diverged:
        return MemberRun(member, math.inf, math.inf, math.inf, math.inf, 0, 0, 0, str(result.diverged))
    lim = setup.torque_limit
    peak = np.abs(result.tau).max(axis=0) if result.tau.shape[0] else np.zeros(setup.n)
    tr = np.zeros(setup.n) if lim is None else np.where(np.isfinite(lim), peak / np.where(np.isfinite(lim), lim, 1.0), 0.0)
    sat = saturated_share(result.tau, lim)
    sp = speed_ratio(result.v, setup.robot.velocity_limit)
    return MemberRun(member, float(np.sum(rms_error(result))), float(tr.max()), float(sat.max()), float(sp.max()),
                     int(tr.argmax()) + 1, int(sat.argmax()) + 1, int(sp.argmax()) + 1)


@dataclass(frozen=True)
class StabilityCheck:
    """The coupled loop of one controller on one member: the worst pose.

    Attributes
    ----------
    member : Member
    max_real_s : float, 1/s
        The largest ``Re(s)`` over the start pose and the refined poses.
    t : float, s
        Where (``nan``: the start pose).
    joint : int
        The mode's mostly-involved joint (1-based).
    poses : int
        Poses evaluated (the start pose included).
    unstable_s : float, s
        Total length of the refined intervals whose both ends are unstable (a lower bound of the
        unstable time).
    """

    member: Member
    max_real_s: float
    t: float
    joint: int
    poses: int
    unstable_s: float


def stability_check(setup: Setup, member: Member, name: str, *, coarse_step: float = COARSE_STEP,
                    min_step: float = MIN_STEP, threshold: float = THRESHOLD) -> StabilityCheck:
    """:func:`ladrc.analysis.coupled.start_pose_stability` and :func:`ladrc.analysis.along.stability_along`
    of controller ``name`` on ``setup`` (``member``'s), reduced to the worst pose."""
    start = start_pose_stability(setup, name)
    along, joints = stability_along(setup, name, coarse_step=coarse_step, min_step=min_step, threshold=threshold)
    bad = (along.value[:-1] >= 0) & (along.value[1:] >= 0)
    unstable = float(np.sum(np.diff(along.t)[bad]))
    k = along.worst
    if start.max_real_s >= along.value[k]:
        return StabilityCheck(member, float(start.max_real_s), math.nan, start.worst_joint, along.t.size + 1, unstable)
    return StabilityCheck(member, float(along.value[k]), float(along.t[k]), int(joints[k]), along.t.size + 1, unstable)


@dataclass
class ControllerCertificate:
    """One controller's certificate (see the module doc)."""

    name: str
    stability: list[StabilityCheck]
    runs: list[MemberRun]
    c: object  # ladrc.export.verify.CCheck or None (not checked)
    criteria: Criteria
    failures: list[str] = field(default_factory=list)

    @property
    def worst_stability(self) -> StabilityCheck:
        return max(self.stability, key=lambda s: s.max_real_s)

    @property
    def stable(self) -> bool:
        return all(s.max_real_s < 0 for s in self.stability)

    @property
    def nominal(self) -> MemberRun:
        return self.runs[0]

    def worst(self, key: str) -> MemberRun:
        """The run with the largest ``key`` (``"rms_sum"``, ``"torque_ratio"``, ``"saturated"``, ``"speed"``)."""
        return max(self.runs, key=lambda r: getattr(r, key))

    @property
    def c_exact(self) -> bool:
        return bool(self.c is not None and self.c.exact)

    @property
    def holds(self) -> bool:
        return not self.failures

    def judge(self) -> None:
        """Fill :attr:`failures`: one line per failed criterion."""
        cr, out = self.criteria, []
        w = self.worst_stability
        if not self.stable:
            where = "the start pose" if math.isnan(w.t) else f"t = {w.t:.4g} s"
            out.append(f"{self.name}: the coupled loop is unstable: Re(s) = {w.max_real_s:+.4g} 1/s at {where} "
                       f"(mostly joint {w.joint}) on {w.member.label()}")
        diverged = [r for r in self.runs if r.diverged]
        if diverged:
            out.append(f"{self.name}: diverged on {len(diverged)} of {len(self.runs)} members, first on "
                       f"{diverged[0].member.label()}: {diverged[0].diverged}")
        if not self.nominal.rms_sum <= cr.nominal_rms_sum:
            out.append(f"{self.name}: nominal summed rms error {self.nominal.rms_sum:.4g} rad > "
                       f"{cr.nominal_rms_sum:g} rad")
        r = self.worst("rms_sum")
        if not r.rms_sum <= cr.worst_rms_sum and not r.diverged:
            out.append(f"{self.name}: worst summed rms error {r.rms_sum:.4g} rad > {cr.worst_rms_sum:g} rad on "
                       f"{r.member.label()}")
        r = self.worst("saturated")
        if not r.saturated <= cr.saturated_share and not r.diverged:
            out.append(f"{self.name}: the torque is at its limit in {100 * r.saturated:.3g} % of the samples on joint "
                       f"{r.saturated_joint} (> {100 * cr.saturated_share:g} %) on {r.member.label()}")
        r = self.worst("speed")
        if not r.speed <= cr.speed_ratio and not r.diverged:
            out.append(f"{self.name}: joint {r.speed_joint} reaches {r.speed:.3g}x its velocity limit "
                       f"(> {cr.speed_ratio:g}) on {r.member.label()}")
        if cr.c_exact and not self.c_exact:
            why = "not checked" if self.c is None else (self.c.reason or
                                                       f"max error {self.c.max_error:.3g} of full scale, "
                                                       f"not {self.c.criterion}")
            out.append(f"{self.name}: the exported C does not match the Python controller ({why})")
        self.failures = out

    def contract(self) -> dict:
        """The ``--json`` object of this controller (the issue's keys and types)."""
        return {"stable": bool(self.stable), "worst_max_real_s": float(self.worst_stability.max_real_s),
                "nominal_rms_sum": float(self.nominal.rms_sum), "worst_rms_sum": float(self.worst("rms_sum").rms_sum),
                "worst_torque_ratio": float(self.worst("torque_ratio").torque_ratio),
                "saturated_share": float(self.worst("saturated").saturated),
                "worst_speed_ratio": float(self.worst("speed").speed), "c_exact": self.c_exact}

    def to_dict(self) -> dict:
        """Everything: the contract, the worst member of each criterion, the C check, the failures."""
        w = self.worst_stability

        def run(r: MemberRun, value: str, joint: str | None) -> dict:
            d = {"member": r.member.kind, "index": r.member.index, "values": r.member.values(),
                 "value": float(getattr(r, value))}
            if joint is not None:
                d["joint"] = getattr(r, joint)
            return d

        return {**self.contract(), "holds": self.holds, "failures": list(self.failures),
                "worst": {"stability": {"member": w.member.kind, "index": w.member.index, "values": w.member.values(),
                                        "max_real_s": w.max_real_s, "t": None if math.isnan(w.t) else w.t,
                                        "joint": w.joint},
                          "rms_sum": run(self.worst("rms_sum"), "rms_sum", None),
                          "torque_ratio": run(self.worst("torque_ratio"), "torque_ratio", "torque_joint"),
                          "saturated_share": run(self.worst("saturated"), "saturated", "saturated_joint"),
                          "speed_ratio": run(self.worst("speed"), "speed", "speed_joint")},
                "poses": sum(s.poses for s in self.stability),
                "c": None if self.c is None else self.c.to_dict()}


@dataclass
class Certificate:
    """A scenario's certificate: its members and each controller's :class:`ControllerCertificate`."""

    scenario: str
    members: list[Member]
    criteria: Criteria
    controllers: dict[str, ControllerCertificate]
    engine: str
    settings: dict

    @property
    def holds(self) -> bool:
        return all(c.holds for c in self.controllers.values())

    @property
    def failures(self) -> list[str]:
        return [line for c in self.controllers.values() for line in c.failures]

    def contract(self) -> dict:
        """``{"controllers": {NAME: {...}}}``: the object ``ladrc certify --json`` prints last."""
        return {"controllers": {n: c.contract() for n, c in self.controllers.items()}}

    def to_dict(self) -> dict:
        from dataclasses import asdict

        return {"scenario": self.scenario, "holds": self.holds, "engine": self.engine, "settings": self.settings,
                "criteria": asdict(self.criteria), "members": [m.values() | {"kind": m.kind, "index": m.index}
                                                               for m in self.members],
                "controllers": {n: c.to_dict() for n, c in self.controllers.items()}}


def _run_members(setups: Sequence[Setup], name: str, engine: str, lanes: bool, arm,
                 say: Callable[[str], None]) -> list:
    """Controller ``name``'s result on every setup, in order: the compiled kernels (the batch kernel's
    lanes with ``lanes`` where runs can share a call, :func:`.tune.run_prepared`; the other runs on the
    single-run kernel, on a thread per core), or the Pinocchio loop. ``say(what)`` before each block of
    runs."""
    from ..scenario import run_setup

    if engine == "pinocchio":
        out = []
        for i, s in enumerate(setups):
            say(f"{name}: Monte Carlo, member {i + 1} of {len(setups)} (pinocchio)")
            out.append(run_setup(s, controllers=[name], engine="pinocchio")[name])
        return out
    from concurrent.futures import ThreadPoolExecutor

    from ..compiled.batch import available_cores
    from ..compiled.layout import LANES
    from .batch import Template, _kernel, _prepare_one, lanes_kernel
    from .tune import run_prepared

    tmpl = Template(arm, share_tables=False)
    batch = lanes_kernel() if lanes else None
    threads = max(1, int(available_cores()))
    closed_loop = _kernel(threads)
    out: list = []
    with ThreadPoolExecutor(max_workers=threads) as pool:  # the kernels release the GIL
        for a in range(0, len(setups), 2 * LANES):  # a block at a time: the logs of 2 LANES runs at most in memory
            block = setups[a:a + 2 * LANES]
            say(f"{name}: Monte Carlo, members {a + 1}-{a + len(block)} of {len(setups)} "
                f"({'lanes' if lanes else 'compiled'}, {threads} threads)")
            prepared = [_prepare_one(s, name, tmpl, []) for s in block]
            ready = [p for p in prepared if p is not None]
            results = iter(run_prepared(ready, closed_loop, batch, lambda f, xs: list(pool.map(f, xs))))
            for s, p in zip(block, prepared):
                out.append(next(results) if p is not None else run_setup(s, controllers=[name], engine="compiled")[name])
    return out


def certify(setup: Setup, *, controllers: Sequence[str] | None = None, interior: int = 16, seed: int = 0,
            criteria: Criteria = Criteria(), engine: str = "compiled", lanes: bool | None = None,
            coarse_step: float = COARSE_STEP, min_step: float = MIN_STEP, threshold: float = THRESHOLD,
            check_c: bool = True, progress: Callable[[str], None] | None = None) -> Certificate:
    """Certify the controllers of ``setup`` over its scenario's ``[uncertainty]`` set (the module doc).

    Parameters
    ----------
    controllers : sequence of str, optional
        Default: every controller of the scenario.
    interior, seed : int
        Interior members and their seed (:func:`.uncertainty.members`).
    engine : {"compiled", "pinocchio"}
    lanes : bool, optional
        Use the batch kernel (default: as a study does, :func:`.batch.use_lanes`: when the runs fill
        at least half of its lanes; it compiles on first use).
    coarse_step, min_step, threshold
        The refinement (:func:`ladrc.analysis.along.refine`).
    progress : callable, optional
        ``progress(what)`` before each step.
    """
    names = list(setup.scenario.controllers) if controllers is None else list(controllers)
    for n in names:
        if n not in setup.scenario.controllers:
            raise InputError(f"--controller: no controller named {n!r} in scenario {setup.scenario.name!r} "
                             f"(available: {', '.join(setup.scenario.controllers)})")
    resolved = setup.resolved()
    try:
        mem = members(resolved, setup.scenario.uncertainty, interior=interior, seed=seed)
    except ValueError as exc:
        raise InputError(f"--samples: {exc}") from None
    if len(mem) > MAX_MEMBERS:
        raise InputError(f"--samples: {len(mem)} members, more than the limit {MAX_MEMBERS}")
    arm = nominal_arm(setup)
    source = setup.scenario.name
    arms: dict = {}
    setups = member_substeps(mem, [member_setup(resolved, m, arm, setup.base_dir, source, arms) for m in mem])
    if lanes is None:
        from ..compiled.layout import LANES

        lanes = 2 * len(mem) * len(names) >= LANES  # as a study: when the runs fill half the lanes
    lanes = bool(lanes) and engine == "compiled"
    say = progress or (lambda what: None)
    corners = [i for i, m in enumerate(mem) if m.kind in ("nominal", "corner")]
    out: dict[str, ControllerCertificate] = {}
    for name in names:
        stab = []
        for i in corners:
            say(f"{name}: coupled loop along the reference, {mem[i].kind} {mem[i].index}")
            try:
                stab.append(stability_check(setups[i], mem[i], name, coarse_step=coarse_step, min_step=min_step,
                                            threshold=threshold))
            except PoseLimitError as exc:  # more poses than the bound (ladrc.analysis.along.MAX_POSES)
                raise InputError(f"--coarse-step: {exc}") from None
        results = _run_members(setups, name, engine, lanes, arm, say)
        runs = [member_run(m, s, r) for m, s, r in zip(mem, setups, results)]
        del results
        c = None
        if check_c:
            say(f"{name}: exported C against Python")
            from ..export.verify import verify_c

            c = verify_c(setup, name)
        cert = ControllerCertificate(name, stab, runs, c, criteria)
        cert.judge()
        out[name] = cert
    settings = {"interior": interior, "seed": seed, "coarse_step": coarse_step, "min_step": min_step,
                "threshold": threshold, "lanes": lanes,
                "substeps": [s.timing.substeps for s in setups],
                "uncertainty": None if setup.scenario.uncertainty is None
                else setup.scenario.uncertainty.model_dump(exclude_none=True)}
    return Certificate(setup.scenario.name, mem, criteria, out, engine, settings)
