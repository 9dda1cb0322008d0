"""Controller types as declarations (issue 19, item 1): every registered declaration is complete and
its table loads; outside ``controllers/`` no code branches on a controller type, except the sites
listed in :data:`ALLOWED` (each with its reason), so the list can only shrink."""

from __future__ import annotations

import dataclasses
import re
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from ladrc.controllers import controller_types
from ladrc.controllers.declaration import LOGGABLE, MODEL_TERMS, ControllerType, SweepKey, Tunable, TuneHooks

PACKAGE = Path(__file__).parents[1] / "src" / "ladrc"

# --------------------------------------------------------------------------- each declaration


@pytest.mark.parametrize("ctype", controller_types(), ids=lambda t: t.name)
def test_the_declaration_is_complete(ctype: ControllerType):
    for f in dataclasses.fields(ControllerType):
        value = getattr(ctype, f.name)
        assert value is not None or f.name in ("total_disturbance", "resolve", "leso_loop", "model_stages"), f.name
    assert ctype.name and ctype.label and isinstance(ctype.cls, type)
    assert set(ctype.logs) <= set(LOGGABLE)
    assert ("f" in ctype.logs) == (ctype.total_disturbance is not None)
    # the rows logged as z: three state rows, declared exactly when the type logs z
    if "z" in ctype.logs:
        assert len(ctype.z_rows) == 3 and len(set(ctype.z_rows)) == 3 and set(ctype.z_rows) <= set(ctype.state_rows)
    else:
        assert ctype.z_rows == ()
    stages = ctype.model_stages
    if stages is not None:  # the model-aware step's stages and rows (ladrc.compiled.model_step)
        assert all(callable(f) for f in (stages.observe, stages.law, stages.schedule))
        assert stages.velocity in ctype.state_rows
        assert stages.mode in ctype.param_rows and stages.scheduled in ctype.param_rows
    assert ctype.spec.model_fields["type"].annotation.__args__ == (ctype.name,)
    assert callable(ctype.spec.check)
    # the rows are named once each, and the module's constants agree with the names
    module = __import__(ctype.cls.__module__, fromlist=["_"])
    for rows in (ctype.param_rows, ctype.state_rows):
        assert len(set(rows)) == len(rows) and rows
        assert [getattr(module, r) for r in rows] == list(range(len(rows)))
    assert isinstance(ctype.tuning, TuneHooks) and ctype.tunables
    for t in ctype.tunables:
        assert isinstance(t, Tunable) and t.scale in ("log", "linear") and t.low < t.high
        assert t.span is None or t.span > 1
    assert all(isinstance(k, SweepKey) and k.domain in ("any", "nonneg", "positive") for k in ctype.sweep_keys.values())


@pytest.mark.parametrize("ctype", controller_types(), ids=lambda t: t.name)
def test_the_schema_accepts_the_example_with_its_defaults(ctype: ControllerType):
    """The minimal table loads, so does it with every declared default written out, and the two build
    the same controller; the table's own field defaults are the declared ones."""
    from pydantic import TypeAdapter

    from ladrc.scenario.schema import ControllerSpec

    adapter = TypeAdapter(ControllerSpec)
    bare = adapter.validate_python({"type": ctype.name, **ctype.example})
    full = adapter.validate_python({"type": ctype.name, **ctype.example,
                                    **{k: v for k, v in ctype.defaults.items() if v is not None}})
    assert type(bare) is ctype.spec and type(full) is ctype.spec
    for key, value in ctype.defaults.items():
        if key in ctype.spec.model_fields and ctype.spec.model_fields[key].default is not None:
            assert ctype.spec.model_fields[key].default == value, key
    n, h = 2, 1e-3
    kw = {"b0": np.ones(n)}
    a = ctype.cls.from_spec(bare, n, h, **kw)
    b = ctype.cls.from_spec(full, n, h, **kw)
    np.testing.assert_array_equal(a.params, b.params)
    assert a.params.shape == (len(ctype.param_rows), n) and a._state.shape == (len(ctype.state_rows), n)
    assert ctype.model_terms(bare) in MODEL_TERMS and not ctype.needs_nominal(bare)
    if ctype.leso_loop is not None:  # the single-joint closed forms' inputs, one value per joint
        *loop, pd_gains = ctype.leso_loop(a)
        assert all(np.shape(x) == (n,) and np.all(np.asarray(x) > 0) for x in loop) and pd_gains in ("paper", "exact")
    # the tuning hooks round-trip: the start values, applied to the table, build the same controller
    names = ctype.tuning.parameters(bare)
    start = ctype.tuning.start(a)
    assert set(names) <= set(start) and all(ctype.tunable(k) for k in names)
    update, _ = ctype.tuning.apply(bare, start)
    np.testing.assert_allclose(ctype.cls.from_spec(bare.model_copy(update=update), n, h, **kw).params, a.params,
                               rtol=1e-14)


def test_the_default_wo_ratio_is_written_once():
    """The literal of ``DEFAULT_WO_RATIO`` stands in one place of the package's code."""
    hits = [f"{p.relative_to(PACKAGE)}:{i}" for p in PACKAGE.rglob("*.py")
            for i, line in enumerate(p.read_text().splitlines(), 1)
            if re.search(r"\b5\.0\b", line) and re.search(r"\bwo\b|wo_ratio|WO_RATIO", line)]
    assert hits == ["controllers/ladrc.py:" + str(next(
        i for i, line in enumerate((PACKAGE / "controllers/ladrc.py").read_text().splitlines(), 1)
        if line.startswith("DEFAULT_WO_RATIO = 5.0")))], hits


# --------------------------------------------------------------------------- no branch on the type

#: What counts as a branch on a controller type: a class test, a string compare with a type's name,
#: the observer flag standing for "is LADRC", attribute probes of a controller or its table (``getattr``,
#: ``hasattr``, ``vars(ctrl).get`` / ``vars(ctrl)[...]``; on any other object they are not type tests), a
#: type's row looked up by a literal name (``rows.index("B0")``: the rows a tool needs are declared), the
#: kernel codes.
BRANCH = re.compile(r"isinstance\([^)]*\b(LADRC|PID|LadrcSpec|PidSpec)\b|[!=]= *[\"'](ladrc|pid)[\"']|\.observer\b"
                    r"|\b(getattr|hasattr)\((controller|ctrl|spec|self\.controller)\b|\b(LADRC|PID)_CODE\b"
                    r"|\bvars\((controller|ctrl|spec|self\.controller)\)(\.get\(|\[)"
                    r"|\.index\([\"'][A-Z][A-Z0-9_]*[\"']\)")

_PROTOCOL = "the reference engine also runs unregistered controllers (the Controller protocol): a probe of it"

#: (file under src/ladrc, the line stripped) -> why it is still there. Every entry must still match a
#: line (a stale one fails the test), so the list only shrinks.
ALLOWED: dict[tuple[str, str], str] = {
    ("simulation/timing.py", 'return getattr(controller, "sample_time", None)'): _PROTOCOL,
    ("export/c.py", 'cur = getattr(controller, k, None)'): "restores any controller's own fields after probing its reset, not a type test",
    ("export/c.py", 'data = spec.model_dump(exclude_none=True) if hasattr(spec, "model_dump") else dict(vars(spec))'):
        "any table as a dict (pydantic or plain), not a type test",
}


def branch_sites() -> Counter:
    """``(file, stripped line)`` of every :data:`BRANCH` match outside ``controllers/``, counted."""
    sites: Counter = Counter()
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).as_posix()
        if rel.startswith("controllers/"):
            continue
        for line in path.read_text().splitlines():
            stripped = line.strip()
            if stripped.startswith("#") or not BRANCH.search(stripped):
                continue
            sites[(rel, stripped)] += 1
    return sites


@pytest.mark.parametrize("line", [
    'scheduled = bool(vars(ctrl).get("scheduled_b0", False))',
    'par[rows.index("B0")], par[rows.index("G1")] = b0, 0.5 * h * h * b0',
    'if hasattr(ctrl, "scheduled_b0"):',
    'if isinstance(controller, LADRC):',
    'if spec.type == "pid":',
])
def test_the_grep_sees_a_branch_on_a_type(line):
    """:data:`BRANCH` matches each way a tool has named a type (the probe's scheduled ``b0`` read by LADRC's
    attribute and rows among them), so the search below can fail for them."""
    assert BRANCH.search(line), line


def test_no_branch_on_a_controller_type_outside_the_declarations():
    sites = branch_sites()
    new = sorted(f"{f}: {line}" for (f, line) in sites if (f, line) not in ALLOWED)
    assert not new, "branches on a controller type outside controllers/ (read the declaration instead):\n" + \
        "\n".join(new)
    gone = sorted(f"{f}: {line}" for (f, line) in ALLOWED if (f, line) not in sites)
    assert not gone, "allowed sites that are gone (remove them from ALLOWED):\n" + "\n".join(gone)


def test_the_budget_counts_the_columns_each_type_logs():
    """``log_columns`` (from the declarations' logs) is the number of CSV columns a run writes, for every
    law of LADRC (none, gravity, inverse dynamics) and PID, with and without torque limits."""
    import dataclasses as dc

    from ladrc.scenario import build, load_scenario, run_setup
    from ladrc.scenario.budget import log_columns

    setup = build(load_scenario("paper-tracking-bare"))
    short = dc.replace(setup, scenario=setup.scenario.model_copy(update={"duration": 0.005}))
    for s in (short, dc.replace(short, torque_limit=np.full(short.n, 1e3))):
        for name, res in run_setup(s, engine="pinocchio").items():
            assert log_columns(s, name) == len(res.columns()[0]), name


@pytest.mark.parametrize("ctype", [t for t in controller_types() if t.has_b0], ids=lambda t: t.name)
def test_a_negative_b0_names_the_controller_s_field(ctype: ControllerType):
    """A resolved ``b0`` the class refuses (``b0_scale = -1`` from ``tune``, a sweep or the studio) is one
    line naming ``controllers.NAME.b0`` and the values, whatever the type."""
    import dataclasses as dc

    from ladrc.errors import ScenarioError
    from ladrc.scenario import build
    from ladrc.scenario.load import load_scenario_text

    table = "".join(f"{k} = {v!r}\n" for k, v in {"type": ctype.name, **ctype.example}.items()).replace("'", '"')
    text = ('name = "b0"\nduration = 0.01\nsample_time = 0.001\n[robot]\nmodel = "paper-arm"\n'
            '[reference]\nkind = "step"\nvalue = 0.1\n[controllers.C]\n' + table)
    setup = build(load_scenario_text(text, "<test>", Path.cwd()))
    bad = dc.replace(setup, b0={"C": -np.asarray(setup.b0["C"])})
    with pytest.raises(ScenarioError, match=r"^controllers\.C\.b0: values must be > 0, got \[-"):
        bad.make_controller("C")
