"""``dsmp report``: one static HTML page (no server, no network) of figures and metrics.

Each section is a task's output folder: its PNG figures are embedded as base64 data URIs (the
page is one self-contained file), its ``metrics.json`` (``dsmp evaluate`` on rollouts) becomes
a table per rollout plus the aggregate, its ``region.json`` (``dsmp evaluate --model``) a table
of the region of applicability, its ``dataset.h5`` and ``model.h5`` (when present) a
summary as ``dsmp inspect`` prints it.  Figures come in the order of the pipeline (the
demonstrations, the model, then each rollout), each with a caption saying what it shows; the
page ends with the dsmp version and the date (``SOURCE_DATE_EPOCH`` fixes it, for
reproducible pages).
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path
from typing import Any

from dsmp.errors import DsmpError
from dsmp.robots.registry import robot_label

STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1250px; color: #222; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; }
table { border-collapse: collapse; margin: .5em 0 1.5em; font-size: .9em; }
th, td { border: 1px solid #ccc; padding: .25em .6em; text-align: right; }
th:first-child, td:first-child { text-align: left; }
.ok { color: #1a7f37; font-weight: bold; } .fail { color: #cf222e; font-weight: bold; }
figure { margin: 1em 0; } figcaption { color: #555; font-size: .9em; }
img { max-width: 100%; border: 1px solid #eee; }
"""


def _cell(value: Any, scale: float = 1.0, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int | float):
        return f"{value * scale:.{digits}g}"
    return html.escape(str(value))


def _table(heads: list[str], rows: list[list[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in heads)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def metrics_table(report: dict[str, Any]) -> str:
    """Per-rollout rows (success, final errors, convergence, recovery, limits, QP; with a
    dataset how far from the nearest demonstration, in mm and deg, and the time over its
    duration; with held-out demonstrations those distances over the demo-to-demo floor) and
    the aggregate success rate."""
    rows = []
    rollouts = report.get("rollouts", [])
    compared = any(r.get("dataset") for r in rollouts)
    held_out = any((r.get("dataset") or {}).get("held_out") for r in rollouts)
    prismatic = any((r.get("joint_limits") or {}).get("min_margin_m") is not None
                    for r in rollouts)
    for r in rollouts:
        ok = r.get("success")
        d = r.get("dataset") or {}
        h = d.get("held_out") or {}
        limits = r.get("joint_limits") or {}
        extra = [_cell(limits.get("min_margin_m"), 1e3)] if prismatic else []
        imitation = ([_cell(d.get("path_distance_m"), 1e3),
                      _cell(d.get("orientation_distance_deg")),
                      _cell(d.get("duration_ratio"))] if compared else [])
        if held_out:
            imitation += [_cell(h.get("path_distance_ratio")),
                          _cell(h.get("orientation_distance_ratio"))]
        rows.append([
            html.escape(Path(str(r.get("file", ""))).name),
            html.escape(robot_label(r.get("robot"))),
            html.escape(str(r.get("scenario") or "-")),
            f'<span class="{"ok" if ok else "fail"}">{"yes" if ok else "NO"}</span>',
            _cell(r.get("final_position_error_m"), 1e3),
            _cell(r.get("final_orientation_error_deg")),
            _cell(r.get("converge_time_s")),
            _cell(r.get("worst_recovery_time_s")),
            _cell((r.get("joint_limits") or {}).get("min_margin_rad")),
            _cell((r.get("joint_limits") or {}).get("violations")),
            _cell(((r.get("qp") or {}).get("time_us") or {}).get("p99")),
            *extra, *imitation,
        ])
    agg = report.get("aggregate", {})
    tolerances = report.get("tolerances", {})
    # position-only rollouts never controlled their orientation: no orientation tolerance
    oriented = any(not r.get("position_only") for r in report.get("rollouts", []))
    summary = (f"<p>{_cell(agg.get('successes', 0))} of {_cell(agg.get('count', 0))} "
               f"rollouts within {_cell(tolerances.get('position_m'), 1e3)} mm"
               + (f" and {_cell(tolerances.get('orientation_deg'))} deg" if oriented else "")
               + ".</p>")
    heads = ["rollout", "robot", "scenario", "success", "final mm", "final deg",
             "converged (s)", "worst recovery (s)", "min limit margin (rad)",
             "limit violations", "QP p99 (us)"]
    if prismatic:
        heads += ["min prismatic margin (mm)"]
    if compared:
        heads += ["path distance (mm)", "orientation distance (deg)", "time / demo's"]
    if held_out:
        heads += ["path distance / floor", "orientation distance / floor"]
    return summary + _table(heads, rows)


def region_table(report: dict[str, Any]) -> str:
    """The region of applicability of each DS, each distance in its DS's unit (mm or deg, as
    ``evaluate --model`` prints it)."""
    from dsmp.region import region_unit

    rows = []
    for r in report.get("region", []):
        unit, scale = region_unit(str(r["representation"]))
        rows.append([html.escape(str(r["system"])), html.escape(str(r["representation"])),
                     html.escape(str(r["stability"])), f"{_cell(r['factor'])}x",
                     _cell(r["starts"]), f"{_cell(r['reached_fraction'], 100.0, 4)} %",
                     f"{_cell(r['final_distance']['max'], scale)} {html.escape(unit)}"])
    return _table(["system", "state", "stability", "region", "starts", "reached",
                   "max final distance"], rows)


MAX_JSON_BYTES = 64 * 1024 * 1024  # a metrics.json of 10^5 rollouts is well below this
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
MAX_PNG_BYTES = 64 * 1024 * 1024  # a figure is embedded whole (as base64) in the page
MAX_PNG_SIDE = 32768  # pixels: dsmp plot's figures are a few thousand wide at most
MAX_PNG_PIXELS = 2**28  # width x height: a page that embeds more is not one to open
# colour type -> the bit depths the PNG specification allows for it
PNG_DEPTHS = {0: (1, 2, 4, 8, 16), 2: (8, 16), 3: (1, 2, 4, 8), 4: (8, 16), 6: (8, 16)}


def _read_json(path: Path, kind: str) -> dict[str, Any]:
    """A ``metrics.json`` or ``region.json`` checked against its schema (files written before
    the ``format`` key existed are taken as format version 1)."""
    from dsmp.validate import SCHEMAS, check

    try:
        if not path.is_file():
            raise DsmpError("is not a regular file; re-run dsmp evaluate", path)
        if path.stat().st_size > MAX_JSON_BYTES:
            raise DsmpError(f"is larger than {MAX_JSON_BYTES // 2**20} MiB; not a report dsmp "
                            "wrote", path)
        data = json.loads(path.read_text(encoding="utf-8"))
    except RecursionError:
        raise DsmpError("is nested too deeply to be a report dsmp wrote; re-run dsmp evaluate",
                        path) from None
    except (OSError, ValueError) as exc:
        raise DsmpError(f"is not readable JSON ({exc}); re-run dsmp evaluate", path) from None
    if not isinstance(data, dict):
        raise DsmpError("is not a dsmp report (not a JSON object); re-run dsmp evaluate", path)
    if kind == "dsmp-region" and "format" not in data:
        data = {"format": kind, "format_version": 1, **data}
    check(data, SCHEMAS[kind], path)
    return data


def png_problem(data: bytes) -> str | None:
    """Why ``data`` is not a whole PNG image, or None: the signature, an IHDR chunk first with
    sane dimensions, every chunk within the file with a valid CRC, and IEND last (the
    structure, not the pixels: nothing is decompressed)."""
    import struct
    import zlib

    if not data.startswith(PNG_SIGNATURE):
        return "has no PNG signature"
    at, first = len(PNG_SIGNATURE), True
    while at < len(data):
        if len(data) - at < 12:
            return f"is cut short (a chunk header at byte {at} is incomplete)"
        length, kind = struct.unpack(">I4s", data[at:at + 8])
        end = at + 12 + length
        if end > len(data):
            return (f"is cut short (its '{kind.decode('latin-1')}' chunk runs past the end of "
                    "the file)")
        body = data[at + 8:end - 4]
        if zlib.crc32(kind + body) != struct.unpack(">I", data[end - 4:end])[0]:
            return f"is damaged (its {kind.decode('latin-1')!r} chunk fails its CRC)"
        if first:
            if kind != b"IHDR" or length != 13:
                return "has no IHDR chunk first"
            width, height, depth, colour = struct.unpack(">IIBB", body[:10])
            if not (0 < width <= MAX_PNG_SIDE and 0 < height <= MAX_PNG_SIDE
                    and width * height <= MAX_PNG_PIXELS):
                return (f"claims {width} x {height} pixels (dsmp's figures are at most "
                        f"{MAX_PNG_SIDE} on a side)")
            if depth not in PNG_DEPTHS.get(colour, ()):
                return f"has an invalid IHDR (bit depth {depth}, colour type {colour})"
            first = False
        elif kind == b"IEND":
            return None if end == len(data) else "has data after its IEND chunk"
        at = end
    return "is cut short (no IEND chunk)" if not first else "is cut short (no IHDR chunk)"


def _png(path: Path) -> bytes:
    """The bytes of a figure: a regular file (not a link) that is a whole PNG image."""
    if path.is_symlink() or not path.is_file():
        raise DsmpError("is a symbolic link or not a regular file; the report embeds only the "
                        "PNG files dsmp plot wrote into the folder", path)
    if path.stat().st_size > MAX_PNG_BYTES:
        raise DsmpError(f"is larger than {MAX_PNG_BYTES // 2**20} MiB; not a figure dsmp plot "
                        "wrote: remove it from the folder", path)
    data = path.read_bytes()
    problem = png_problem(data)
    if problem is not None:
        raise DsmpError(f"is not a PNG image ({problem}); remove it from the folder or re-run "
                        "dsmp plot", path)
    return data


REPLAY_PAGE = "replay.html"
# the files of a task folder the report reads (besides its PNG figures; the replay is linked)
TASK_FILES = ("region.json", "metrics.json", "dataset.h5", "model.h5", REPLAY_PAGE)


def report_inputs(folders: list[Path]) -> list[Path]:
    """The files :func:`build_report` reads from the task folders."""
    return [p for f in folders if f.is_dir()
            for p in [*(f / name for name in TASK_FILES if name != REPLAY_PAGE),
                      *sorted(f.glob("*.png"))]]


MAX_REPLAY_BYTES = 256 * 1024 * 1024  # read for its summary only


def replay_link(folder: Path, page_path: Path | None = None) -> str:
    """A link to the folder's ``replay.html`` (relative to the report at ``page_path``), with
    what the replay shows when the page says (its rollouts, duration and frame rate); ``""``
    without one."""
    import os
    import re
    from urllib.parse import quote

    replay = folder / REPLAY_PAGE
    if not replay.is_file():
        return ""
    base = page_path.parent if page_path is not None else Path(".")
    href = Path(os.path.relpath(replay.resolve(), base.resolve())).as_posix()
    what = ""
    try:
        if replay.stat().st_size <= MAX_REPLAY_BYTES:
            text = replay.read_text(encoding="utf-8", errors="replace")
            found = re.search(r'<script type="application/json" id="dsmp-replay">(.*?)'
                              r"</script>", text, re.DOTALL)
            meta = json.loads(found.group(1).replace("<\\/", "</")) if found else None
            if isinstance(meta, dict) and isinstance(meta.get("rollouts"), list):
                rollouts = [r for r in meta["rollouts"] if isinstance(r, dict)]
                robots = sorted({robot_label(r.get("robot")) for r in rollouts})
                what = (f" {len(rollouts)} rollout{'s' * (len(rollouts) != 1)} on "
                        f"{', '.join(robots)}, {_cell(meta.get('duration'))} s at "
                        f"{_cell(meta.get('fps'))} frames/s.")
    except (OSError, ValueError, AttributeError):
        what = ""
    return (f'<h3>3-D replay</h3><p><a href="{html.escape(quote(href))}">{REPLAY_PAGE}</a>: '
            "the arm animated along the rollout, with the target frame, the demonstrations, "
            "the reproduced path and the perturbations; a time slider and play (its own page, "
            f"opens offline).{html.escape(what)}</p>")


def section(folder: Path, page_path: Path | None = None) -> str:
    """One task folder: its tables, the link to its replay, then its figures."""
    if not folder.is_dir():
        raise DsmpError("is not a folder; give the task output folders (e.g. out/katana_brick)",
                        folder)
    pngs = sorted(folder.glob("*.png"), key=_figure_order)
    if not pngs and not any((folder / name).exists() for name in TASK_FILES):
        raise DsmpError(f"holds nothing dsmp wrote for a report (no {', '.join(TASK_FILES)} "
                        "or PNG figures); give a task folder that dsmp evaluate or dsmp plot "
                        "wrote into", folder)
    parts = [f"<h2>{html.escape(folder.name)}</h2>"]
    region = folder / "region.json"
    if region.exists():
        parts += ["<h3>Region of applicability</h3>",
                  region_table(_read_json(region, "dsmp-region"))]
    metrics = folder / "metrics.json"
    if metrics.exists():
        parts += ["<h3>Rollouts</h3>", metrics_table(_read_json(metrics, "dsmp-metrics"))]
    for name, title in (("dataset.h5", "Demonstrations"), ("model.h5", "Model")):
        if (folder / name).is_file():
            parts += [f"<h3>{title}</h3>", _summary_block(folder / name)]
    link = replay_link(folder, page_path)
    if link:
        parts.append(link)
    for png in pngs:
        data = base64.b64encode(_png(png)).decode("ascii")
        parts.append(f'<figure><img alt="{html.escape(png.stem)}" '
                     f'src="data:image/png;base64,{data}"><figcaption>'
                     f"{html.escape(caption(png.name))} <code>{html.escape(png.name)}</code>"
                     "</figcaption></figure>")
    return "\n".join(parts)


# The figures dsmp plot writes, in pipeline order, with what each shows.
CAPTIONS = {
    "paths.png": "The demonstrations (and rollouts) where they go: in 3-D with orientation "
                 "triads, or in the plane of a planar task (paper Fig. 3, 7).",
    "phase_position.png": "Position DS: each variable against its velocity, the GMM's "
                          "components and the GMR read-out over the demonstrations "
                          "(Fig. 4-6).",
    "phase_orientation.png": "Orientation DS: each rotation-vector component against its "
                             "rate, the GMM and the GMR read-out.",
    "streamlines.png": "The position DS's streamlines on planes through the attractor, with "
                       "the box of the region of applicability.",
    "sweep_summary.png": "All rollouts: final position against orientation error, coloured "
                         "by outcome, and the count of each outcome.",
}
ROLLOUT_CAPTIONS = {
    "_timeline.png": "Rollout '{}': position and orientation errors against time, "
                     "perturbations marked.",
    "_joints.png": "Rollout '{}': joint trajectories against their limits.",
}


def caption(name: str) -> str:
    """What the figure ``name`` shows (its file name when dsmp does not know it)."""
    if name in CAPTIONS:
        return CAPTIONS[name]
    for suffix, text in ROLLOUT_CAPTIONS.items():
        if name.endswith(suffix):
            return text.format(name[: -len(suffix)])
    return "Figure"


def _figure_order(path: Path) -> tuple[int, str, int]:
    known = list(CAPTIONS)
    if path.name in known:
        return (known.index(path.name), "", 0)
    for i, suffix in enumerate(ROLLOUT_CAPTIONS):
        if path.name.endswith(suffix):
            return (len(known), path.name[: -len(suffix)], i)
    return (len(known) + 1, path.name, 0)


def _summary_block(path: Path) -> str:
    """``dsmp inspect``'s text of a dataset or model, escaped (a damaged file: one line)."""
    from dsmp.summary import render_text, summarise

    return f"<pre>{html.escape(render_text(summarise(path)))}</pre>"


def generated_line() -> str:
    """``dsmp VERSION, DATE`` (UTC; ``SOURCE_DATE_EPOCH`` when set)."""
    import os
    from datetime import UTC, datetime

    from dsmp import __version__

    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    when = (datetime.fromtimestamp(int(epoch), UTC) if epoch and epoch.isdigit()
            else datetime.now(UTC))
    return f"Generated by dsmp {__version__} on {when:%Y-%m-%d %H:%M} UTC."


def build_report(folders: list[Path], title: str = "dsmp report",
                 page_path: Path | None = None) -> str:
    """The whole page (``page_path``: where it will be written, for the replay links)."""
    if not folders:
        raise DsmpError("no task folders given")
    body = "\n".join(section(Path(f), page_path) for f in folders)
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{STYLE}</style></head><body>"
            f"<h1>{html.escape(title)}</h1>\n{body}\n"
            f"<footer><p>{html.escape(generated_line())}</p></footer></body></html>\n")
