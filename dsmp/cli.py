"""The ``dsmp`` command line: parse, call the library, write.  Nothing numerical lives here."""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from dsmp import __version__, progress
from dsmp import options as opt
from dsmp.errors import DsmpError
from dsmp.formats.demo_csv import ANGLE_UNITS, LENGTH_UNITS, TIME_UNITS
from dsmp.jsontext import dumps
from dsmp.validation import (
    COUPLINGS,
    STABILITY_MODES,
    TRIMS,
    check_ingest_setting,
    check_order,
    printable,
    printable_strings,
)

ROBOT_URDF_OPTION = click.option(
    "--robot-urdf", default=None, type=opt.Given(),
    help="The URDF of rollouts reproduced on a URDF path (for joint margins and plots); a "
         "path recorded in a rollout file is never opened by itself.")


def _dask_address(_ctx: click.Context, _param: click.Parameter, value: str | None) -> str | None:
    """Check a --dask address before any work (its parse needs the distributed package)."""
    if value is None:
        return None
    from dsmp.sweep import check_dask_address

    return check_dask_address(value)


force_option = click.option(
    "--force", is_flag=True,
    help="Replace existing output files (each only once its replacement is complete); "
         "without it an existing output is an error.")


KERNELS = ("kernel.task-", "qp_kernel.qp_data-", "fast_loop.run_steps-")  # cache file prefixes


def kernels_cached(places: list[Path] | None = None) -> bool:
    """Whether numba's disk cache holds the control kernels (``kernel.task``,
    ``qp_kernel.qp_data`` and the compiled loop's ``fast_loop.run_steps``) in ``places``
    (default: the package's ``__pycache__`` folders and ``NUMBA_CACHE_DIR``)."""
    if places is None:
        package = Path(__file__).resolve().parent
        places = [package / "sim" / "__pycache__", package / "control" / "__pycache__"]
        if os.environ.get("NUMBA_CACHE_DIR"):
            places.append(Path(os.environ["NUMBA_CACHE_DIR"]))
    found = {name for place in places if place.is_dir()
             for name in KERNELS if any(place.rglob(f"{name}*.nbi"))}
    return len(found) == len(KERNELS)


def note_first_compile() -> None:
    """On a terminal, say so when the kernels are not cached yet: the first run after an
    install compiles them, once, for 1-2 minutes (quiet in pipes and logs, like the progress
    bars)."""
    if sys.stderr.isatty() and not kernels_cached():
        click.echo("first run: compiling dsmp's control kernels (1-2 minutes, once; the result "
                   "is cached for the next runs; 'dsmp compile' does it ahead)", err=True)


def _sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="dsmp")
def cli() -> None:
    """Learn robot motions from demonstrations as dynamical systems (GMM/GMR).

    Pipeline: ingest (CSV -> dataset.h5), fit (-> model.h5), reproduce (-> rollout.h5),
    evaluate (-> metrics.json), plot (-> PNG), report (-> HTML); inspect, validate.
    """


@cli.command()
@click.argument("csv_files", nargs=-1, required=True, metavar="DEMO.csv...")
@click.option("-o", "--output", required=True, type=opt.Output(),
              help="Dataset file to write (HDF5).")
@click.option("--length-unit", default="m", show_default=True,
              type=click.Choice(list(LENGTH_UNITS)), help="Unit of the position columns.")
@click.option("--angle-unit", default="rad", show_default=True,
              type=click.Choice(list(ANGLE_UNITS)), help="Unit of the 'phi' column.")
@click.option("--time-unit", default="s", show_default=True,
              type=click.Choice(list(TIME_UNITS)), help="Unit of the 't' column.")
@click.option("--window", default=0.15, show_default=True, type=float,
              help="Derivative window in seconds (local polynomial fit).")
@click.option("--order", default=2, show_default=True, type=int,
              help="Degree of the local polynomial.")
@click.option("--trim", default="head", show_default=True,
              type=click.Choice(TRIMS),
              help="Cut the motionless head and/or tail of each demonstration (the still "
                   "tail at the target teaches the DS that the velocity vanishes there).")
@click.option("--still-speed", default=0.01, show_default=True, type=float,
              help="Below this speed (m/s) the end effector counts as still.")
@click.option("--still-angular-speed", default=0.2, show_default=True, type=float,
              help="Below this angular speed (rad/s) the end effector counts as still.")
@click.option("--axis-hold-angle", default=5.0, show_default=True, type=float,
              help="Degrees below which the axis-angle axis is held (it is undefined at 0).")
@click.option("--position-frame", default="mean", show_default=True,
              type=click.Choice(["mean", "demo"]),
              help="Without target columns (the final pose is the target): express positions "
                   "in one frame, the demos' mean final orientation, or each in its own.")
@click.option("--allow-implausible", is_flag=True,
              help="Skip the unit checks: ingest positions beyond 10 m from the origin, speeds "
                   "beyond 10 m/s or 50 rad/s, samples over 0.5 s apart, |phi| beyond 2 pi or "
                   "demos whose sizes differ 50x (by default an error naming the unit option).")
@force_option
def ingest(csv_files: tuple[str, ...], output: str, length_unit: str, angle_unit: str,
           time_unit: str, window: float, order: int, trim: str, still_speed: float,
           still_angular_speed: float, axis_hold_angle: float, position_frame: str,
           allow_implausible: bool, force: bool) -> None:
    """Read demonstration CSVs into one dataset (poses in the target's frame).

    Data an arm's end effector cannot have produced (a unit mistake, as a rule) are refused
    unless --allow-implausible.

    Example: dsmp ingest sample_data/katana_brick/*.csv -o out/katana_brick/dataset.h5
    """
    from dsmp.demonstrations import (
        TARGET_SPREAD_WARNING,
        IngestOptions,
        check_consistent,
        check_plausible,
        check_window,
        process_demonstrations,
        target_offsets,
    )
    from dsmp.formats.dataset import Dataset, write_dataset
    from dsmp.formats.demo_csv import read_demo_csv
    from dsmp.formats.files import check_output_path

    check_output_path(output, [f for f in csv_files if f != "-"], force)
    for key, value in (("window", window), ("still_speed", still_speed),
                       ("still_angular_speed", still_angular_speed),
                       ("axis_hold_angle", axis_hold_angle)):  # the API's rules
        check_ingest_setting(key, value, "--" + key.replace("_", "-"))
    check_order(order, "--order")
    options = IngestOptions(
        window=window, order=order, trim=trim, still_speed=still_speed,
        still_angular_speed=still_angular_speed, axis_hold_angle=math.radians(axis_hold_angle),
        position_frame=position_frame,
    )
    files = [read_demo_csv(p, length_unit, angle_unit, time_unit) for p in csv_files]
    raws = [raw for f in files for raw in f.demonstrations]
    check_consistent(raws)
    if not allow_implausible:
        check_plausible(raws, length_unit, angle_unit, time_unit)
    source = click.get_current_context().get_parameter_source("window")
    if source is not click.core.ParameterSource.DEFAULT:  # the default window is clipped
        check_window(raws, options)
    first = raws[0]
    implicit = all(r.target_position is None and r.target_quaternion is None for r in raws)
    inputs = [{"file": Path(f.path).name, "sha256": f.sha256, "demos": len(f.demonstrations)}
              for f in files]
    demos = process_demonstrations(raws, options)
    del files, raws  # what the demonstrations do not hold is freed before the write
    provenance: dict[str, Any] = {
        "command": "ingest",
        "output": Path(output).name,
        "inputs": inputs,
        "options": {
            "length_unit": length_unit, "angle_unit": angle_unit, "time_unit": time_unit,
            "window_s": window, "order": order, "trim": trim, "still_speed": still_speed,
            "still_angular_speed": still_angular_speed, "axis_hold_angle_deg": axis_hold_angle,
            "position_frame": position_frame, "allow_implausible": allow_implausible,
            "derivative": "local-polynomial (Savitzky-Golay)",
        },
    }
    dataset = Dataset(
        demos=demos,
        position_dim=0 if first.position is None else first.position.shape[1],
        has_orientation=first.quaternion is not None,
        provenance=provenance,
    )
    del first
    write_dataset(output, dataset, order, window, replace=force)
    # without target columns each demo's final pose is its target: a wide spread of them is
    # worth a word (with target columns, different targets are what was recorded)
    dist, angle = target_offsets(demos)
    limit_p, limit_r = TARGET_SPREAD_WARNING
    if implicit and (dist.max(initial=0.0) > limit_p or angle.max(initial=0.0) > limit_r):
        click.echo(f"warning: the demonstrations' targets (their final poses) differ by up to "
                   f"{dist.max() * 1000:.1f} mm and {math.degrees(angle.max()):.1f} degrees "
                   "from their mean (the model's reference target); dsmp inspect shows each",
                   err=True)
    click.echo(f"wrote {printable(output)}: {len(demos)} demonstrations, "
               f"{dataset.n_samples} samples", err=True)


def _components(value: str) -> int | None:
    if value == "auto":
        return None
    try:
        k = int(value)
    except ValueError:
        raise DsmpError(f"--components must be a positive integer or 'auto', got '{value}'") \
            from None
    if k < 1:
        raise DsmpError(f"--components must be at least 1, got {k}")
    return k


@cli.command()
@click.argument("dataset_file", metavar="DATASET.h5")
@click.option("-o", "--output", required=True, type=opt.Output(),
              help="Model file to write (HDF5).")
@click.option("--components", default="auto", show_default=True,
              help="Number of Gaussians K, or 'auto' to choose it by --select.")
@click.option("--select", "selection", default="rollout", show_default=True,
              type=click.Choice(["rollout", "bic"]),
              help="How 'auto' K (and --stability auto) are chosen: rollouts from left-out "
                   "demonstrations' starts scored against them, or BIC (K only).")
@click.option("--samples-per-demo", default=200, show_default=True,
              type=opt.count(0, opt.MAX_SAMPLES_PER_DEMO),
              help="Fit on at most this many samples of each demonstration, evenly spaced "
                   "(0: all).")
@click.option("--min-components", default=1, show_default=True,
              type=opt.count(1, opt.MAX_COMPONENTS),
              help="Smallest K tried by --components auto.")
@click.option("--max-components", default=10, show_default=True,
              type=opt.count(1, opt.MAX_COMPONENTS),
              help="Largest K tried by --components auto.")
@click.option("--init", "init", default="mesh", show_default=True,
              type=click.Choice(["mesh", "kmeans++"]),
              help="k-means seeding: uniform mesh over the phase (the paper) or k-means++.")
@click.option("--seed", default=0, show_default=True, type=opt.SEED, help="Random seed.")
@click.option("--reg-covar", default=1e-3, show_default=True, type=opt.positive(10.0),
              help="Covariance regularisation, relative to each dimension's data variance.")
@click.option("--orientation", default="rotvec", show_default=True,
              type=click.Choice(["rotvec", "axis-angle"]),
              help="State of the orientation DS.")
@click.option("--only", "which", default="both", show_default=True,
              type=click.Choice(["both", "position", "orientation"]),
              help="Fit only one of the two DS.")
@click.option("--stability", default="auto", show_default=True,
              type=click.Choice(STABILITY_MODES),
              help="diffeo: the demonstrations' path straightened by a learned "
                   "diffeomorphism, a straight approach pulled back (exact certificate); "
                   "global: GMR repaired to converge from everywhere (Lyapunov certificate); "
                   "lpv: a mixture of stable linear systems (exact certificate); auto: the "
                   "best of the three by --select rollout; local: f(0) = 0 and a Hurwitz "
                   "Jacobian there; none: Eq. 7 alone.")
@click.option("--lyapunov", default="quadratic", show_default=True,
              type=click.Choice(["identity", "quadratic", "wsaqf"]),
              help="Lyapunov candidate of --stability global.")
@click.option("--lyapunov-terms", default=3, show_default=True,
              type=opt.count(0, opt.MAX_LYAPUNOV_TERMS),
              help="Asymmetric terms of a wsaqf Lyapunov function.")
@click.option("--decay-rate", default=None, type=opt.positive(1000.0, "1/s"),
              help="Minimum decay rate alpha (1/s) near the attractor [default: 12 / "
                   "median demonstration duration for global, 3 / duration for lpv].")
@click.option("--local-radius", default=0.1, show_default=True, type=opt.positive(100.0),
              help="Radius of the local repair, in standard deviations of the states.")
@click.option("--orientation-coupling", default="progress", show_default=True,
              type=click.Choice(COUPLINGS),
              help="progress: the desired orientation learned as a function of the position "
                   "DS's progress (its Lyapunov value), tracked; hybrid: of position and "
                   "progress; position: of position; none: the paper's independent "
                   "orientation DS.")
@click.option("--coupling-gain", default=10.0, show_default=True,
              type=opt.positive(1000.0),
              help="Tracking gain of --orientation-coupling position, in e-folds of the "
                   "tracking error per demonstration duration.")
@click.option("--background", default=1e-3, show_default=True,
              type=opt.Number(0.0, 0.5, open_high=True),
              help="Weight of the broad mixture component that heads for the target where "
                   "the demonstrations thin out (0: none).")
@force_option
def fit(dataset_file: str, output: str, components: str, min_components: int,
        max_components: int, init: str, seed: int, reg_covar: float, orientation: str,
        which: str, stability: str, lyapunov: str, lyapunov_terms: int,
        decay_rate: float | None, local_radius: float, selection: str,
        samples_per_demo: int, orientation_coupling: str, coupling_gain: float,
        background: float, force: bool) -> None:
    """Learn the position and orientation DS (GMM + GMR) of a dataset.

    Example: dsmp fit out/katana_brick/dataset.h5 -o out/katana_brick/model.h5 --seed 1
    """
    from dsmp.formats.dataset import read_dataset
    from dsmp.formats.files import check_output_path
    from dsmp.formats.model import write_model
    from dsmp.learn.fit import fit_options, fit_policy

    check_output_path(output, [dataset_file], force)
    k = _components(components)
    if not 1 <= min_components <= max_components:
        raise DsmpError("need 1 <= --min-components <= --max-components")
    if samples_per_demo < 0 or samples_per_demo == 1:
        raise DsmpError(f"--samples-per-demo must be 0 (all) or at least 2, got "
                        f"{samples_per_demo}")
    dataset = read_dataset(dataset_file)
    options = fit_options(
        components=k, min_components=min_components, max_components=max_components, init=init,
        seed=seed, reg_covar=reg_covar, orientation=orientation, which=which,
        stability=stability, lyapunov=lyapunov, lyapunov_terms=lyapunov_terms,
        decay_rate=decay_rate, local_radius=local_radius, selection=selection,
        samples_per_demo=samples_per_demo, orientation_coupling=orientation_coupling,
        coupling_gain=coupling_gain, background=background,
    )
    if options.selection == "rollout":
        note_first_compile()
    with progress.activity("fitting", unit=" EM fits"):
        policy = fit_policy(dataset, options)
    policy.provenance = {
        "command": "fit",
        "dataset": {"file": Path(dataset_file).name, "sha256": _sha256(dataset_file)},
        "dataset_inputs": dataset.provenance.get("inputs", []),
        "fit_options": policy.provenance["fit_options"],
        "reference_target": policy.provenance["reference_target"],
    }
    write_model(output, policy, replace=force)
    parts = [f"{ds.name} K = {ds.components_label} ({ds.stability})" for ds in policy.systems]
    if policy.coupling is not None:
        parts.append(f"orientation coupled to {getattr(policy.coupling, 'kind', 'position')}")
    click.echo(f"wrote {printable(output)}: {', '.join(parts)}", err=True)


@cli.command()
@click.argument("files", nargs=-1, required=True, metavar="FILE.h5...")
@click.option("--format", "fmt", default="table", show_default=True,
              type=click.Choice(["table", "json"]), help="What to print.")
@click.option("--json", "as_json", is_flag=True, hidden=True, help="The same as --format json.")
def inspect(files: tuple[str, ...], fmt: str, as_json: bool) -> None:
    """Summarise dataset, model or rollout files (JSON: one object, or a list for several).

    Example: dsmp inspect out/katana_brick/dataset.h5 out/katana_brick/model.h5
    """
    from dsmp.summary import render_text, summarise

    summaries = [summarise(f) for f in files]  # every file read before anything is printed
    if as_json or fmt == "json":
        shown = summaries[0] if len(summaries) == 1 else summaries
        click.echo(dumps(shown))
    else:
        click.echo("\n\n".join(render_text(printable_strings(s)) for s in summaries))


@cli.command()
@click.argument("rollout_files", nargs=-1, metavar="[ROLLOUT.h5...]")
@click.option("--dataset", "dataset_file", default=None, type=opt.Given(), metavar="DATASET.h5",
              help="Compare the rollouts with these demonstrations: mean distance (mm, deg) "
                   "from the nearest, time over its duration, velocity RMSE, e_dot.")
@click.option("--held-out", "held_out_file", default=None, type=opt.Given(), metavar="DATASET.h5",
              help="Demonstrations kept out of the fit (ingested alone): each rollout is "
                   "also measured against the one starting nearest it, over the demo-to-demo "
                   "floor.")
@click.option("--model", "model_file", default=None, type=opt.Given(), metavar="MODEL.h5",
              help="Without rollouts: the model's region of applicability.")
@click.option("--region", "factor", default=2.0, show_default=True, type=opt.positive(1000.0),
              help="With --model: scale of the demonstrations' bounding box the starts fill.")
@click.option("--starts", default=200, show_default=True, type=opt.count(1, opt.MAX_STARTS),
              help="With --model: number of starts.")
@click.option("--seed", default=0, show_default=True, type=opt.SEED,
              help="With --model: seed of the starts.")
@click.option("--time-budget", default=None, type=opt.positive(1e5, "s"),
              help="With --model: seconds per rollout [default: 10 x median demonstration "
                   "duration].")
@click.option("--pos-tol", default=0.002, show_default=True, type=opt.positive(10.0, "m"),
              help="Position tolerance of a successful rollout (m).")
@click.option("--ori-tol", default=1.0, show_default=True, type=opt.positive(180.0, "deg"),
              help="Orientation tolerance of a successful rollout (degrees).")
@click.option("--format", "fmt", default="table", show_default=True,
              type=click.Choice(["table", "json", "csv"]), help="What to print.")
@click.option("-o", "--output", default=None, type=opt.Output(stream=True),
              help="Write the JSON report here (the table is still printed with "
                   "--format table); '-' prints the JSON on stdout instead.")
@click.option("--require-success", is_flag=True,
              help="Exit non-zero when a rollout misses the tolerances (or, with --model, "
                   "when a region start does not reach the attractor).")
@ROBOT_URDF_OPTION
@click.option("--jobs", "n_jobs", default=None, type=opt.count(1, opt.MAX_JOBS),
              help="Rollout files evaluated in parallel processes [default: all cores].")
@click.option("--dask", "dask_address", default=None, metavar="ADDRESS",
              callback=_dask_address,
              help="Evaluate on this Dask scheduler (the workers must see the files).")
@force_option
def evaluate(rollout_files: tuple[str, ...], dataset_file: str | None,
             held_out_file: str | None, model_file: str | None, factor: float, starts: int,
             seed: int, time_budget: float | None, pos_tol: float, ori_tol: float, fmt: str,
             output: str | None, require_success: bool, robot_urdf: str | None,
             n_jobs: int | None, dask_address: str | None, force: bool) -> None:
    """Metrics of rollouts, or the region of applicability of a model.

    \b
    Examples:
      dsmp evaluate out/katana_brick/rollout.h5 --dataset out/katana_brick/dataset.h5
      dsmp evaluate --model out/katana_brick/model.h5 --region 2.0
    """
    from dsmp.formats.files import atomic_output, check_output_path, regular_input, write_bytes

    if rollout_files and model_file:
        raise DsmpError("give rollout files or --model (its region of applicability), not "
                        "both; run dsmp evaluate once for each")
    if not rollout_files and not model_file:
        raise DsmpError("give rollout files (ROLLOUT.h5...) or --model MODEL.h5")
    inputs = [*rollout_files,
              *(f for f in (dataset_file, held_out_file, model_file, robot_urdf) if f)]
    to_stdout = output == "-"
    if to_stdout:
        output, fmt = None, "json"
    if output:
        check_output_path(output, inputs, force)
    if robot_urdf:
        regular_input(robot_urdf, "a URDF file")
    if rollout_files:
        from dsmp import evaluation
        from dsmp.sweep import default_jobs

        jobs = min(n_jobs or default_jobs(), len(rollout_files))
        report = evaluation.evaluate_rollouts(list(rollout_files), dataset_file, pos_tol,
                                              math.radians(ori_tol), jobs, dask_address,
                                              robot_urdf, held_out_file)
        text = evaluation.format_json(report)
        printed = {"json": text.rstrip("\n"), "csv": evaluation.format_csv(report).rstrip("\n"),
                   "table": evaluation.format_table(printable_strings(report)).rstrip("\n")}[fmt]
        failed = report["aggregate"]["count"] - report["aggregate"]["successes"]
        failure = (f"{failed} of {report['aggregate']['count']} rollouts missed "
                   f"{pos_tol * 1000:g} mm / {ori_tol:g} deg")
    else:
        from dsmp.formats.model import read_model
        from dsmp.region import region_of_applicability

        assert model_file is not None
        policy = read_model(model_file)
        note_first_compile()
        with progress.activity("region of applicability", unit=" steps"):
            results = [region_of_applicability(ds, factor, starts, seed,
                                               time_budget=time_budget)
                       for ds in policy.systems]
        report = {"format": "dsmp-region", "format_version": 1,
                  "model": Path(model_file).name, "region": results}
        text = dumps(report) + "\n"
        printed = {"json": text.rstrip("\n"), "csv": _region_csv(results),
                   "table": _region_table(results)}[fmt]
        missed = [r["system"] for r in results if r["reached_fraction"] < 1.0]
        failed = len(missed)
        failure = f"not every start reaches the attractor ({', '.join(missed)})"
    if output:
        with atomic_output(output, replace=force) as tmp:
            write_bytes(tmp, text.encode("utf-8"))
    if fmt == "table" or not output:
        click.echo(printed)
    else:  # the JSON went to the file: say so (and what it holds) in one line
        count = report["aggregate"]["count"] if rollout_files else len(report["region"])
        what = ("rollout", "rollouts") if rollout_files else ("region study", "region studies")
        click.echo(f"wrote {output}: {count} {what[count != 1]}", err=True)
    if require_success and failed:
        raise DsmpError(failure)


def _region_unit(representation: str) -> tuple[str, float]:
    """The unit the region table shows a DS's state distances in, and its scale from SI."""
    if representation.startswith("cartesian"):
        return "mm", 1e3
    if representation == "rotvec":
        return "deg", 180.0 / math.pi
    return "state", 1.0  # axis-angle [s; phi]: a unit axis and an angle, no one unit


def _region_table(results: list[dict[str, Any]]) -> str:
    """The region study, each distance in its DS's unit (mm or deg)."""
    lines = [f"{'system':<12} {'state':<10} {'stability':<9} {'region':>6} {'starts':>6} "
             f"{'reached':>8} {'median final':>14} {'max final':>14} {'tolerance':>14}"]
    for r in results:
        fd = r["final_distance"]
        unit, scale = _region_unit(str(r["representation"]))

        def cell(value: float, unit: str = unit, scale: float = scale) -> str:
            return f"{value * scale:.3g} {unit}"

        lines.append(f"{r['system']:<12} {r['representation']:<10} {r['stability']:<9} "
                     f"{r['factor']:>5.1f}x {r['starts']:>6} {r['reached_fraction']:>8.1%} "
                     f"{cell(fd['median']):>14} {cell(fd['max']):>14} "
                     f"{cell(r['tolerance']):>14}")
    return "\n".join(lines)


def _region_csv(results: list[dict[str, Any]]) -> str:
    lines = ["system,representation,stability,factor,starts,reached_fraction,"
             "final_distance_median,final_distance_max,tolerance"]
    for r in results:
        fd = r["final_distance"]
        lines.append(",".join(str(v) for v in (
            r["system"], r["representation"], r["stability"], r["factor"], r["starts"],
            r["reached_fraction"], fd["median"], fd["max"], r["tolerance"])))
    return "\n".join(lines)


MIN_DT = 1e-5  # s: reproduce's shortest control period
MAX_STEPS = 1_000_000  # control steps one rollout records (about 0.3 GB of arrays)


@cli.command()
@click.argument("model_file", metavar="MODEL.h5")
@click.option("--robot", required=True, type=opt.Given(),
              help="Robot name (see dsmp robots), 'none', or a URDF.")
@click.option("--ee-frame", default=None, type=opt.Given(),
              help="End-effector frame (required with a URDF).")
@click.option("-o", "--output", required=True, type=opt.Output(dir_okay=True),
              help="Rollout file to write (HDF5); with --starts, a folder.")
@click.option("--target-pose", default=None, type=opt.Given(),
              help="Target pose x,y,z,qw,qx,qy,qz in the world frame, or 'auto': placed in "
                   "the robot's workspace so the --region box is within reach (for a robot "
                   "the task was not recorded on) [default: the demonstrations' mean target].")
@click.option("--start-q", default=None, type=opt.Given(),
              help="Start configuration q1,q2,... (rad).")
@click.option("--start-pose", default=None, type=opt.Given(),
              help="Start pose x,y,z,qw,qx,qy,qz in the world frame, solved by IK [default: "
                   "the demonstrations' mean start relative to the target].")
@click.option("--dt", default=0.002, show_default=True, type=opt.Number(1e-5, 1.0, unit="s"),
              help="Control period (s).")
@click.option("--duration", "duration_text", default="auto", show_default=True, type=opt.Given(),
              help="Longest rollout (s), or auto: the largest of 10 s, 10 x the "
                   "demonstrations' duration and 1.5 x the model's certified arrival bound; a "
                   "rollout stops earlier once converged (see --settle).")
@click.option("--pos-tol", default=0.002, show_default=True, type=opt.positive(10.0, "m"),
              help="Position tolerance of convergence (m), as evaluate's.")
@click.option("--ori-tol", default=1.0, show_default=True, type=opt.positive(180.0, "deg"),
              help="Orientation tolerance of convergence (degrees), as evaluate's.")
@click.option("--settle", default=0.0, show_default=True, type=opt.non_negative(1e5, "s"),
              help="Seconds to run on after the first reach (to record the steady state).")
@click.option("--require-success", is_flag=True,
              help="Exit non-zero (the files still written) when a rollout did not converge.")
@click.option("--format", "fmt", default="table", show_default=True,
              type=click.Choice(["table", "json"]),
              help="json: also print the rollout's summary (a sweep: its summary.json) on "
                   "stdout.")
@click.option("--scenario", default=None, type=opt.Given(),
              help="Perturbation scenario (TOML, schemas/scenario.schema.json).")
@click.option("--perturb", default=None, type=click.Choice(["random"]),
              help="Draw a random perturbation scenario (with --seed).")
@click.option("--seed", default=0, show_default=True, type=opt.SEED,
              help="Seed of --perturb random and of sensor noise.")
@click.option("--ik", default="qp", show_default=True, type=click.Choice(["qp", "clip", "pinv"]),
              help="qp: Eq. 9-10 with hard limits; clip, pinv: baselines.")
@click.option("--coupling", default="coupled", show_default=True,
              type=click.Choice(["coupled", "sequential"]),
              help="coupled (the paper) or sequential (position first, then orientation).")
@click.option("--qp-solver", default="active-set", show_default=True, type=opt.Given(),
              help="active-set (exact, compiled with the whole loop), osqp (persistent, "
                   "warm-started) or any solver qpsolvers offers.")
@click.option("--motor-lag", default=0.0, show_default=True, type=opt.non_negative(10.0, "s"),
              help="First-order lag (s) of the joints behind the command.")
@click.option("--recovery", default="home", show_default=True,
              type=click.Choice(["home", "none"]),
              help="At a stall (a joint on its stop, a singularity): home: move in joint space "
                   "towards an IK solution of the target, then the DS again; none: the plain "
                   "Eq. 9-10 step throughout (the paper's comparisons).")
@click.option("--position-only", is_flag=True, help="Control the position only.")
@click.option("--starts", "n_starts", default=None, type=opt.count(1, opt.MAX_STARTS),
              help="Reproduce from N seeded starts in the --region box; -o is then a directory.")
@click.option("--starts-from", "starts_from", default=None, type=opt.Given(),
              metavar="DATASET.h5",
              help="Reproduce from the first pose of each demonstration in this dataset (e.g. "
                   "ones held out of the fit, for evaluate --held-out); -o is then a directory.")
@click.option("--region", "factor", default=2.0, show_default=True, type=opt.positive(1000.0),
              help="With --starts: scale of the demonstrations' bounding box.")
@click.option("--jobs", "n_jobs", default=None, type=opt.count(1, opt.MAX_JOBS),
              help="With --starts: parallel processes [default: all cores].")
@click.option("--dask", "dask_address", default=None, metavar="ADDRESS",
              callback=_dask_address,
              help="With --starts: run the rollouts on this Dask scheduler "
                   "(e.g. tcp://10.0.0.5:8786).")
@force_option
def reproduce(model_file: str, robot: str, ee_frame: str | None, output: str,
              target_pose: str | None, start_q: str | None, start_pose: str | None, dt: float,
              duration_text: str, pos_tol: float, ori_tol: float, settle: float,
              require_success: bool, fmt: str, scenario: str | None, perturb: str | None,
              seed: int, ik: str,
              coupling: str, qp_solver: str, motor_lag: float, recovery: str,
              position_only: bool, n_starts: int | None, starts_from: str | None,
              factor: float, n_jobs: int | None, dask_address: str | None,
              force: bool) -> None:
    """Closed-loop reproduction on a robot arm (Table I) with optional perturbations.

    Example: dsmp reproduce out/katana_brick/model.h5 --robot katana -o out/katana_brick/rollout.h5
    """
    import numpy as np

    from dsmp.evaluation import describe_outcome, outcome_counts
    from dsmp.formats.files import REPLACE_HINT, check_output_dir, check_output_path
    from dsmp.formats.model import read_model
    from dsmp.formats.rollout import write_rollout
    from dsmp.sim import reproduce as rp
    from dsmp.sim.loop import LoopOptions, run, summary

    sweep = n_starts is not None or starts_from is not None
    inputs = [model_file, *(f for f in (scenario, robot, starts_from) if f)]
    if not sweep:
        check_output_path(output, inputs, force)
        if n_jobs is not None or dask_address:
            raise DsmpError("--jobs and --dask parallelise a sweep; give --starts N")
    else:
        out_dir = Path(output)
        if n_starts is not None and starts_from is not None:
            raise DsmpError("give --starts N (region starts) or --starts-from DATASET.h5 "
                            "(the demonstrations' starts), not both")
        if start_q or start_pose:
            raise DsmpError("give --starts or a single start (--start-q/--start-pose), not both")
        if not out_dir.parent.exists():
            raise DsmpError(f"output directory '{out_dir.parent}' does not exist; create it "
                            f"first (mkdir -p {out_dir.parent})", out_dir)
        if out_dir.exists() and not out_dir.is_dir():
            raise DsmpError("exists and is not a directory; --starts writes a directory", out_dir)
        check_output_dir(out_dir, inputs)
        if out_dir.is_dir() and any(out_dir.iterdir()) and not force:
            raise DsmpError(f"exists; {REPLACE_HINT}", out_dir)
    auto_duration = duration_text.strip().lower() == "auto"
    duration = 1.0 if auto_duration else rp.parse_duration(duration_text, None)
    if not (math.isfinite(duration) and duration > 0):
        raise DsmpError(f"--duration must be a positive, finite number of seconds or 'auto', "
                        f"got '{duration_text}'")
    if dt < MIN_DT:
        raise DsmpError(f"--dt {dt:g} s is shorter than dsmp's shortest control period "
                        f"({MIN_DT:g} s); raise --dt")
    policy = read_model(model_file)
    if auto_duration:
        duration = rp.parse_duration(duration_text, policy)
    if duration / dt > MAX_STEPS:
        raise DsmpError(f"--dt {dt:g} s over --duration {duration:g} s is {duration / dt:.3g} "
                        f"steps; dsmp records at most {MAX_STEPS:,} (--dt at least "
                        f"{MIN_DT:g} s): raise --dt or lower --duration")
    if scenario and perturb:
        raise DsmpError("give --scenario or --perturb random, not both")
    if qp_solver not in ("active-set", "osqp"):
        import qpsolvers

        if qp_solver.removeprefix("qpsolvers:") not in qpsolvers.available_solvers:
            raise DsmpError(f"unknown --qp-solver '{qp_solver}'; give active-set, osqp or one "
                            f"of qpsolvers': {', '.join(qpsolvers.available_solvers)}")
    rp.check_control_period(policy, dt, model_file)
    if policy.position is None or policy.position.dim not in (2, 3):
        raise DsmpError("has no position DS; reproduce needs one (fit a dataset with "
                        "positions, x,y,z or planar x,y)", model_file)
    planar = policy.position.dim == 2
    if planar and policy.orientation is None:
        position_only = True  # the plane's task has no orientation to control
    if policy.orientation is None and not position_only:
        raise DsmpError("has no orientation DS; to control the position only, pass "
                        "--position-only (or fit a dataset with orientation)", model_file)
    kin, frame = rp.load_kinematics(robot, ee_frame)
    rng = np.random.default_rng(seed)
    use_orientation = not position_only
    # every pose and configuration given is checked before the searches (IK, auto target)
    if target_pose != "auto":
        tp, tq = (rp.parse_pose(target_pose, "--target-pose") if target_pose
                  else rp.default_target(policy, model_file))
    q_given = rp.parse_start_q(start_q, kin) if start_q else None
    pose_given = rp.parse_pose(start_pose, "--start-pose") if start_pose else None
    auto_note = None  # printed once every input is checked: an error stays one line
    if target_pose == "auto":
        tp, tq, q_target = rp.place_target(kin, policy, seed, factor,
                                           use_orientation=use_orientation)
        auto_note = "target pose (auto): " + ",".join(f"{v:.6g}" for v in (*tp, *tq))
    else:
        q_target = rp.check_reachable(kin, tp, tq if use_orientation else None,
                                      "the target pose", rng,
                                      source=None if target_pose else model_file,
                                      full_pose=True)
    start_demos: list[str] = []
    if starts_from is not None:
        from dsmp.formats.dataset import read_dataset

        shown = read_dataset(starts_from)
        starts = rp.demonstration_start_configurations(kin, shown, tp, tq, seed,
                                                       use_orientation, q_seed=q_target)
        start_demos = [d.name for d in shown.demos]
        n_starts = len(starts)
        q0 = starts[0]
    elif n_starts is not None:
        starts = rp.region_start_configurations(kin, policy, tp, tq, n_starts, factor, seed,
                                                use_orientation, q_seed=q_target)
        q0 = starts[0]
    elif q_given is not None:
        q0 = q_given
    else:
        if pose_given is not None:
            sp, sq = pose_given
        else:
            sp, sq = rp.to_world(tp, tq, *rp.relative_start(policy))
        fix = ("give another --start-pose or --start-q, or use another robot"
               if target_pose == "auto" else None)
        q0 = rp.check_reachable(kin, sp, sq if use_orientation else None, "the start pose",
                                rp.search_rng(seed, rp.POSE_SEARCH),
                                q_target, source=None if start_pose else model_file,
                                **({"fix": fix} if fix else {}))
    loaded = None
    if scenario:
        from dsmp.samples import resolve_scenario
        from dsmp.sim.scenario import load_scenario

        loaded = load_scenario(resolve_scenario(scenario))
    elif perturb == "random":
        from dsmp.sim.scenario import random_scenario

        # events while the motion is under way: with --duration auto, within 2 x the
        # demonstrations' duration (random_scenario puts them in the first 60 %)
        loaded = random_scenario(seed, rp.event_window(policy) if auto_duration else duration)
    if loaded is not None:  # (the ideal end effector's joints are its 6 motion coordinates)
        loaded.check_joints(len(kin.joint_names), list(kin.joint_names))
    if auto_note is not None:
        click.echo(auto_note, err=True)
    options = LoopOptions(dt=dt, duration=duration, ik=ik, coupling=coupling,
                          qp_solver=qp_solver, motor_lag=motor_lag, seed=seed,
                          use_orientation=use_orientation, recovery=recovery,
                          position_tolerance=pos_tol,
                          orientation_tolerance=math.radians(ori_tol), settle=settle)
    model_ref = {"file": Path(model_file).name, "sha256": _sha256(model_file),
                 "provenance": policy.provenance}

    def save(q_start: np.ndarray, path: str | Path, arrays: dict[str, Any],
             events: list[dict[str, Any]], result: dict[str, Any]) -> dict[str, Any]:
        attrs = {
            "robot": robot, "ee_frame": frame, "dt": dt, "ik": ik, "coupling": coupling,
            "qp_solver": qp_solver, "motor_lag": motor_lag, "position_only": position_only,
            "planar": planar,
            "recovery": recovery,
            "position_tolerance": options.position_tolerance,
            "orientation_tolerance": options.orientation_tolerance,
            "scenario": loaded.to_dict() if loaded is not None else None,
            "events": events, "summary": result,
        }
        provenance = {
            "command": "reproduce", "model": model_ref,
            "options": {"duration": duration, "duration_option": duration_text, "seed": seed,
                        "settle": settle, "target_pose": [*tp, *tq],
                        "start_q": [float(v) for v in q_start]},
        }
        # a sweep writes fresh names in its own new folder; a single rollout replaces only
        # with --force
        write_rollout(path, arrays, attrs, provenance, replace=force or sweep)
        return result

    if n_starts is not None:  # a sweep (region starts or the demonstrations')
        from dsmp.formats.files import atomic_directory
        from dsmp.sweep import run_jobs

        jobs = [rp.RolloutJob(policy, robot, ee_frame, q_start, (tp, tq), options, loaded)
                for q_start in starts]
        note_first_compile()
        outcomes = run_jobs(rp.run_rollout_job, jobs, n_jobs, dask_address, label="rollouts")
        # all rollouts and the summary, or nothing
        with atomic_directory(out_dir, replace=force) as folder:
            results = []
            for i, (q_start, outcome) in enumerate(zip(starts, outcomes, strict=True)):
                name = f"rollout_{i:03d}.h5"
                results.append({"file": name, **save(q_start, folder / name, *outcome)})
                if start_demos:
                    results[-1]["start_demo"] = start_demos[i]
            converged = sum(r["converged"] for r in results)
            outcomes = outcome_counts(results)
            report = {"format": "dsmp-sweep", "format_version": 1,
                      "model": Path(model_file).name, "robot": robot, "starts": n_starts,
                      "region": factor, "seed": seed, "converged": converged,
                      "outcomes": outcomes,
                      "reachable": n_starts - outcomes.get("unreachable", 0),
                      "joint_limit_violations": sum(r["joint_limit_violations"]
                                                    for r in results),
                      "qp_failures": sum(r["qp_failures"] for r in results),
                      "homed": sum(1 for r in results
                                   if any(st.get("homing") for st in r.get("stalls") or [])),
                      "rollouts": results}
            if starts_from is not None:
                report["starts_from"] = Path(starts_from).name
            (folder / "summary.json").write_text(dumps(report) + "\n", encoding="utf-8")
        if fmt == "json":
            click.echo(dumps(report))
        click.echo(f"wrote {printable(output)}/: {converged} of {n_starts} rollouts converged, "
                   f"{report['joint_limit_violations']} limit violations, "
                   f"{report['qp_failures']} QP fallbacks, {report['homed']} needed a homing",
                   err=True)
        if converged < n_starts:
            click.echo("outcomes: " + ", ".join(f"{k} {v}" for k, v in outcomes.items()),
                       err=True)
            for r in results:
                if not r["converged"]:
                    click.echo(printable(f"  {r['file']}: {describe_outcome(r)}"), err=True)
        if require_success and converged < n_starts:
            raise DsmpError(f"{n_starts - converged} of {n_starts} rollouts did not converge "
                            f"to {pos_tol * 1000:g} mm / {ori_tol:g} deg within {duration:g} s "
                            "(the files are written; the outcomes above say why)")
        return
    note_first_compile()
    rollout = run(policy, kin, q0, tp, tq, options, loaded)
    result = save(q0, output, rollout.arrays(), rollout.events, summary(rollout, options))
    if fmt == "json":
        click.echo(dumps({"file": str(output), **result}))
    state = (f"converged in {result['duration_s']:.2f} s" if result["converged"] else
             f"did not converge in {result['duration_s']:.2f} s ({describe_outcome(result)})")
    angle = ("(position only)" if position_only
             else f"/ {result['final_orientation_error_deg']:.2f} deg")
    click.echo(
        f"wrote {printable(output)}: {state}, final error "
        f"{result['final_position_error_m'] * 1000:.2f} mm {angle}, {result['qp_failures']} QP "
        f"fallbacks, {result['joint_limit_violations']} limit violations", err=True)
    if require_success and not result["converged"]:
        raise DsmpError(f"did not converge to {pos_tol * 1000:g} mm / {ori_tol:g} deg within "
                        f"{duration:g} s: {describe_outcome(result)} (the file is written)",
                        output)


@cli.command()
@click.argument("rollout_files", nargs=-1, metavar="[ROLLOUT.h5...]")
@click.option("--dataset", "dataset_file", default=None, type=opt.Given(), metavar="DATASET.h5",
              help="Demonstrations to draw (paths, phase plots).")
@click.option("--model", "model_file", default=None, type=opt.Given(), metavar="MODEL.h5",
              help="Model to draw (phase plots with the GMM, streamlines).")
@click.option("-o", "--output-dir", required=True, type=opt.Output(file_okay=False, dir_okay=True),
              help="Folder for the PNG files (created if its parent exists).")
@click.option("--region", "factor", default=2.0, show_default=True, type=opt.positive(1000.0),
              help="Region box drawn on the streamlines (x the demonstrations' extent).")
@ROBOT_URDF_OPTION
@force_option
def plot(rollout_files: tuple[str, ...], dataset_file: str | None, model_file: str | None,
         output_dir: str, factor: float, robot_urdf: str | None, force: bool) -> None:
    """Figures (PNG) of the paper: paths in 3-D, phase plots, streamlines, joints, timelines.

    \b
    Writes, as far as the inputs allow:
      paths.png            demonstrations and rollouts in 3-D, orientation triads (Fig. 3, 7)
      phase_position.png   each variable against its derivative, GMM and GMR (Fig. 4-6)
      phase_orientation.png
      streamlines.png      the position DS on planes through the attractor, with the region
      sweep_summary.png    two or more rollouts: final errors coloured by outcome, counts
      <rollout>_timeline.png  errors against time, perturbations marked
      <rollout>_joints.png    joint trajectories and their limits
    Example: dsmp plot out/katana_brick/rollout.h5 --dataset out/katana_brick/dataset.h5
             --model out/katana_brick/model.h5 -o out/katana_brick
    """
    import numpy as np

    from dsmp import plot as figures
    from dsmp.evaluation import rollout_kinematics
    from dsmp.formats.dataset import read_dataset
    from dsmp.formats.files import REPLACE_HINT, check_output_dir, regular_input, staged_files
    from dsmp.formats.model import read_model
    from dsmp.formats.rollout import read_rollout

    if not (rollout_files or dataset_file or model_file):
        raise DsmpError("nothing to plot: give rollout files, --dataset and/or --model")
    out = Path(output_dir)
    inputs = [*rollout_files, *(f for f in (dataset_file, model_file, robot_urdf) if f)]
    check_output_dir(out, inputs, [])
    if robot_urdf:
        regular_input(robot_urdf, "a URDF file")
    dataset = read_dataset(dataset_file) if dataset_file else None
    policy = read_model(model_file) if model_file else None
    rollouts = [(Path(f), read_rollout(f)) for f in rollout_files]
    # the figures the inputs allow, planned before any is drawn (to refuse replacing one)
    plan: list[tuple[str, Callable[[Path], Any]]] = []
    if dataset is not None and dataset.position_dim:
        plan.append(("paths.png", lambda p: figures.plot_paths_3d(
            dataset, [r for _, r in rollouts], p)))
    if policy is not None:
        for system in ("position", "orientation"):
            if dataset is not None and getattr(policy, system) is not None:
                plan.append((f"phase_{system}.png",
                             lambda p, s=system: figures.plot_phase(dataset, policy, p, s)))
        if policy.position is not None:
            plan.append(("streamlines.png",
                         lambda p: figures.plot_streamlines(policy, p, dataset, factor)))
    if len(rollouts) >= 2:
        plan.append(("sweep_summary.png", lambda p: figures.plot_sweep_summary(
            [(path.stem, attrs) for path, (_, attrs) in rollouts], p)))
    for path, (arrays, attrs) in rollouts:
        plan.append((f"{path.stem}_timeline.png",
                     lambda p, a=arrays, t=attrs: figures.plot_timeline(a, t, p).path))
        kin, _ = rollout_kinematics(str(attrs.get("robot", "")), attrs.get("ee_frame"),
                                    np.asarray(arrays["q"]).shape[1], {}, robot_urdf)
        if kin is not None:
            plan.append((f"{path.stem}_joints.png", lambda p, a=arrays, t=attrs, k=kin:
                         figures.plot_joints(a, t, k.joints, p, joint_names=list(k.joint_names),
                                             theta=k.theta, units=k.units)))
    check_output_dir(out, inputs, [name for name, _ in plan])
    existing = [name for name, _ in plan if (out / name).exists()]
    if existing and not force:
        raise DsmpError(f"exists; {REPLACE_HINT}", out / existing[0])
    with staged_files(out, replace=force) as stage:  # every figure, or none
        written: list[Path] = []
        with progress.activity("figures", total=len(plan), unit=" figures"):
            for name, draw in plan:
                written.append(out / draw(stage / name).name)
                progress.tick()
    click.echo(printable(f"wrote {len(written)} figures to {out}/: "
                         + ", ".join(p.name for p in written)), err=True)


@cli.command()
@click.argument("folders", nargs=-1, required=True, metavar="TASK_DIR...")
@click.option("-o", "--output", required=True, type=opt.Output(),
              help="HTML file to write (one self-contained page).")
@click.option("--title", default="dsmp report", show_default=True, type=opt.Text(),
              help="Page title.")
@force_option
def report(folders: tuple[str, ...], output: str, title: str, force: bool) -> None:
    """One static HTML page of each task folder's figures and metrics (no server, no network).

    Example: dsmp report out/katana_brick out/hoap3_grasp -o out/report.html
    """
    from dsmp.formats.files import atomic_output, check_output_path, write_bytes
    from dsmp.report import build_report, report_inputs

    if any(not f.strip() for f in folders):
        raise DsmpError("an empty name is not a task folder; give the path of one (e.g. "
                        "out/katana_brick)")
    check_output_path(output, report_inputs([Path(f) for f in folders]), force)
    page = build_report([Path(f) for f in folders], title)
    with atomic_output(output, replace=force) as tmp:
        write_bytes(tmp, page.encode("utf-8"))
    click.echo(f"wrote {printable(output)} ({len(page) // 1024} KiB)", err=True)


@cli.command()
@click.argument("robot", required=False, metavar="[NAME|FILE.urdf]")
@click.option("--format", "fmt", default="table", show_default=True,
              type=click.Choice(["table", "json", "csv"]), help="What to print.")
@click.option("--json", "as_json", is_flag=True, hidden=True, help="The same as --format json.")
def robots(robot: str | None, fmt: str, as_json: bool) -> None:
    """List the robot models (DOF, end-effector frame, joint ranges), or describe one robot
    or URDF: its joints with their limits, its links, the end-effector frame.

    \b
    Examples:
      dsmp robots
      dsmp robots path/to/arm.urdf
    """
    from dsmp.robots import describe_robot, list_robots, load_robot

    fmt = "json" if as_json else fmt
    if robot is not None:
        described = describe_robot(robot)
        if fmt == "json":
            click.echo(dumps(described))
        elif fmt == "csv":
            click.echo(_csv([{k: v for k, v in j.items() if not isinstance(v, (list, dict))}
                             for j in described["joints"]]), nl=False)
        else:
            click.echo(_robot_text(described))
        return

    entries = []
    for info in list_robots():
        entry: dict[str, Any] = {"name": info.name, "description": info.description,
                                 "nq": info.nq, "nv": info.nv,
                                 "ee_frame": info.default_ee_frame, "source": info.source}
        if info.has_model:
            robot = load_robot(info.name)
            entry["joint_ranges_deg"] = [
                [round(math.degrees(lo), 1) if math.isfinite(lo) else None,
                 round(math.degrees(hi), 1) if math.isfinite(hi) else None]
                for lo, hi in zip(robot.lower, robot.upper, strict=True)]
        entries.append(entry)
    if fmt == "json":
        click.echo(dumps(entries))
        return
    if fmt == "csv":
        click.echo(_csv([{k: v for k, v in e.items() if k != "joint_ranges_deg"}
                         for e in entries]), nl=False)
        return
    for e in entries:
        dof = f"{e['nv']} DOF" if e["nv"] is not None else "free end effector"
        if e["nq"] is not None and e["nq"] != e["nv"]:
            dof += f" (nq = {e['nq']})"
        click.echo(f"{printable(e['name']):<12} {dof:<18} ee {printable(e['ee_frame'] or '-'):<24} "
                   f"{printable(e['description'])}")
        if "joint_ranges_deg" in e:
            ranges = ", ".join("free" if lo is None else f"{lo:g}..{hi:g}"
                               for lo, hi in e["joint_ranges_deg"])
            click.echo(f"{'':<12} joint ranges (deg): {ranges}")


@cli.command()
@click.argument("name", required=False, metavar="[TASK|scenarios]")
def samples(name: str | None) -> None:
    """The sample data shipped with dsmp: with a task (or 'scenarios'), its files one per
    line, for the shell; without, everything.  A scenario is usable by name: --scenario push.

    \b
    Examples:
      dsmp samples
      dsmp ingest $(dsmp samples katana_brick) -o dataset.h5
    """
    from dsmp.samples import sample_dir, sample_files

    files = sample_files()
    if name is not None:
        if name not in files:
            raise DsmpError(f"no sample '{name}'; the samples: {', '.join(files)}")
        for path in files[name]:
            click.echo(str(path))
        return
    click.echo(f"sample data in {sample_dir()}")
    for key, paths in files.items():
        names = ", ".join(p.stem if key == "scenarios" else p.name for p in paths)
        click.echo(f"  {key:<13} {names}")


@cli.command(name="compile")
def compile_command() -> None:
    """Compile the control kernels now, once after installing (make setup does it), so that
    no later command waits for the compiler (1-2 minutes here; cached on disk).
    """
    from dsmp import numba_cache
    from dsmp.compile import compile_kernels

    cached = kernels_cached()
    seconds = compile_kernels()
    if not numba_cache.cached:
        click.echo(f"dsmp's kernels compiled ({seconds:.1f} s) but not cached: no writable "
                   "cache folder (see the warning above)", err=True)
        return
    state = "were already cached" if cached else "compiled and cached"
    click.echo(f"dsmp's kernels {state} ({seconds:.1f} s); later runs start without "
               "compiling", err=True)


def _csv(rows: list[dict[str, Any]]) -> str:
    """Rows as CSV text with a header (the keys of the first row, in order)."""
    import csv
    import io

    buffer = io.StringIO()
    if rows:
        writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    return buffer.getvalue()


def _robot_text(d: dict[str, Any]) -> str:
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
        lines.append(f"  end-effector frame: give --ee-frame; the last link is "
                     f"{printable(str(d['suggested_ee_frame']))}")
    return "\n".join(lines)


@cli.command()
@click.argument("files", nargs=-1, required=True, metavar="FILE...")
@click.option("--format", "fmt", default="table", show_default=True,
              type=click.Choice(["table", "json", "csv"]),
              help="What to print on stdout (the error lines go to stderr in every format).")
def validate(files: tuple[str, ...], fmt: str) -> None:
    """Check files against their schemas in schemas/ (HDF5 files and demonstration CSVs).

    Example: dsmp validate out/katana_brick/dataset.h5 out/katana_brick/model.h5
    """
    from dsmp.validate import validate_file

    rows: list[dict[str, Any]] = []
    for name in files:  # every file is checked; each bad one gets its own error line
        try:
            rows.append({"file": name, "valid": True, "kind": validate_file(name),
                         "error": None})
        except DsmpError as exc:
            click.echo(f"error: {printable(str(exc))}", err=True)
            rows.append({"file": name, "valid": False, "kind": None, "error": str(exc)})
            continue
        if fmt == "table":
            click.echo(f"{printable(name)}: valid {rows[-1]['kind']}")
    if fmt == "json":
        click.echo(dumps(rows))
    elif fmt == "csv":
        click.echo(_csv(rows), nl=False)
    if any(not r["valid"] for r in rows):
        sys.exit(1)


def main(argv: list[str] | None = None) -> None:
    """Entry point: user mistakes become one ``error:`` line (names in it escaped, so it stays
    one line) and a non-zero exit."""
    for stream in (sys.stdout, sys.stderr):  # a non-UTF-8 name is shown, never a crash
        with contextlib.suppress(AttributeError, ValueError):
            stream.reconfigure(errors="backslashreplace")  # type: ignore[union-attr]
    previous = signal.signal(signal.SIGINT, _interrupted)
    try:
        cli.main(args=argv, prog_name="dsmp", standalone_mode=False)
    except DsmpError as exc:
        click.echo(f"error: {printable(str(exc))}", err=True)
        sys.exit(1)
    except MemoryError:
        click.echo("error: out of memory: the inputs need more than this machine (or its "
                   "limits) allow; give smaller inputs", err=True)
        sys.exit(1)
    except click.exceptions.NoArgsIsHelpError as exc:
        click.echo(exc.ctx.get_help() if exc.ctx else str(exc))
        sys.exit(2)
    except click.UsageError as exc:
        command = exc.ctx.command_path if exc.ctx else "dsmp"
        args = sys.argv[1:] if argv is None else argv
        if command == "dsmp":  # an option error inside a subcommand is raised at group level
            named = [a for a in args if a in cli.commands]  # type: ignore[attr-defined]
            command = f"dsmp {named[0]}" if named else command
        message = printable(exc.format_message().replace("\n", " "))
        click.echo(f"error: {message} (see '{command} --help')", err=True)
        sys.exit(2)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except click.Abort:
        click.echo("error: aborted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        click.echo(f"error: {printable(exc.format_message())}", err=True)
        sys.exit(exc.exit_code)
    finally:
        signal.signal(signal.SIGINT, previous)


def _interrupted(_signum: int, _frame: Any) -> None:
    """Ctrl-C: stop a sweep's workers, remove the temporaries of the outputs being written,
    one line, exit 130 — at once and whatever runs (an exception raised here could land where
    Python ignores exceptions, such as a weakref callback, and be lost)."""
    sweep = sys.modules.get("dsmp.sweep")
    if sweep is not None:
        sweep.stop_workers()
    from dsmp.formats.files import remove_temporaries

    remove_temporaries()
    with contextlib.suppress(Exception):
        sys.stderr.write("error: interrupted; no output is left half-written (each is "
                         "written whole or not at all)\n")
        sys.stderr.flush()
    os._exit(130)


if __name__ == "__main__":
    main()
