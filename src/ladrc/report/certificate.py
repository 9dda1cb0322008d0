"""The certificate (``ladrc certify --out DIR``) as a Markdown section: ``certificate.md``, and the section
``report.md``/``report.html`` include when the run's output folder holds a ``certificate.json``.

The section is made from the certificate's JSON object (:meth:`ladrc.studies.certify.Certificate.to_dict`):
its numbers are formatted as numbers and its names checked against the scenario name rule, so a
``certificate.json`` edited by hand cannot put text of its own into a report.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from ..scenario.schema import NAME_PATTERN

#: The file ``ladrc certify --out`` writes and the run report reads.
CERTIFICATE_JSON = "certificate.json"


def _num(x: object, fmt: str = ".4g") -> str:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return "?"
    if fmt == "d":
        return format(int(x), "d") if isinstance(x, int) else "?"
    return "inf" if math.isinf(x) else format(float(x), fmt)


def _name(x: object) -> str:
    return x if isinstance(x, str) and NAME_PATTERN.fullmatch(x) else "?"


def _member(w: dict) -> str:
    v = w.get("values", {}) if isinstance(w, dict) else {}
    kind = w.get("member") if isinstance(w, dict) and w.get("member") in ("nominal", "corner", "interior") else "?"
    enc = v.get("encoder_counts")
    return (f"{kind} {_num(w.get('index'), 'd')} (payload {_num(v.get('payload_mass'))} kg, mass "
            f"×{_num(v.get('mass_scale'))}, delay {_num(v.get('delay_samples'), 'd')}, friction "
            f"×{_num(v.get('friction_scale'))}, encoder {'ideal' if enc is None else _num(enc, 'd')})")


def certificate_markdown(cert: dict, heading: str = "##") -> str:
    """The certificate as a Markdown section: the criteria, one table row per controller, and the member
    that gave each worst number."""
    crit = cert.get("criteria", {})
    ctrls = cert.get("controllers", {})
    holds = cert.get("holds") is True
    lines = [f"{heading} Certificate: {_name(cert.get('scenario'))} {'holds' if holds else 'does NOT hold'}", "",
             f"Over {len(cert.get('members', []))} members of the `[uncertainty]` set (nominal, corners, seeded "
             f"interior; `ladrc certify`, docs/certify.md). Criteria: nominal summed rms ≤ "
             f"{_num(crit.get('nominal_rms_sum'))} rad, worst ≤ {_num(crit.get('worst_rms_sum'))} rad, saturated share ≤ "
             f"{_num(100 * crit['saturated_share'] if isinstance(crit.get('saturated_share'), (int, float)) else None)} %, "
             f"speed ≤ {_num(crit.get('speed_ratio'))}× the velocity limit, coupled loop stable along the "
             "reference on the nominal plant and every corner, the exported C exact.", "",
             "| controller | holds | stable | worst Re(s) (1/s) | nominal rms sum (rad) | worst rms sum (rad) | "
             "peak torque / limit | saturated share | peak speed / limit | C exact | C ns/sample |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, c in ctrls.items():
        if not isinstance(c, dict):
            continue
        cc = c.get("c") if isinstance(c.get("c"), dict) else {}
        lines.append(f"| {_name(name)} | {'yes' if c.get('holds') is True else 'NO'} | "
                     f"{'yes' if c.get('stable') is True else 'NO'} | {_num(c.get('worst_max_real_s'), '+.4g')} | "
                     f"{_num(c.get('nominal_rms_sum'))} | {_num(c.get('worst_rms_sum'))} | "
                     f"{_num(c.get('worst_torque_ratio'), '.3g')} | "
                     f"{_num(100 * c['saturated_share'], '.3g') if isinstance(c.get('saturated_share'), (int, float)) else '?'} % | "
                     f"{_num(c.get('worst_speed_ratio'), '.3g')} | {'yes' if c.get('c_exact') is True else 'NO'} | "
                     f"{_num(cc.get('ns_per_sample'), '.3g')} |")
    lines.append("")
    for name, c in ctrls.items():
        if not isinstance(c, dict) or not isinstance(c.get("worst"), dict):
            continue
        w = c["worst"]
        lines.append(f"- {_name(name)}: worst summed rms on {_member(w.get('rms_sum', {}))}; slowest mode on "
                     f"{_member(w.get('stability', {}))}; most saturated on {_member(w.get('saturated_share', {}))}.")
    lines.append("")
    return "\n".join(lines)


def certificate_section(folder: Path) -> str:
    """:func:`certificate_markdown` of ``folder/certificate.json``, or ``""`` when there is none (or it is
    not a certificate)."""
    p = Path(folder) / CERTIFICATE_JSON
    if not p.is_file():
        return ""
    try:
        cert = json.loads(p.read_text())
    except (OSError, ValueError):
        return ""
    return "\n" + certificate_markdown(cert) if isinstance(cert, dict) and isinstance(cert.get("controllers"), dict) else ""
