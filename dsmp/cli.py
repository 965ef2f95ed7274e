"""The ``dsmp`` command line: a thin shell over :mod:`dsmp.pipeline`.  Each command parses its
options (declared once, in :mod:`dsmp.pipeline.parameters`), checks its output paths, calls
the library, writes, prints and sets the exit status; nothing else lives here."""

from __future__ import annotations

import contextlib
import signal
import sys
import warnings
from pathlib import Path
from typing import Any

import click

from dsmp import __version__, progress, terminal
from dsmp import options as opt
from dsmp.compile import kernels_cached as kernels_cached
from dsmp.errors import DsmpError, DsmpWarning
from dsmp.jsontext import dumps
from dsmp.pipeline import parameters as spec
from dsmp.validation import cli_words, counted, printable, printable_strings, shortened

FLAGS = {p.name: p.option for s in (spec.INGEST, spec.FIT, spec.REPRODUCE, spec.EVALUATE,
                                    spec.PLOT, spec.REPLAY) for p in s.params}
FORMATS = {"table": ["table", "json"], "csv": ["table", "json", "csv"]}


def fmt_option(kinds: str, text: str = "What to print.") -> Any:
    return click.option("--format", "fmt", default="table", show_default=True,
                        type=click.Choice(FORMATS[kinds]), help=text)


force_option = click.option(
    "--force", is_flag=True,
    help="Replace existing output files (each only once its replacement is complete); "
         "without it an existing output is an error.")
json_flag = click.option("--json", "as_json", is_flag=True, hidden=True,
                         help="The same as --format json.")


def note_first_compile() -> None:
    """On a terminal, say so when the kernels are not cached yet: the first run after an
    install compiles them, once, for 1-2 minutes (quiet in pipes and logs, like the progress
    bars)."""
    if sys.stderr.isatty() and not kernels_cached():
        click.echo("first run: compiling dsmp's control kernels (1-2 minutes, once; the result "
                   "is cached for the next runs; 'dsmp compile' does it ahead)", err=True)


def typed(options: dict[str, Any]) -> set[str]:
    """The names of the options the user gave (on the command line or in the environment),
    not those left at their defaults."""
    ctx = click.get_current_context()
    unset = (click.core.ParameterSource.DEFAULT, click.core.ParameterSource.DEFAULT_MAP, None)
    return {k for k in options if ctx.get_parameter_source(k) not in unset}


def say(*lines: str) -> None:
    """Lines for the user on stderr, each kept one line (names in them escaped)."""
    for line in lines:
        click.echo(printable(line), err=True)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="dsmp")
def cli() -> None:
    """Learn robot motions from demonstrations as dynamical systems (GMM/GMR).

    Pipeline: ingest (CSV -> dataset.h5), fit (-> model.h5), reproduce (-> rollout.h5),
    evaluate (-> metrics.json), plot (-> PNG), replay (-> 3-D HTML), report (-> HTML);
    inspect, validate.
    """


@cli.command()
@click.argument("csv_files", nargs=-1, required=True, metavar="DEMO.csv...")
@click.option("-o", "--output", required=True, type=opt.Output(),
              help="Dataset file to write (HDF5).")
@opt.declared(spec.INGEST)
@force_option
def ingest(csv_files: tuple[str, ...], output: str, force: bool, **options: Any) -> None:
    """Read demonstration CSVs into one dataset (poses in the target's frame).

    Data an arm's end effector cannot have produced (a unit mistake, as a rule) are refused
    unless --allow-implausible.

    Example: dsmp ingest sample_data/katana_brick/*.csv -o out/katana_brick/dataset.h5
    """
    from dsmp.formats.files import check_output_path
    from dsmp.pipeline.learning import ingest as ingest_csv

    check_output_path(output, [f for f in csv_files if f != "-"], force)
    source = click.get_current_context().get_parameter_source("window")
    if source is click.core.ParameterSource.DEFAULT:  # the default window is clipped
        options["window"] = None
    dataset = ingest_csv(list(csv_files), **options)
    dataset.save(output, force)
    say(f"wrote {output}: {counted(len(dataset.demos), 'demonstration')}, "
        f"{counted(dataset.n_samples, 'sample')}")


@cli.command()
@click.argument("dataset_file", metavar="DATASET.h5")
@click.option("-o", "--output", required=True, type=opt.Output(),
              help="Model file to write (HDF5).")
@opt.declared(spec.FIT)
@force_option
def fit(dataset_file: str, output: str, force: bool, **options: Any) -> None:
    """Learn the position and orientation DS (GMM + GMR) of a dataset.

    Example: dsmp fit out/katana_brick/dataset.h5 -o out/katana_brick/model.h5 --seed 1
    """
    from dsmp.formats.files import check_output_path
    from dsmp.pipeline.learning import fit as fit_dataset

    spec.FIT.check_needs(options, typed(options))
    check_output_path(output, [dataset_file], force)
    if options["selection"] == "rollout":
        note_first_compile()
    with progress.activity("fitting", unit=" EM fits"):
        model = fit_dataset(dataset_file, **options)
    model.save(output, force)
    say(f"wrote {output}: {model.describe()}")


@cli.command()
@click.argument("files", nargs=-1, required=True, metavar="FILE.h5...")
@fmt_option("table")
@json_flag
def inspect(files: tuple[str, ...], fmt: str, as_json: bool) -> None:
    """Summarise dataset, model or rollout files (JSON: one object, or a list for several).

    Example: dsmp inspect out/katana_brick/dataset.h5 out/katana_brick/model.h5
    """
    from dsmp.summary import render_text, summarise

    summaries = [summarise(f) for f in files]  # every file read before anything is printed
    if as_json or fmt == "json":
        click.echo(dumps(summaries[0] if len(summaries) == 1 else summaries))
    else:
        click.echo("\n\n".join(render_text(printable_strings(s)) for s in summaries))


@cli.command()
@click.argument("rollout_files", nargs=-1, metavar="[ROLLOUT.h5...]")
@opt.declared(spec.EVALUATE)
@fmt_option("csv")
@click.option("-o", "--output", default=None, type=opt.Output(stream=True),
              help="Write the JSON report here (the table is still printed with --format "
                   "table); '-' prints the JSON on stdout instead.")
@click.option("--require-success", is_flag=True,
              help="Exit non-zero when a rollout misses the tolerances (or, with --model, "
                   "when a region start does not reach the attractor).")
@force_option
def evaluate(rollout_files: tuple[str, ...], fmt: str, output: str | None,
             require_success: bool, force: bool, **options: Any) -> None:
    """Metrics of rollouts, or the region of applicability of a model.

    \b
    Examples:
      dsmp evaluate out/katana_brick/rollout.h5 --dataset out/katana_brick/dataset.h5
      dsmp evaluate --model out/katana_brick/model.h5 --region 2.0
    """
    from dsmp.formats.files import check_output_path, regular_input
    from dsmp.pipeline.assessment import evaluate as measure

    if rollout_files and options["model"]:
        raise DsmpError("give rollout files or --model (its region of applicability), not "
                        "both; run dsmp evaluate once for each")
    if not rollout_files and not options["model"]:
        raise DsmpError("give rollout files (ROLLOUT.h5...) or --model MODEL.h5")
    rollouts_only = [f"--{k.replace('_', '-')}" for k in ("dataset", "held_out", "robot_urdf",
                                                          "dask") if options[k]]
    if options["model"] and rollouts_only:  # the region study would ignore them
        verb = "measures" if len(rollouts_only) == 1 else "measure"
        raise DsmpError(f"{', '.join(rollouts_only)} {verb} rollouts; the region study of "
                        "--model takes --region, --starts, --seed, --time-budget and --jobs")
    spec.EVALUATE.check_needs(options, typed(options))
    given = [options[k] for k in ("dataset", "held_out", "robot_urdf", "model") if options[k]]
    if output == "-":
        output, fmt = None, "json"
    if output:
        check_output_path(output, [*rollout_files, *given], force)
    if options["robot_urdf"]:
        regular_input(options["robot_urdf"], "a URDF file")
    if rollout_files:
        report = measure(list(rollout_files), **options)
    else:
        note_first_compile()
        report = measure(model=options["model"], **{k: options[k] for k in (
            "region", "starts", "seed", "time_budget", "jobs")})
    if output:
        report.save(output, force)
    if fmt == "table" or not output:
        click.echo({"json": report.json().rstrip("\n"), "csv": report.csv(),
                    "table": report.table()}[fmt])
    else:  # the JSON went to the file: say so (and what it holds) in one line
        click.echo(f"wrote {output}: {report.count()}", err=True)
    if require_success and report.failure():
        raise DsmpError(str(report.failure()))


@cli.command()
@click.argument("model_file", metavar="MODEL.h5")
@click.option("-o", "--output", required=True, type=opt.Output(dir_okay=True),
              help="Rollout file to write (HDF5); with --starts, a folder.")
@opt.declared(spec.REPRODUCE)
@click.option("--require-success", is_flag=True,
              help="Exit non-zero (the files still written) when a rollout did not converge.")
@fmt_option("table", "json: also print the rollout's summary (a sweep: its summary.json) "
            "on stdout.")
@force_option
def reproduce(model_file: str, output: str, require_success: bool, fmt: str, force: bool,
              **options: Any) -> None:
    """Closed-loop reproduction on a robot arm (Table I) with optional perturbations.

    Example: dsmp reproduce out/katana_brick/model.h5 --robot katana -o out/katana_brick/rollout.h5
    """
    from dsmp.formats.files import check_output_path, check_sweep_dir
    from dsmp.pipeline.learning import as_model
    from dsmp.pipeline.reproduction import Sweep
    from dsmp.pipeline.reproduction import reproduce as run

    spec.REPRODUCE.check_needs(options, typed(options))
    sweep = options["starts"] is not None or options["starts_from"] is not None
    inputs = [model_file, *(options[k] for k in ("scenario", "robot", "starts_from")
                            if options[k])]
    if sweep:
        check_sweep_dir(output, inputs, force)
    else:
        check_output_path(output, inputs, force)
    model = as_model(model_file)
    note_first_compile()
    result = run(model, options.pop("robot"), **options)
    for note in result.notes:
        say(note)
    result.save(output, force)
    if fmt == "json":
        click.echo(dumps(result.report if isinstance(result, Sweep)
                         else {"file": str(output), **result.summary}))
    first, *more = result.describe().split("\n")
    say(f"wrote {output}{'/' if sweep else ''}: {first}", *more)
    if require_success and result.failure():
        raise DsmpError(str(result.failure()), None if sweep else output)


@cli.command()
@click.argument("rollout_files", nargs=-1, metavar="[ROLLOUT.h5...]")
@click.option("-o", "--output-dir", required=True, type=opt.Output(file_okay=False, dir_okay=True),
              help="Folder for the PNG files (created if its parent exists).")
@opt.declared(spec.PLOT)
@force_option
def plot(rollout_files: tuple[str, ...], output_dir: str, force: bool, **options: Any) -> None:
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
    from dsmp.formats.files import check_output_dir
    from dsmp.pipeline.assessment import draw_figures

    if not (rollout_files or options["dataset"] or options["model"]):
        raise DsmpError("nothing to plot: give rollout files, --dataset and/or --model")
    spec.PLOT.check_needs({**options, "rollouts": rollout_files}, typed(options))
    inputs = [*rollout_files, *(options[k] for k in ("dataset", "model", "robot_urdf")
                                if options[k])]
    check_output_dir(Path(output_dir), inputs, [])
    written = draw_figures(output_dir, list(rollout_files), force=force, **options)
    say(f"wrote {counted(len(written), 'figure')} to {Path(output_dir)}/: "
        + ", ".join(p.name for p in written))


@cli.command()
@click.argument("folders", nargs=-1, required=True, metavar="TASK_DIR...")
@click.option("-o", "--output", required=True, type=opt.Output(),
              help="HTML file to write (one self-contained page).")
@click.option("--title", default="dsmp report", show_default=True, type=opt.Text(),
              help="Page title.")
@force_option
def report(folders: tuple[str, ...], output: str, title: str, force: bool) -> None:
    """One static HTML page of each task folder's figures and metrics (no server, no network);
    a folder's replay.html (dsmp replay) is linked.

    Example: dsmp report out/katana_brick out/hoap3_grasp -o out/report.html
    """
    from dsmp.formats.files import atomic_output, check_output_path, write_bytes
    from dsmp.pipeline.assessment import report_page
    from dsmp.report import report_inputs

    if any(not f.strip() for f in folders):
        raise DsmpError("an empty name is not a task folder; give the path of one (e.g. "
                        "out/katana_brick)")
    check_output_path(output, report_inputs([Path(f) for f in folders]), force)
    page = report_page(list(folders), title, output)
    with atomic_output(output, replace=force) as tmp:
        write_bytes(tmp, page.encode("utf-8"))
    say(f"wrote {output} ({len(page) // 1024} KiB)")


@cli.command()
@click.argument("rollouts", nargs=-1, required=True, metavar="ROLLOUT.h5|SWEEP_DIR...")
@click.option("-o", "--output", required=True, type=opt.Output(),
              help="HTML file to write (one self-contained page; it opens offline).")
@opt.declared(spec.REPLAY)
@click.option("--title", default="dsmp replay", show_default=True, type=opt.Text(),
              help="Page title.")
@force_option
def replay(rollouts: tuple[str, ...], output: str, title: str, force: bool,
           **options: Any) -> None:
    """An animated 3-D page of rollouts: the arm, target, paths and perturbations.

    Needs the sim extra (pip install 'dsmp[sim]').  A folder is a sweep (its *.h5 files).

    Example: dsmp replay out/katana_brick/rollout.h5 --dataset out/katana_brick/dataset.h5
    -o out/katana_brick/replay.html
    """
    from dsmp import replay as scene
    from dsmp.formats.files import atomic_output, check_output_path, write_bytes
    from dsmp.pipeline.assessment import replay_page

    scene.meshcat_modules()  # the extra, before any work
    files = scene.rollout_files(rollouts)
    check_output_path(output, [*files, *(options[k] for k in ("dataset", "robot_urdf")
                                         if options[k])], force)
    page = replay_page(list(rollouts), title=title, **options)
    with atomic_output(output, replace=force) as tmp:
        write_bytes(tmp, page.encode("utf-8"))
    say(f"wrote {output} ({len(page.encode('utf-8')) // 1024} KiB, {len(files)} "
        f"rollout{'s' * (len(files) != 1)})")


@cli.command()
@click.argument("robot", required=False, metavar="[NAME|FILE.urdf]")
@fmt_option("csv")
@json_flag
def robots(robot: str | None, fmt: str, as_json: bool) -> None:
    """List the robot models (DOF, end-effector frame, joint ranges), or describe one robot
    or URDF: its joints with their limits, its links, the end-effector frame.

    \b
    Examples:
      dsmp robots
      dsmp robots path/to/arm.urdf
    """
    from dsmp.robots import describe_robot
    from dsmp.robots.listing import csv_text, robot_entries, robot_text, robots_text

    fmt = "json" if as_json else fmt
    if robot is not None:
        d = describe_robot(robot)
        rows = [{k: v for k, v in j.items() if not isinstance(v, list | dict)}
                for j in d["joints"]]
        text = {"json": dumps(d), "csv": csv_text(rows), "table": robot_text(d)}[fmt]
    else:
        entries = robot_entries()
        rows = [{k: v for k, v in e.items() if k != "joint_ranges_deg"} for e in entries]
        text = {"json": dumps(entries), "csv": csv_text(rows), "table": robots_text(entries)}[fmt]
    click.echo(text, nl=fmt != "csv")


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
        say(f"dsmp's kernels compiled ({seconds:.1f} s) but not cached: no writable cache "
            "folder (see the warning above)")
        return
    state = "were already cached" if cached else "compiled and cached"
    say(f"dsmp's kernels {state} ({seconds:.1f} s); later runs start without compiling")


@cli.command()
@click.argument("files", nargs=-1, required=True, metavar="FILE...")
@fmt_option("csv", "What to print on stdout (the error lines go to stderr in every format).")
def validate(files: tuple[str, ...], fmt: str) -> None:
    """Check files against their schemas in schemas/ (HDF5 files and demonstration CSVs).

    Example: dsmp validate out/katana_brick/dataset.h5 out/katana_brick/model.h5
    """
    from dsmp.robots.listing import csv_text
    from dsmp.validate import validate_file

    rows: list[dict[str, Any]] = []
    for name in files:  # every file is checked; each bad one gets its own error line
        try:
            rows.append({"file": name, "valid": True, "kind": validate_file(name),
                         "error": None})
        except DsmpError as exc:
            click.echo(f"error: {printable(shortened(str(exc)))}", err=True)
            rows.append({"file": name, "valid": False, "kind": None, "error": str(exc)})
            continue
        if fmt == "table":
            click.echo(f"{printable(name)}: valid {rows[-1]['kind']}")
    if fmt == "json":
        click.echo(dumps(rows))
    elif fmt == "csv":
        click.echo(csv_text(rows), nl=False)
    if any(not r["valid"] for r in rows):
        sys.exit(1)


def main(argv: list[str] | None = None) -> None:
    """Entry point: user mistakes become one ``error:`` line (names in it escaped, so it stays
    one line) and a non-zero exit."""
    if sys.stdout is None:  # closed by the caller: what goes there is an error, not lost
        sys.stdout = terminal.ClosedStdout()
    for stream in (sys.stdout, sys.stderr):  # a non-UTF-8 name is shown, never a crash
        with contextlib.suppress(AttributeError, ValueError):
            stream.reconfigure(errors="backslashreplace")  # type: ignore[union-attr]
    previous = {sig: signal.signal(sig, terminal.stop) for sig in terminal.STOP_SIGNALS}
    try:
        with cli_words(FLAGS), warnings.catch_warnings():
            shown = warnings.showwarning

            def show(message: Any, category: type[Warning], *args: Any, **kw: Any) -> None:
                """A library warning as one ``warning:`` line (others as Python shows them)."""
                if issubclass(category, DsmpWarning):
                    click.echo(f"warning: {printable(shortened(str(message)))}", err=True)
                else:
                    shown(message, category, *args, **kw)

            warnings.simplefilter("always", DsmpWarning)
            warnings.showwarning = show
            cli.main(args=argv, prog_name="dsmp", standalone_mode=False)
    except DsmpError as exc:
        click.echo(f"error: {printable(shortened(str(exc)))}", err=True)
        sys.exit(1)
    except OSError as exc:
        line = terminal.os_error_line(exc)
        if line is None:
            raise
        click.echo(line, err=True)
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
        message = printable(shortened(exc.format_message().replace("\n", " ")))
        click.echo(f"error: {message} (see '{command} --help')", err=True)
        sys.exit(2)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except click.Abort:
        click.echo("error: aborted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        click.echo(f"error: {printable(shortened(exc.format_message()))}", err=True)
        sys.exit(exc.exit_code)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


if __name__ == "__main__":
    main()
