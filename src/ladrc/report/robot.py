"""What a report says about the arm: its joints, the locked ones, the payload and where it sits."""

from __future__ import annotations

from ..escaping import markdown_code as code, markdown_text
from ..robot import Robot


def fmt(x: float) -> str:
    """:func:`ladrc.report.paper.fmt` (imported at the call: paper imports this module)."""
    from .paper import fmt as paper_fmt

    return paper_fmt(x)


def _vec(values) -> str:
    return "[" + ", ".join(fmt(float(x)) for x in values) + "]"


def joint_kinds(robot: Robot) -> str:
    """``"7 revolute joints"``, ``"5 joints (3 revolute, 2 prismatic: lift, reach)"``."""
    prismatic = [name for name, kind in zip(robot.joint_names, robot.joint_types) if kind == "prismatic"]
    if not prismatic:
        return f"{robot.n} revolute joint{'s' if robot.n != 1 else ''}"
    return (f"{robot.n} joints ({robot.n - len(prismatic)} revolute, {len(prismatic)} prismatic: "
            f"{', '.join(markdown_text(p) for p in prismatic)}; m, m/s and N on those)")


def payload_line(robot: Robot) -> str:
    """Where the payload sits, exactly: mass, frame, centre of mass in it, and in its joint's frame."""
    if robot.payload_mass == 0.0:
        frame = robot.payload_frame_name
        return ("- Payload: none." + (f" (`[robot.payload]` names frame {code(frame)}; the flange is {code(robot.flange)}.)"
                                      if frame != robot.flange else f" (The flange, its default frame: {code(frame)}.)"))
    j = robot.payload_joint
    inertia = robot.payload_inertia
    rot = ("a point mass" if not inertia.any() else
           f"inertia about its centre of mass {_vec(inertia[[0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]])} kg·m² "
           "(ixx, ixy, ixz, iyy, iyz, izz, the frame's axes)")
    where = "the flange" if robot.payload_frame_name == robot.flange else "not the flange"
    return (f"- Payload: {fmt(robot.payload_mass)} kg at frame {code(robot.payload_frame_name)} ({where}), centre of "
            f"mass {_vec(robot.payload_com)} m in that frame, i.e. {_vec(robot.payload_point)} m in the frame of "
            f"joint {j + 1} ({code(robot.joint_names[j])}), which carries it; {rot}.")


def robot_lines(robot: Robot) -> list[str]:
    """Markdown bullet lines: the locked joints, the loader's notes and the payload."""
    lines = []
    if robot.locked:
        lines.append("- Locked joints (not controlled, merged into their links): "
                     + ", ".join(f"{code(name)} = {fmt(value)}" for name, value in robot.locked) + " (rad or m).")
    lines += [f"- Note: {markdown_text(note.removeprefix('robot: '))}" for note in robot.notes]
    lines.append(payload_line(robot))
    return lines
