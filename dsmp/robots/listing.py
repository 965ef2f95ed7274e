"""What ``dsmp robots`` prints: the registry's arms with their joint ranges, and one arm's
joints, links and end-effector frame, as rows, CSV or text."""

from __future__ import annotations

import math
from typing import Any

from dsmp.validation import printable


def robot_entries() -> list[dict[str, Any]]:
    """One row per registry arm: DOF, end-effector frame, source, joint ranges (deg)."""
    from dsmp.robots import list_robots, load_robot

    entries = []
    for info in list_robots():
        entry: dict[str, Any] = {"name": info.name, "description": info.description,
                                 "nq": info.nq, "nv": info.nv,
                                 "ee_frame": info.default_ee_frame, "source": info.source}
        if info.has_model:
            arm = load_robot(info.name)
            entry["joint_ranges_deg"] = [_range_deg(arm, j) for j in range(1, arm.model.njoints)]
        entries.append(entry)
    return entries


def _range_deg(arm: Any, joint: int) -> list[float | None]:
    """A joint's range in degrees, ``[None, None]`` where free (a continuous joint: two ``q``
    slots, one joint)."""
    iq = int(arm.model.idx_qs[joint])
    lo, hi = float(arm.lower[iq]), float(arm.upper[iq])
    if arm.model.nqs[joint] != 1 or not (math.isfinite(lo) and math.isfinite(hi)):
        return [None, None]
    return [round(math.degrees(lo), 1), round(math.degrees(hi), 1)]


def robots_text(entries: list[dict[str, Any]]) -> str:
    """The registry's rows as text, two lines per arm."""
    lines = []
    for e in entries:
        dof = f"{e['nv']} DOF" if e["nv"] is not None else "free end effector"
        if e["nq"] is not None and e["nq"] != e["nv"]:
            dof += f" (nq = {e['nq']})"
        frame = printable(e["ee_frame"] or "-")
        lines.append(f"{printable(e['name']):<12} {dof:<18} ee {frame:<24} "
                     f"{printable(e['description'])}")
        if "joint_ranges_deg" in e:
            ranges = ", ".join("free" if lo is None else f"{lo:g}..{hi:g}"
                               for lo, hi in e["joint_ranges_deg"])
            lines.append(f"{'':<12} joint ranges (deg): {ranges}")
    return "\n".join(lines)


def csv_text(rows: list[dict[str, Any]]) -> str:
    """Rows as CSV text with a header (the keys of the first row, in order)."""
    import csv
    import io

    buffer = io.StringIO()
    if rows:
        writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    return buffer.getvalue()


def robot_text(d: dict[str, Any]) -> str:
    """``dsmp robots ROBOT`` as text: joints (angles in degrees), links, end-effector frame."""
    lines = [f"{printable(d['name'])}: {d['nv']} joints (nq = {d['nq']}), "
             f"{printable(str(d['urdf']))}",
             f"  {'joint':<28} {'type':<10} {'lower':>9} {'upper':>9} {'max speed':>10}"]
    for j in d["joints"]:
        deg = j["type"] != "prismatic"
        unit = math.degrees if deg else (lambda v: v)
        lo = "-" if j["lower"] is None else f"{unit(j['lower']):.4g}"
        hi = "-" if j["upper"] is None else f"{unit(j['upper']):.4g}"
        speed = "-" if j["velocity_limit"] is None else f"{unit(j['velocity_limit']):.4g}"
        lines.append(f"  {printable(j['name']):<28} {j['type']:<10} {lo:>9} {hi:>9} "
                     f"{speed:>10}")
    lines.append("  (limits in degrees and deg/s; prismatic joints in m and m/s)")
    lines.append(f"  links: {printable(', '.join(d['links']))}")
    if d["ee_frame"]:
        lines.append(f"  end-effector frame: {printable(d['ee_frame'])} (default; --ee-frame "
                     "to change)")
    else:
        lines.append(f"  end-effector frame: give --ee-frame; the likeliest is "
                     f"{printable(str(d['suggested_ee_frame']))} (a tool's name, or the end of "
                     "the longest chain)")
    return "\n".join(lines)
