"""bikepark's command-line interface (click). Each command parses its arguments, calls
one library function, and turns a library error into a click error (exit code 2 for
bad input). How progress is shown (bars, lines) is :mod:`.progress`."""

from __future__ import annotations

import click

from .. import __version__


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="bikepark")
def main() -> None:
    """Batch experiments and reports for the polar-coordinate parking law of the
    kinematic bicycle (Todorovski, Kim, Astolfi, Krstic)."""


from ..sim import engines as _engines  # noqa: E402 (light: numpy only; for --engine choices)


class _BadInput(click.ClickException):
    """One line ``Error: ...`` on stderr, exit code 2 (bad input), no usage block."""

    exit_code = 2


class _EnvironmentFailure(click.ClickException):
    """One line ``Error: ...`` on stderr, exit code 1 (the file system failed: disk full,
    file too large; docs/robustness.md)."""

    exit_code = 1


def _refused(exc) -> click.ClickException:
    """A library error as one line: exit code 1 where the file system failed while
    results were written (:class:`~bikepark.errors.StorageError`), else 2 (bad input)."""
    from ..errors import StorageError

    if isinstance(exc, StorageError):
        return _EnvironmentFailure(str(exc))
    return _BadInput(str(exc))


def _echo(text: str, err: bool = False) -> None:
    """``click.echo``, a stream that refuses the write (stdout on a full device, a closed
    pipe) being one line and exit code 1, like any write the file system refuses."""
    import os
    import sys

    from ..experiment.workdir import cannot_write

    try:
        click.echo(text, err=err)
    except OSError as exc:
        stream = sys.stderr if err else sys.stdout
        try:  # what is left in the stream's buffer must not fail again at exit
            os.dup2(os.open(os.devnull, os.O_WRONLY), stream.fileno())
        except (OSError, ValueError, AttributeError):  # pragma: no cover (no real fd)
            pass
        name = "stderr" if err else "stdout"
        raise _EnvironmentFailure(cannot_write(OSError(exc.errno, exc.strerror), name)) \
            from None


@main.command("validate")
@click.argument("spec_file", metavar="SPEC", type=click.Path(dir_okay=True))
def validate_cmd(spec_file: str) -> None:
    """Check the experiment spec SPEC and print how many cases it expands to."""
    from ..errors import BikeparkError
    from ..experiment.spec import load_spec

    try:
        s = load_spec(spec_file)
    except BikeparkError as exc:
        raise _refused(exc) from None
    per_group = ", ".join(f"{g.name}: {len(g)}" for g in s.groups)
    _echo(f"{spec_file}: ok, spec '{s.name}' expands to {s.n_cases} cases ({per_group}); "
               f"engine {s.options.engine}, chunk size {s.options.chunk_size}, "
               f"hash {s.hash[:12]}")


@main.command("controllers")
def controllers_cmd() -> None:
    """List the controller types a spec's 'controller: {type: ...}' accepts, with their
    parameters, units, defaults and rules."""
    from ..controllers import describe

    _echo(describe())


def _chosen_executor(ctx, executor_kind: str, scheduler, workers: int, keep_alive: bool):
    """The executor of ``--executor`` and ``--scheduler`` (None: the library's local pool
    of ``--workers``); ``--workers`` sizes bikepark's own Dask cluster only if given."""
    if executor_kind != "dask" and scheduler is None:
        return None
    if executor_kind != "dask":
        raise _BadInput(f"--scheduler {scheduler}: needs --executor dask")
    from ..experiment.executors import make_executor

    given = ctx.get_parameter_source("workers") != click.core.ParameterSource.DEFAULT
    return make_executor(workers if given else None, None, "dask", scheduler,
                         keep_alive=keep_alive)


def _before_the_work(what: str, prepare):
    """``prepare()`` (reading the spec, choosing the executor), Ctrl-C, SIGTERM and SIGHUP
    ending the command in one line, exit 130: nothing is written yet. Once the library
    works, it answers them itself (docs/robustness.md)."""
    import sys

    from .. import interrupts

    try:
        with interrupts.stopping_on_signals():
            return prepare()
    except KeyboardInterrupt:
        click.echo(f"interrupted: {what}; nothing was written", err=True)
        sys.exit(130)


_EXECUTOR_OPTIONS = (
    click.option("--executor", "executor_kind", type=click.Choice(["local", "dask"]),
                 default="local", show_default=True,
                 help="local: a process pool; dask: Dask distributed (pip install "
                      "'bikepark[dask]'), a local cluster of --workers processes [default: "
                      "the core count] or the cluster at --scheduler."),
    click.option("--scheduler", default=None, metavar="tcp://HOST:PORT",
                 help="Address of a running Dask scheduler (with --executor dask)."),
)


def _executor_options(command):
    for option in reversed(_EXECUTOR_OPTIONS):
        command = option(command)
    return command


@main.command("run")
@click.argument("spec_file", metavar="SPEC", type=click.Path(dir_okay=True))
@click.option("--out", "out_dir", type=click.Path(), default=None,
              help="Run directory [default: runs/<name>].")
@click.option("--workers", type=click.IntRange(min=1), default=2, show_default=True,
              help="Worker processes; 1 runs in-process.")
@click.option("--engine", type=click.Choice(_engines.ENGINES),
              default=None, help="Simulation engine (overrides the spec's options.engine).")
@click.option("--force", is_flag=True, help="Overwrite a run of a different spec in --out.")
@click.option("--no-trajectories", is_flag=True, help="Store per-case summaries only.")
@click.option("--quiet", "-q", is_flag=True, help="No progress and no summary.")
@click.option("--start-method", type=click.Choice(["fork", "spawn", "forkserver"]),
              envvar="BIKEPARK_START_METHOD", default=None,
              help="Multiprocessing start method [default: the platform's; "
                   "env BIKEPARK_START_METHOD].")
@_executor_options
@click.pass_context
def run_cmd(ctx, spec_file, out_dir, workers, engine, force, no_trajectories, quiet,
            start_method, executor_kind, scheduler):
    """Simulate every case of the experiment spec SPEC into a run directory (resumable)."""
    import sys

    from ..errors import BikeparkError
    from ..experiment import runner
    from ..experiment.spec import load_spec
    from .progress import RunProgress

    def prepare():
        s = load_spec(spec_file)
        if engine is not None:
            s = s.with_options(engine=engine)
        return s, _chosen_executor(ctx, executor_kind, scheduler, workers, False)

    try:
        s, executor = _before_the_work(f"before the run of {spec_file} started", prepare)
        with RunProgress("bar" if sys.stderr.isatty() else "lines") as progress:
            result = runner.run(s, out_dir or f"runs/{s.name}", workers, force=force,
                                write_trajectories=not no_trajectories,
                                progress=None if quiet else progress,
                                start_method=start_method, executor=executor)
    except runner.RunInterrupted as exc:
        click.echo(str(exc), err=True)
        sys.exit(130)
    except BikeparkError as exc:
        raise _refused(exc) from None
    if not quiet:
        _echo(result.summary())
        for note in result.notes:
            _echo(f"note: {note}", err=True)


@main.command("tune")
@click.argument("spec_file", metavar="TUNE", type=click.Path(dir_okay=True))
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="Tune directory [default: runs/<name>].")
@click.option("--workers", type=click.IntRange(min=1), default=2, show_default=True,
              help="Worker processes; 1 runs in-process.")
@click.option("--force", is_flag=True, help="Overwrite another spec's tune or run in --out.")
@click.option("--quiet", "-q", is_flag=True, help="No progress lines and no summary.")
@_executor_options
@click.pass_context
def tune_cmd(ctx, spec_file, out_dir, workers, force, quiet, executor_kind, scheduler):
    """Choose the controller parameters of the tune spec TUNE by differential evolution
    over its scenarios (resumable); one progress line per generation."""
    import sys

    from ..errors import BikeparkError
    from ..experiment.runner import RunInterrupted
    from ..experiment.spec import load_tune_spec
    from ..experiment.tuning import tune
    from .progress import TuneProgress

    def prepare():
        s = load_tune_spec(spec_file)
        return s, _chosen_executor(ctx, executor_kind, scheduler, workers, True)

    executor = None
    try:
        s, executor = _before_the_work(f"before the tune of {spec_file} started", prepare)
        result = tune(s, out_dir or f"runs/{s.name}", workers, force=force,
                      progress=None if quiet else TuneProgress(), executor=executor)
    except RunInterrupted as exc:
        click.echo(str(exc), err=True)
        sys.exit(130)
    except BikeparkError as exc:
        raise _refused(exc) from None
    finally:
        if executor is not None:
            executor.close()
    if not quiet:
        _echo(result.summary())


@main.command("analyze")
@click.argument("spec_file", metavar="SPEC", type=click.Path(dir_okay=True))
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="Output directory [default: runs/<name>/analysis].")
def analyze_cmd(spec_file, out_dir):
    """Linearization, eigenvalues, rates and controllability (python-control) of the gain
    sets of the run spec SPEC (only gains and wheelbase matter)."""
    from .. import analyze as analysis_io
    from ..errors import BikeparkError

    try:
        output = analysis_io.analyze_spec(spec_file, out_dir)
    except BikeparkError as exc:
        raise _refused(exc) from None
    _echo(output.summary())


@main.command("report")
@click.argument("run_dir", metavar="RUN", type=click.Path())
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="Output directory [default: RUN/report].")
@click.option("--format", "fmt", type=click.Choice(["pdf", "png", "both"]), default="both",
              show_default=True, help="report.pdf, one PNG per figure, or both.")
@click.option("--check", "check_file", type=click.Path(dir_okay=False), default=None,
              help="Compare the new metrics.json with this committed one; exit 1 if they "
                   "differ beyond the stated tolerance.")
def report_cmd(run_dir, out_dir, fmt, check_file):
    """Render the paper's figures and the run report of the run directory RUN (PDF, PNG,
    metrics.json)."""
    import sys

    from .. import report
    from ..errors import BikeparkError

    try:
        result = report.render_report(run_dir, out_dir, fmt)
        problems = report.check_metrics(result.out / "metrics.json", check_file) \
            if check_file else []
    except BikeparkError as exc:
        raise _refused(exc) from None
    _echo(f"{result.out}: {len(result.pages)} pages, {len(result.files)} files")
    for note in result.notes:
        _echo(f"note: {note}", err=True)
    table = report.headline_table(report.read_metrics(result.out / "metrics.json"))
    if table:
        _echo(table)
    if problems:
        click.echo(f"metrics differ from {check_file}:\n  " + "\n  ".join(problems), err=True)
        sys.exit(1)


@main.command("animate")
@click.argument("run_dir", metavar="RUN", type=click.Path())
@click.option("--out", "out", type=click.Path(dir_okay=False), required=True,
              help="Output file: FILE.gif (Pillow) or FILE.mp4 (ffmpeg: the system's or "
                   "pip install 'bikepark[video]').")
@click.option("--case", "case_ids", multiple=True, metavar="ID",
              help="A case id of RUN/cases.parquet (or a unique prefix); repeat for "
                   "several, side by side [default: the first 4 ok cases].")
@click.option("--group", default=None, metavar="NAME", help="Only cases of this group.")
@click.option("--fps", type=float, default=12.0, show_default=True, metavar="N",
              help="Frames per second of the clip.")
@click.option("--speed", type=float, default=1.0, show_default=True, metavar="X",
              help="Simulated seconds per second of clip.")
@click.option("--trail", is_flag=True,
              help="Draw the whole path so far [default: its last 3 s].")
@click.option("--size", default="640x360", show_default=True, metavar="WxH",
              help="Frame size in pixels.")
def animate_cmd(run_dir, out, case_ids, group, fps, speed, trail, size):
    """Render a clip (GIF or MP4) of cases of the run directory RUN: the cars to scale,
    their paths, the targets, a clock and gauges of v, a and phi."""
    from .. import animate
    from ..errors import BikeparkError
    from .progress import FrameProgress

    try:
        with FrameProgress() as progress:
            result = animate.animate_run(run_dir, out, case_ids, group, fps, speed, trail,
                                         animate.parse_size(size), progress=progress)
    except BikeparkError as exc:
        raise _refused(exc) from None
    _echo(result.summary())
