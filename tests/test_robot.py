"""Robot models and rigid-body dynamics.

Every check is an identity between independent algorithms (CRBA, RNEA, ABA,
energies), a closed form, or a value written in PAPER.md's Table 1. Tolerances
are a few hundred ulps of the quantities involved unless a comment says why
they are looser.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from ladrc.errors import InputError, RobotModelError
from ladrc.robot import (Robot, builtin_urdf_text, forward_dynamics, gravity_torque, inverse_dynamics,
                         inverse_inertia_diagonal, load_builtin, load_urdf, load_urdf_string, mass_matrix,
                         nonlinear_effects)

DATA = Path(__file__).parent / "data"
G = 9.81

# PAPER.md, Table 1 (verbatim).
TABLE1_LENGTH = np.array([0.1, 0.39, 0.53, 0.53, 0.39, 0.1])
TABLE1_FRICTION = np.array([0.3, 0.4, 0.5, 0.5, 0.4, 0.3])
TABLE1_MASS = np.array([2.01, 4.3, 7.73, 6.64, 4.3, 2.01])
TABLE1_INERTIA = np.array([0.045, 0.43, 0.007, 0.007, 0.3, 0.045])




@pytest.fixture(scope="module", params=["paper-arm", "arm7"])
def robot(request) -> Robot:
    if request.param == "paper-arm":
        return load_builtin("paper-arm")
    return load_urdf(DATA / "arm7.urdf")


def random_states(n: int, count: int, seed: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``count`` random (q, v, a): angles over the whole circle, moderate speeds and accelerations."""
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-np.pi, np.pi, n), rng.uniform(-2.0, 2.0, n), rng.uniform(-5.0, 5.0, n))
            for _ in range(count)]


# --------------------------------------------------------------------------- mass matrix


def test_mass_matrix_symmetric_positive_definite(robot):
    for q, v, _ in random_states(robot.n, 20, seed=1):
        M = mass_matrix(robot, q)
        assert M.shape == (robot.n, robot.n)
        assert np.array_equal(M, M.T)  # symmetrized from one triangle: exactly symmetric
        assert np.linalg.eigvalsh(M).min() > 0.0
        np.linalg.cholesky(M)  # raises LinAlgError unless positive definite
        # Independent reference: kinetic energy from link velocities (forward kinematics).
        ke = pin.computeKineticEnergy(robot.model, robot.model.createData(), q, v)
        assert 0.5 * v @ M @ v == pytest.approx(ke, rel=1e-12, abs=1e-14)


def test_inverse_inertia_diagonal_is_diag_of_inverse(robot):
    for arm in (np.zeros(robot.n), np.linspace(0.01, 0.2, robot.n)):
        r = robot.replace(armature=arm)
        for q, _, _ in random_states(r.n, 10, seed=2):
            expected = np.diag(np.linalg.inv(mass_matrix(r, q)))
            # D can be ill conditioned (cond ~ 1e4 on arm7), so allow cond·eps relative.
            np.testing.assert_allclose(inverse_inertia_diagonal(r, q), expected, rtol=1e-10)


def test_armature_adds_exactly_to_the_diagonal(robot):
    arm = np.linspace(0.05, 0.5, robot.n)
    geared = robot.replace(armature=arm)
    for q, v, a in random_states(robot.n, 5, seed=3):
        dM = mass_matrix(geared, q) - mass_matrix(robot, q)
        np.testing.assert_allclose(dM, np.diag(arm), rtol=0, atol=1e-13)
        # The other algorithms see the same armature: RNEA adds armature·a, gravity does not change.
        np.testing.assert_allclose(inverse_dynamics(geared, q, v, a) - inverse_dynamics(robot, q, v, a),
                                   arm * a, rtol=0, atol=1e-11)
        np.testing.assert_array_equal(gravity_torque(geared, q), gravity_torque(robot, q))
    np.testing.assert_array_equal(robot.armature, np.zeros(robot.n))  # original untouched
    np.testing.assert_array_equal(geared.armature, arm)


# --------------------------------------------------------------------------- inverse / forward dynamics


def test_inverse_forward_round_trip(robot):
    assert np.any(robot.viscous_friction > 0)  # friction is part of the round trip
    for arm in (np.zeros(robot.n), np.full(robot.n, 0.1)):
        r = robot.replace(armature=arm)
        for q, v, a in random_states(r.n, 20, seed=4):
            tau = inverse_dynamics(r, q, v, a)
            np.testing.assert_allclose(forward_dynamics(r, q, v, tau), a, rtol=0, atol=1e-9)
            np.testing.assert_allclose(inverse_dynamics(r, q, v, forward_dynamics(r, q, v, tau)), tau,
                                       rtol=0, atol=1e-9 * max(1.0, np.abs(tau).max()))


def test_forward_dynamics_solves_the_equation_of_motion(robot):
    # Independent of ABA: a = D^{-1} (tau - B v - G - F_v v) by a dense solve.
    for q, v, _ in random_states(robot.n, 10, seed=5):
        tau = np.random.default_rng(6).uniform(-20, 20, robot.n)
        M = mass_matrix(robot, q)
        rhs = tau - nonlinear_effects(robot, q, v) - robot.viscous_friction * v
        expected = np.linalg.solve(M, rhs)
        np.testing.assert_allclose(forward_dynamics(robot, q, v, tau), expected, rtol=1e-9,
                                   atol=1e-9 * np.abs(expected).max())


def test_nonlinear_effects_is_rnea_at_zero_acceleration_minus_friction(robot):
    for q, v, _ in random_states(robot.n, 20, seed=7):
        expected = inverse_dynamics(robot, q, v, np.zeros(robot.n)) - robot.viscous_friction * v
        np.testing.assert_allclose(nonlinear_effects(robot, q, v), expected, rtol=0, atol=1e-12)


def test_gravity_torque_is_rnea_at_rest_and_gradient_of_potential(robot):
    n = robot.n
    data = robot.model.createData()
    h = 1e-5  # central differences: truncation ~h²·V''' ~ 1e-8, rounding ~eps·V/h ~ 1e-8
    for q, _, _ in random_states(n, 5, seed=8):
        g = gravity_torque(robot, q)
        np.testing.assert_allclose(g, inverse_dynamics(robot, q, np.zeros(n), np.zeros(n)), rtol=0, atol=1e-12)
        np.testing.assert_allclose(g, nonlinear_effects(robot, q, np.zeros(n)), rtol=0, atol=1e-12)
        grad = np.array([(pin.computePotentialEnergy(robot.model, data, q + h * e)
                          - pin.computePotentialEnergy(robot.model, data, q - h * e)) / (2 * h)
                         for e in np.eye(n)])
        np.testing.assert_allclose(g, grad, rtol=0, atol=1e-6)


def test_paper_arm_gravity_closed_form(paper_arm):
    # At q = 0 the arm stands straight up along z. Tilting joint 2 by theta tilts the whole rod
    # above it; every COM lies on the rod at L_i/2 from its joint, so for the pitch joints j = 2, 3, 4
    # G_j = -g sin(theta) * sum_{i >= j} m_i (distance of COM i from joint j); joint 6 likewise;
    # joints 1 and 5 turn about the rod (or vertical) axis: no gravity torque.
    np.testing.assert_allclose(gravity_torque(paper_arm, np.zeros(6)), np.zeros(6), atol=1e-12)
    theta = 0.7
    q = np.array([0.0, theta, 0.0, 0.0, 0.0, 0.0])
    joint_pos = np.concatenate([[0.0], np.cumsum(TABLE1_LENGTH)])[:6]  # height of joint i along the rod
    com = joint_pos + TABLE1_LENGTH / 2
    expected = np.zeros(6)
    for j in (1, 2, 3, 5):  # 0-based joints 2, 3, 4, 6
        expected[j] = -G * np.sin(theta) * np.sum(TABLE1_MASS[j:] * (com[j:] - joint_pos[j]))
    np.testing.assert_allclose(gravity_torque(paper_arm, q), expected, rtol=1e-12, atol=1e-12)


def test_dynamics_do_not_depend_on_call_order(paper_arm):
    # The Robot holds one Pinocchio scratch Data: results must not leak from one call to the next.
    (q1, v1, a1), (q2, v2, a2) = random_states(6, 2, seed=9)
    calls = [lambda: mass_matrix(paper_arm, q1), lambda: inverse_dynamics(paper_arm, q2, v2, a2),
             lambda: forward_dynamics(paper_arm, q1, v1, a1), lambda: inverse_inertia_diagonal(paper_arm, q2),
             lambda: gravity_torque(paper_arm, q1), lambda: nonlinear_effects(paper_arm, q2, v2)]
    forward = [c() for c in calls]
    backward = [c() for c in reversed(calls)][::-1]
    for x, y in zip(forward, backward):
        np.testing.assert_array_equal(x, y)
    # Returned arrays are fresh: scribbling on one changes nothing later.
    M = mass_matrix(paper_arm, q1)
    M[:] = 0.0
    np.testing.assert_array_equal(mass_matrix(paper_arm, q1), forward[0])


# --------------------------------------------------------------------------- the paper arm vs Table 1


def _paper_arm_xml() -> ET.Element:
    return ET.fromstring(builtin_urdf_text("paper-arm"))


def test_paper_arm_urdf_matches_table1():
    root = _paper_arm_xml()
    joints = {j.get("name"): j for j in root.findall("joint")}
    links = {lk.get("name"): lk for lk in root.findall("link")}
    moving = [j for j in root.findall("joint") if j.get("type") == "revolute"]
    assert len(moving) == 6
    mass, izz, ixx, iyy, com_z, damping = [], [], [], [], [], []
    for j in moving:
        damping.append(float(j.find("dynamics").get("damping")))
        inertial = links[j.find("child").get("link")].find("inertial")
        mass.append(float(inertial.find("mass").get("value")))
        tensor = inertial.find("inertia")
        izz.append(float(tensor.get("izz")))
        ixx.append(float(tensor.get("ixx")))
        iyy.append(float(tensor.get("iyy")))
        for off in ("ixy", "ixz", "iyz"):
            assert float(tensor.get(off)) == 0.0
        com_z.append(float(inertial.find("origin").get("xyz").split()[2]))
    # Link i's length is the offset (along z) from joint i to the next joint; link 6 ends at tool0.
    chain = [joints[f"joint{i}"] for i in range(2, 7)] + [joints["tool_joint"]]
    lengths = []
    for j in chain:
        x, y, z = (float(s) for s in j.find("origin").get("xyz").split())
        assert x == 0.0 and y == 0.0
        lengths.append(z)
    mass, izz, ixx, iyy, lengths = map(np.array, (mass, izz, ixx, iyy, lengths))
    np.testing.assert_array_equal(mass, TABLE1_MASS)
    np.testing.assert_array_equal(izz, TABLE1_INERTIA)
    np.testing.assert_array_equal(np.array(damping), TABLE1_FRICTION)
    np.testing.assert_array_equal(lengths, TABLE1_LENGTH)
    np.testing.assert_array_equal(np.array(com_z), TABLE1_LENGTH / 2)
    # Solid cylinder: I_axial = m r²/2, I_transverse = m r²/4 + m L²/12 = I_axial/2 + m L²/12.
    # The URDF prints 10 decimals, hence 1e-9.
    rule = TABLE1_INERTIA / 2 + TABLE1_MASS * TABLE1_LENGTH**2 / 12
    np.testing.assert_allclose(ixx, rule, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(ixx, iyy)


def test_loaded_paper_arm_carries_table1(paper_arm):
    m = paper_arm.model
    assert paper_arm.n == 6 and m.nq == 6 and m.nv == 6
    assert paper_arm.joint_names == tuple(f"joint{i}" for i in range(1, 7))
    np.testing.assert_array_equal(paper_arm.viscous_friction, TABLE1_FRICTION)
    np.testing.assert_array_equal(paper_arm.armature, np.zeros(6))
    masses = np.array([m.inertias[i].mass for i in range(1, 7)])
    np.testing.assert_allclose(masses, TABLE1_MASS, rtol=1e-15)
    izz = np.array([m.inertias[i].inertia[2, 2] for i in range(1, 7)])
    np.testing.assert_allclose(izz, TABLE1_INERTIA, rtol=1e-15)
    ixx = np.array([m.inertias[i].inertia[0, 0] for i in range(1, 7)])
    np.testing.assert_allclose(ixx, TABLE1_INERTIA / 2 + TABLE1_MASS * TABLE1_LENGTH**2 / 12, atol=1e-9)
    offsets = [m.jointPlacements[i].translation for i in range(2, 7)]
    offsets.append(m.frames[m.getFrameId("tool0")].placement.translation)
    np.testing.assert_allclose([np.linalg.norm(o) for o in offsets], TABLE1_LENGTH, rtol=1e-15)
    levers = np.array([m.inertias[i].lever[2] for i in range(1, 7)])
    np.testing.assert_allclose(levers, TABLE1_LENGTH / 2, rtol=1e-15)
    np.testing.assert_array_equal(m.gravity.linear, [0.0, 0.0, -G])


# --------------------------------------------------------------------------- loading URDFs


def test_seven_joint_arm_loads(arm7):
    assert arm7.n == 7
    assert arm7.model.nq == 7
    assert arm7.joint_names == tuple(f"j{i}" for i in range(1, 8))
    np.testing.assert_array_equal(arm7.viscous_friction, [0.2, 0.3, 0.1, 0.2, 0.05, 0.05, 0.02])
    np.testing.assert_array_equal(arm7.effort_limit, [80, 80, 60, 60, 30, 20, 10])
    # The fixed flange merges the tool's 0.3 kg into link 7: total mass is the URDF's sum.
    total = sum(arm7.model.inertias[i].mass for i in range(1, 8))
    assert total == pytest.approx(3.0 + 2.5 + 2.0 + 1.5 + 1.0 + 0.8 + 0.5 + 0.3, rel=1e-14)


def _strip_geometry(text: str) -> str:
    root = ET.fromstring(text)
    for link in root.findall("link"):
        for tag in ("visual", "collision"):
            for elem in link.findall(tag):
                link.remove(elem)
    for tag in ("material", "transmission", "gazebo"):
        for elem in root.findall(tag):
            root.remove(elem)
    return ET.tostring(root, encoding="unicode")


def test_mesh_references_do_not_break_loading():
    path = DATA / "meshes.urdf"
    text = path.read_text()
    assert "package://" in text
    robot = load_urdf(path)
    assert robot.n == 2 and robot.joint_names == ("shoulder", "elbow")
    # Geometry does not enter the dynamics: same model as the URDF with it stripped.
    bare = load_urdf_string(_strip_geometry(text))
    for q, v, _ in random_states(2, 5, seed=10):
        np.testing.assert_array_equal(mass_matrix(robot, q), mass_matrix(bare, q))
        np.testing.assert_array_equal(nonlinear_effects(robot, q, v), nonlinear_effects(bare, q, v))


def test_continuous_joints_have_one_angle_each():
    path = DATA / "continuous.urdf"
    robot = load_urdf(path)
    assert robot.n == 2
    assert robot.model.nq == robot.model.nv == 2
    assert robot.joint_names == ("spin", "wheel")
    np.testing.assert_array_equal(robot.effort_limit, [np.inf, 12.0])
    np.testing.assert_array_equal(robot.velocity_limit, [np.inf, 4.0])
    # Same dynamics as the URDF with revolute joints, and periodic in each angle.
    root = ET.fromstring(path.read_text())
    for j in root.findall("joint"):
        j.set("type", "revolute")
        lim = j.find("limit") if j.find("limit") is not None else ET.SubElement(j, "limit")
        lim.set("lower", "-10")
        lim.set("upper", "10")
        lim.set("effort", lim.get("effort", "0"))
        lim.set("velocity", lim.get("velocity", "0"))
    revolute = load_urdf_string(ET.tostring(root, encoding="unicode"))
    for q, v, a in random_states(2, 5, seed=11):
        np.testing.assert_allclose(mass_matrix(robot, q), mass_matrix(revolute, q), rtol=0, atol=1e-15)
        np.testing.assert_allclose(inverse_dynamics(robot, q, v, a), inverse_dynamics(revolute, q, v, a),
                                   rtol=0, atol=1e-13)
        wrapped = q + np.array([2 * np.pi, -4 * np.pi])
        np.testing.assert_allclose(mass_matrix(robot, wrapped), mass_matrix(robot, q), rtol=0, atol=1e-13)
        np.testing.assert_allclose(gravity_torque(robot, wrapped), gravity_torque(robot, q), rtol=0, atol=1e-12)


def test_prismatic_joint_is_a_controlled_joint_in_metres():
    robot = load_urdf(DATA / "prismatic.urdf")
    assert robot.joint_names == ("turn", "slide_joint") and robot.joint_types == ("revolute", "prismatic")
    assert robot.units(1) == ("m", "m/s", "N") and robot.units(0) == ("rad", "rad/s", "N·m")
    np.testing.assert_array_equal(robot.lower_limit, [-3.0, 0.0])
    np.testing.assert_array_equal(robot.upper_limit, [3.0, 0.3])
    np.testing.assert_array_equal(robot.effort_limit, [20.0, 50.0])
    # the slide moves l2 (0.5 kg) along x: D_22 = 0.5 kg, and gravity does no work along x
    q = np.array([0.3, 0.1])
    assert mass_matrix(robot, q)[1, 1] == pytest.approx(0.5, abs=1e-12)
    assert gravity_torque(robot, q)[1] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("text", [
    "<robot name='x'><link name='a'>",                          # unterminated
    "this is not xml",
    "<robot name='x'><link name='a'/></robot><robot/>",         # two roots
])
def test_malformed_xml_is_a_robot_model_error(text, tmp_path):
    with pytest.raises(RobotModelError, match="not valid XML"):
        load_urdf_string(text)
    path = tmp_path / "bad.urdf"
    path.write_text(text)
    with pytest.raises(RobotModelError, match="bad.urdf"):
        load_urdf(path)


def test_other_unusable_urdfs_are_robot_model_errors(tmp_path):
    with pytest.raises(RobotModelError, match="root element"):
        load_urdf_string("<sdf/>")
    with pytest.raises(RobotModelError, match="no revolute, continuous or prismatic joint"):
        load_urdf_string("<robot name='x'><link name='a'/></robot>")
    with pytest.raises(RobotModelError, match="cannot read"):
        load_urdf(tmp_path / "missing.urdf")
    with pytest.raises(RobotModelError, match="unknown built-in"):
        load_builtin("no-such-arm")
    bad_damping = builtin_urdf_text("paper-arm").replace('damping="0.4"', 'damping="lots"', 1)
    with pytest.raises(RobotModelError, match="joint2.*damping"):
        load_urdf_string(bad_damping)


def test_replace_validates_and_copies(paper_arm):
    r = paper_arm.replace(viscous_friction=np.zeros(6))
    np.testing.assert_array_equal(r.viscous_friction, np.zeros(6))
    np.testing.assert_array_equal(paper_arm.viscous_friction, TABLE1_FRICTION)
    q, v, _ = random_states(6, 1, seed=12)[0]
    # Friction only enters as -F_v v.
    np.testing.assert_allclose(inverse_dynamics(paper_arm, q, v, np.zeros(6)) - inverse_dynamics(r, q, v, np.zeros(6)),
                               TABLE1_FRICTION * v, rtol=0, atol=1e-12)
    with pytest.raises(RobotModelError, match="robot.armature: expected 6 values, got 5"):
        paper_arm.replace(armature=np.zeros(5))
    with pytest.raises(RobotModelError, match="robot.viscous_friction"):
        paper_arm.replace(viscous_friction=-np.ones(6))
    with pytest.raises(ValueError):
        paper_arm.viscous_friction[0] = 1.0  # read-only


def test_physical_checks_name_the_link_and_pass_the_real_arms(capfd):
    """Mass > 0, inertia positive definite and triangle-valid, finite numbers: each error names the
    link; the shipped and test URDFs all pass (their inertias are physical)."""
    for path in sorted(DATA.glob("*.urdf")):
        load_urdf(path)
    text = builtin_urdf_text("paper-arm")
    link = ET.fromstring(text).findall("link")[1]
    name = link.get("name")
    mass = link.find("inertial/mass").get("value")
    for bad, match in ((f'<mass value="{mass}"', "mass must be > 0 kg, got 0.0"),
                       (f'<mass value="{mass}"', "mass: value must be a finite number, got 'nan'")):
        new = bad.replace(mass, "0") if "0.0" in match else bad.replace(mass, "nan")
        with pytest.raises(RobotModelError, match=f"link '{name}': {match}"):
            load_urdf_string(text.replace(bad, new, 1))
    assert capfd.readouterr().err == ""  # nothing of urdfdom's reached the terminal


def test_inertia_checks_accept_the_triangle_limit_and_refuse_past_it():
    from ladrc.robot.model import check_inertial

    def link(ixx, iyy, izz):
        return ET.fromstring(f'<link name="l"><inertial><mass value="1"/><inertia ixx="{ixx}" ixy="0" ixz="0" '
                             f'iyy="{iyy}" iyz="0" izz="{izz}"/></inertial></link>')

    check_inertial(link(1.0, 1.0, 2.0), "t")  # a thin disc: I1 + I2 = I3 exactly
    with pytest.raises(RobotModelError, match="triangle inequality"):
        check_inertial(link(1.0, 1.0, 2.001), "t")
    with pytest.raises(RobotModelError, match="positive definite"):
        check_inertial(link(1.0, 0.0, 1.0), "t")


def test_massless_frames_load_but_a_joint_must_move_some_inertia(tmp_path):
    # published URDFs mark frames such as ee_link with mass 0 and an all-zero inertia: accepted;
    # a revolute joint whose whole subtree is such frames moves nothing: refused, naming the joint
    from ladrc.errors import RobotModelError
    from ladrc.robot import load_urdf

    def urdf(tip_mass: str, tip_inertia: str) -> Path:
        p = tmp_path / f"r{len(list(tmp_path.iterdir()))}.urdf"
        p.write_text(f"""<robot name="r">
  <link name="base"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="3"/></joint>
  <link name="l1"><inertial><mass value="1"/><origin xyz="0.1 0 0"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><axis xyz="0 1 0"/>
    <origin xyz="0.2 0 0"/><limit lower="-3" upper="3" effort="10" velocity="3"/></joint>
  <link name="l2"><inertial><mass value="{tip_mass}"/><origin xyz="0.1 0 0"/>
    <inertia ixx="{tip_inertia}" ixy="0" ixz="0" iyy="{tip_inertia}" iyz="0" izz="{tip_inertia}"/></inertial></link>
</robot>""")
        return p

    assert load_urdf(urdf("0.5", "0.0")).n == 2  # a point mass
    with pytest.raises(RobotModelError, match=r"'j2' moves no inertia.*robot.locked = \{j2 = value\}"):
        load_urdf(urdf("0.0", "0.0"))  # a massless frame on a moving joint: j2 moves nothing
    assert load_urdf(urdf("0.0", "0.0"), locked={"j2": 0.0}).n == 1  # ... and the key it names resolves it
    with pytest.raises(RobotModelError, match="link 'l2': mass must be > 0 kg, got 0.0 with a non-zero inertia"):
        load_urdf(urdf("0.0", "0.01"))
