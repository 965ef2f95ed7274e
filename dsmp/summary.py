"""Readable summaries of dataset and model files (``dsmp inspect``)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from dsmp.demonstrations import target_offsets
from dsmp.errors import DsmpError
from dsmp.formats import dataset as dataset_format
from dsmp.formats import model as model_format
from dsmp.formats import rollout as rollout_format
from dsmp.formats.hdf5 import file_format, reader
from dsmp.validation import counted

BYTES_PER_FLOAT = 8


def _step_cost(s: dict) -> str:
    """The loop's cost per step and the QP's solve times, as far as the rollout records them
    (files from before ``loop_step_us`` have only the QP times)."""
    parts = []
    if s.get("loop_step_us") is not None:
        parts.append(f"{s['loop_step_us']:.0f} us per simulated step")
    qp = s.get("qp_time_us") or {}
    if qp.get("p50") is not None:
        parts.append(f"QP p50 {qp['p50']:.0f} us, p99 {qp['p99']:.0f} us (steps timed one by "
                     "one)")
    return "; ".join(parts) or "not timed"


@reader
def summarise(path: str | Path) -> dict[str, Any]:
    """A JSON-able summary of a dsmp dataset or model file."""
    fmt = file_format(path)
    if fmt == dataset_format.FORMAT:
        return dataset_summary(path)
    if fmt == model_format.FORMAT:
        return model_summary(path)
    if fmt == rollout_format.FORMAT:
        return rollout_summary(path)
    raise DsmpError(f"dsmp inspect does not know the format '{fmt}'", path)


def _demo_floats(dataset: dataset_format.Dataset) -> int:
    """Floats needed to store the demonstrations as ``[state; velocity]`` samples."""
    per_sample = 2 * dataset.position_dim + (6 if dataset.has_orientation else 0)
    return dataset.n_samples * per_sample


def dataset_summary(path: str | Path) -> dict[str, Any]:
    ds = dataset_format.read_dataset(path)
    demos = []
    offsets = target_offsets(ds.demos)
    for i, d in enumerate(ds.demos):
        entry: dict[str, Any] = {
            "name": d.name,
            "source": d.source,
            "source_demo_id": d.source_demo_id,
            "samples": d.n_samples,
            "duration_s": round(float(d.t[-1]), 6),
            "trimmed_head": d.trimmed[0],
            "trimmed_tail": d.trimmed[1],
        }
        if d.position is not None:
            speed = np.linalg.norm(d.velocity, axis=1)  # smoothed: noise adds no length
            entry["path_length_m"] = round(float(np.trapezoid(speed, d.t)), 6)
            entry["start_distance_m"] = round(float(np.linalg.norm(d.position[0])), 6)
            entry["end_distance_m"] = round(float(np.linalg.norm(d.position[-1])), 6)
            entry["peak_speed_m_s"] = round(float(np.linalg.norm(d.velocity, axis=1).max()), 6)
        if d.rotvec is not None:
            entry["start_angle_deg"] = round(math.degrees(float(np.linalg.norm(d.rotvec[0]))), 4)
            entry["end_angle_deg"] = round(math.degrees(float(np.linalg.norm(d.rotvec[-1]))), 4)
        if d.target_position is not None:
            entry["target_position_m"] = [round(float(v), 6) for v in d.target_position[-1]]
            entry["target_offset_mm"] = round(1000.0 * float(offsets[0][i]), 4)
        if d.target_quaternion is not None:
            entry["target_quaternion"] = [round(float(v), 6) for v in d.target_quaternion[-1]]
            entry["target_offset_deg"] = round(math.degrees(float(offsets[1][i])), 4)
        demos.append(entry)
    return {
        "file": str(path),
        "format": dataset_format.FORMAT,
        "position_dim": ds.position_dim,
        "has_orientation": ds.has_orientation,
        "n_demos": len(ds.demos),
        "n_samples": ds.n_samples,
        "file_bytes": Path(path).stat().st_size,
        "demonstration_bytes": _demo_floats(ds) * BYTES_PER_FLOAT,
        "inputs": ds.provenance.get("inputs", []),
        "options": ds.provenance.get("options", {}),
        "demos": demos,
    }


def model_summary(path: str | Path) -> dict[str, Any]:
    policy = model_format.read_model(path)
    systems = {}
    parameter_floats = 0
    demo_floats = 0
    for ds in policy.systems:
        k, dim = ds.gmr.n_components, 2 * ds.dim
        floats = k + k * dim + k * dim * (dim + 1) // 2  # priors, means, unique covariances
        parameter_floats += floats
        demo_floats += int(ds.info.get("n_samples", 0)) * dim
        entry: dict[str, Any] = {
            "representation": ds.representation,
            "state_dim": ds.dim,
            "n_components": k,
            "n_samples": int(ds.info.get("n_samples", 0)),
            "log_likelihood": round(float(ds.info.get("log_likelihood", float("nan"))), 6),
            "bic": round(float(ds.info.get("bic", float("nan"))), 6),
            "init": ds.info.get("init"),
            "seed": int(ds.info.get("seed", 0)),
            "reg_covar": float(ds.info.get("reg_covar", float("nan"))),
            "converged": bool(ds.info.get("converged", False)),
            "stability": ds.info.get("stability", "none"),
            "attractor": [round(float(v), 9) for v in ds.attractor],
            "bounding_box": [[round(float(v), 9) for v in row] for row in ds.bounding_box],
            "parameter_bytes": floats * BYTES_PER_FLOAT,
        }
        entry["fitted_components"] = int(ds.info.get("n_components", k))
        if ds.info.get("bic_curve"):
            entry["bic_curve"] = [[int(a), round(float(b), 6)] for a, b in ds.info["bic_curve"]]
        selection = ds.info.get("selection")
        if isinstance(selection, dict):
            entry["selection"] = selection
        systems[ds.name] = entry
    coupling = policy.coupling
    if coupling is not None:
        dim = coupling.gmr.in_dim + coupling.gmr.out_dim
        floats = coupling.gmr.n_components * (1 + dim + dim * (dim + 1) // 2) + 3
        parameter_floats += floats
        systems["coupling"] = {
            "kind": {1: "orientation follows progress",
                     4: "orientation follows position and progress"}.get(
                         coupling.gmr.in_dim, "orientation follows position"),
            "n_components": coupling.gmr.n_components,
            "gain_per_s": round(float(coupling.gain), 9),
            "max_angle_deg": round(float(np.degrees(coupling.max_angle)), 6),
            "parameter_bytes": floats * BYTES_PER_FLOAT,
        }
    return {
        "file": str(path),
        "format": model_format.FORMAT,
        "systems": systems,
        "file_bytes": Path(path).stat().st_size,
        "parameter_bytes": parameter_floats * BYTES_PER_FLOAT,
        "demonstration_bytes": demo_floats * BYTES_PER_FLOAT,
        "compression_ratio": round(demo_floats / parameter_floats, 3) if parameter_floats else 0,
        "provenance": policy.provenance,
    }


def rollout_summary(path: str | Path) -> dict[str, Any]:
    _, attrs = rollout_format.read_rollout(path)
    scenario = attrs.get("scenario") or {}
    return {
        "file": str(path),
        "format": rollout_format.FORMAT,
        "file_bytes": Path(path).stat().st_size,
        "robot": attrs.get("robot"),
        "ik": attrs.get("ik"),
        "coupling": attrs.get("coupling"),
        "position_only": bool(attrs.get("position_only", False)),
        "dt": attrs.get("dt"),
        "scenario": scenario.get("name") if scenario else None,
        "events": [e.get("type") for e in attrs.get("events", [])],
        "summary": attrs.get("summary", {}),
    }


def _trimmed(demo: dict[str, Any]) -> str:
    """Samples the trim removed at the head and tail, ``head+tail``."""
    return f"{demo.get('trimmed_head', 0)}+{demo.get('trimmed_tail', 0)}"


def render_text(summary: dict[str, Any]) -> str:
    """The summary as a few readable lines."""
    lines = [f"{summary['file']}: {summary['format']}, {summary['file_bytes']} bytes on disk"]
    if summary["format"] == rollout_format.FORMAT:
        from dsmp.evaluation import describe_outcome

        s = summary["summary"]
        state = f"converged at {s['converged_time_s']:.2f} s" if s.get("converged") else \
            f"not converged after {s['duration_s']:.2f} s ({describe_outcome(s)})"
        # a position-only rollout never controlled its orientation: neither coupling nor error
        position_only = summary.get("position_only", False)
        control = "position only" if position_only else summary["coupling"]
        lines.append(
            f"  robot {summary['robot']}, IK {summary['ik']}, {control}, dt "
            f"{summary['dt']} s, scenario {summary['scenario'] or 'none'} "
            f"({', '.join(summary['events']) or 'no events'})")
        error = f"{s['final_position_error_m'] * 1000:.2f} mm" + (
            "" if position_only else f", {s['final_orientation_error_deg']:.2f} deg")
        lines.append(
            f"  {state}; final error {error}; {s['qp_failures']} QP fallbacks, "
            f"{s['joint_limit_violations']} joint-limit violations; {_step_cost(s)}")
        return "\n".join(lines)
    if summary["format"] == dataset_format.FORMAT:
        dims = []
        if summary["position_dim"]:
            dims.append(f"{summary['position_dim']}-D position")
        if summary["has_orientation"]:
            dims.append("orientation")
        lines.append(
            f"  {counted(summary['n_demos'], 'demonstration')}, "
            f"{counted(summary['n_samples'], 'sample')}, "
            f"{' + '.join(dims)} in the target frame"
        )
        header = (f"  {'demo':<10} {'source':<22} {'samples':>7} {'dur s':>7} {'path m':>8} "
                  f"{'start m':>8} {'end mm':>7} {'start deg':>9} {'end deg':>8} "
                  f"{'target mm':>9} {'target deg':>9} {'trimmed':>9}")
        lines.append(header)
        for d in summary["demos"]:
            def fmt(key: str, scale: float = 1.0, width: int = 8, prec: int = 3,
                    d: dict[str, Any] = d) -> str:
                return f"{d[key] * scale:>{width}.{prec}f}" if key in d else " " * width
            src = f"{d['source']}#{d['source_demo_id']}"
            lines.append(
                f"  {d['name']:<10} {src[-22:]:<22} {d['samples']:>7} {d['duration_s']:>7.2f} "
                f"{fmt('path_length_m')} {fmt('start_distance_m')} "
                f"{fmt('end_distance_m', 1000, 7, 2)} {fmt('start_angle_deg', 1, 9, 1)} "
                f"{fmt('end_angle_deg', 1, 8, 2)} {fmt('target_offset_mm', 1, 9, 2)} "
                f"{fmt('target_offset_deg', 1, 9, 2)} "
                f"{_trimmed(d):>9}"
            )
        lines.append(f"  demonstrations as [state; velocity] floats: "
                     f"{summary['demonstration_bytes']} bytes")
    else:
        for name, s in summary["systems"].items():
            if name == "coupling":
                what = s["kind"].removeprefix("orientation follows ")
                lines.append(f"  coupling: the orientation follows {what} (K = "
                             f"{s['n_components']}, tracking gain {s['gain_per_s']:.3g}/s, "
                             f"desired angle at most {s['max_angle_deg']:.1f} deg)")
                continue
            fitted = s.get("fitted_components", s["n_components"])
            k_text = f"{fitted}" + (" + background" if s["n_components"] > fitted else "")
            lines.append(
                f"  {name}: {s['representation']} ({s['state_dim']}-D), K = {k_text}, "
                f"{s['n_samples']} samples, log-likelihood {s['log_likelihood']:.1f}, "
                f"BIC {s['bic']:.1f}, init {s['init']}, seed {s['seed']}, "
                f"reg_covar {s['reg_covar']:g}, stability {s['stability']}"
            )
            if "bic_curve" in s:
                curve = ", ".join(f"{k}:{b:.0f}" for k, b in s["bic_curve"])
                lines.append(f"    BIC by K: {curve}")
            if "selection" in s:
                scores = ", ".join(
                    f"{c['stability']} K={c['components']}:"
                    + (f"{c['score']:.3f}" if c.get("score") is not None else "failed")
                    for c in s["selection"].get("candidates", []))
                lines.append(f"    held-out rollout score (lower is better): {scores}")
        lines.append(
            f"  parameters {summary['parameter_bytes']} bytes vs demonstrations "
            f"{summary['demonstration_bytes']} bytes "
            f"({summary['compression_ratio']:.1f}x smaller)"
        )
    return "\n".join(lines)
