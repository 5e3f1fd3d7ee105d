"""``bikepark animate RUN --out FILE``: a clip of some cases of a run, GIF or MP4.

Reads a run directory only through :mod:`bikepark.iotools.rundir` (``cases.parquet`` and
the trajectory parts holding the chosen cases, with only the needed columns), draws the
cases side by side with :func:`bikepark.plotting.animation.animate_cases` and saves the
frames:

* ``.gif``: :class:`matplotlib.animation.PillowWriter` (no dependency beyond matplotlib's
  Pillow). Frames are quantized without dithering to the drawing's fixed palette
  (:func:`bikepark.plotting.animation.palette`), one global colour table, and pixels
  unchanged from the previous frame are transparent, so a clip stays small. GIF delays
  are whole centiseconds: frame ``k`` lasts ``round((k + 1) 100 / fps) - round(k 100 /
  fps)`` cs (:func:`frame_durations`), so the clip's length is ``n_frames / fps`` within
  5 ms whatever the fps, where one rounded delay would drift (83 ms at 12 fps is stored
  as 80 ms: 4 % fast). Viewers slow down delays under 2 cs, hence ``fps <= 50``.
* ``.mp4``: :class:`matplotlib.animation.FFMpegWriter` (h264) with the system's ffmpeg or
  the one of ``imageio-ffmpeg`` (``pip install 'bikepark[video]'``); without either, one
  line says how to get it (never matplotlib's silent fallback to another writer).

Frame ``k`` shows the simulated time ``t_k = k speed / fps``, ``k = 0 .. ceil(T fps /
speed) - 1``, and the last frame ``T``, the end of the longest trajectory drawn (the
final state is always drawn). At most :data:`MAX_FRAMES` frames, counted before any is
allocated.

The output is checked before any frame is drawn: its name fits the file system, its
folder can be created and written (docs/robustness.md); a write the file system refuses later
(disk full) is one line and leaves no partial clip.

Byte reproducibility: the frames are drawn and saved inside
:func:`matplotlib.rc_context` (:data:`bikepark.plotting.style.STYLE`, fonts shipped with
matplotlib); a GIF holds no timestamp, so the same input gives the same bytes.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

from .errors import BikeparkError, short_repr
from .experiment.workdir import NAME_MAX, check_name, check_output_dir, write_error
from .iotools.rundir import CASES, TRAJECTORIES, open_run, read_trajectories
from .progress import ProgressEvent, check_progress

#: Output formats, by file extension.
FORMATS = (".gif", ".mp4")
#: Defaults of the command.
DEFAULT_FPS = 12.0
DEFAULT_SPEED = 1.0
DEFAULT_SIZE = (640, 360)
#: Cases drawn when none are given: the first ok ones of the run (or of the group).
DEFAULT_CASES = 4
#: Most cases in one frame.
MAX_CASES = 12
#: Most frames of a clip.
MAX_FRAMES = 20_000
#: Highest frame rate of a GIF [1/s] (viewers slow down delays under 2 cs).
MAX_GIF_FPS = 50.0
#: Smallest and largest frame [px].
MIN_SIZE = (120, 80)
MAX_SIZE = (3840, 2160)
#: Ids listed when an id is unknown.
SHOW_IDS = 4


class AnimateError(BikeparkError, ValueError):
    """Bad input of ``bikepark animate``: an option, a case, or a run it cannot draw."""


def _bad(option: str, value, rule: str) -> AnimateError:
    return AnimateError(f"{option} = {short_repr(value)}: {rule}")


@dataclass
class AnimateResult:
    """What :func:`animate_run` wrote."""

    out: Path
    case_ids: list[str]
    n_frames: int
    fps: float
    speed: float
    #: Length of the clip [s].
    duration: float
    #: Simulated time shown [s] (the last frame's).
    t_last: float
    size: tuple[int, int]
    n_bytes: int = 0
    notes: list[str] = field(default_factory=list)

    def summary(self) -> str:
        """One line: file, frames, length, cases, size."""
        return (f"{self.out}: {self.n_frames} frames, {self.duration:.2f} s at "
                f"{self.fps:g} fps (speed {self.speed:g}, t = 0 .. {self.t_last:.3g} s), "
                f"{len(self.case_ids)} cases, {self.size[0]}x{self.size[1]}, "
                f"{self.n_bytes} bytes")


def parse_size(text: str) -> tuple[int, int]:
    """``"640x360"`` -> ``(640, 360)`` [px] (the range is :func:`check_options`'s)."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX×]\s*(\d+)\s*", str(text))
    if not m:
        raise _bad("--size", text, "WxH in pixels, e.g. 640x360")
    # a number of more digits than any frame is refused by the range, not converted
    return tuple(int(g) if len(g) <= 9 else 10 ** 9 for g in m.groups())


def _check_number(option: str, value, rule_max: float | None = None) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise _bad(option, value, f"{option[2:]} > 0") from None
    if not (math.isfinite(number) and number > 0):
        raise _bad(option, value, f"{option[2:]} > 0")
    return number


def check_options(out, fps, speed, size) -> tuple[Path, str, float, float, tuple[int, int]]:
    """Validate the options before any work: ``(out, suffix, fps, speed, size)``."""
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in FORMATS:
        raise _bad("--out", str(out), f"the file name ends in {' or '.join(FORMATS)}")
    fps = _check_number("--fps", fps)
    speed = _check_number("--speed", speed)
    if suffix == ".gif" and fps > MAX_GIF_FPS:
        raise _bad("--fps", fps, f"fps <= {MAX_GIF_FPS:g} for a GIF (its delays are whole "
                                 "centiseconds; viewers slow down shorter ones)")
    given = size
    if isinstance(size, str):
        size = parse_size(size)
    try:
        w, h = (int(v) for v in size)
    except (TypeError, ValueError):
        raise _bad("--size", size, "WxH in pixels, e.g. 640x360") from None
    if not (MIN_SIZE[0] <= w <= MAX_SIZE[0] and MIN_SIZE[1] <= h <= MAX_SIZE[1]):
        shown = given.strip() if isinstance(given, str) else f"{w}x{h}"
        raise _bad("--size", shown, f"between {MIN_SIZE[0]}x{MIN_SIZE[1]} and "
                                         f"{MAX_SIZE[0]}x{MAX_SIZE[1]} pixels")
    if suffix == ".mp4" and (w % 2 or h % 2):
        raise _bad("--size", f"{w}x{h}", "even width and height for .mp4 (h264)")
    return out, suffix, fps, speed, (w, h)


def ffmpeg_path(out) -> str:
    """The ffmpeg executable: the system's, else ``imageio-ffmpeg``'s."""
    found = shutil.which("ffmpeg")
    if found:
        return found
    try:
        import imageio_ffmpeg

        return imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError, OSError):
        pass
    raise AnimateError(f"--out {out}: .mp4 needs ffmpeg: install it (e.g. apt install "
                       "ffmpeg) or pip install 'bikepark[video]'")


def frame_durations(n_frames: int, fps: float) -> list[int]:
    """Delays of the frames of a GIF [ms], whole centiseconds: frame ``k`` lasts until
    ``round((k + 1) 100 / fps)`` cs, so their sum is ``round(100 n_frames / fps)`` cs."""
    ends = [round((k + 1) * 100.0 / fps) for k in range(n_frames)]
    return [10 * (b - a) for a, b in zip([0, *ends[:-1]], ends, strict=True)]


def _ids_hint(ids) -> str:
    ids = list(ids)
    shown = ", ".join(ids[:SHOW_IDS]) + (", ..." if len(ids) > SHOW_IDS else "")
    return f"{len(ids)} cases: {shown}"


def select_cases(run, case_ids=(), group: str | None = None):
    """The ``cases.parquet`` rows to draw, in the order given (default: the first
    :data:`DEFAULT_CASES` ok cases of the run, or of ``group``, in run order)."""
    cases = run.cases
    where = f"{run.path / CASES}"
    if group is not None:
        groups = list(dict.fromkeys(cases["group"]))
        if group not in groups:
            raise _bad("--group", group, f"one of the groups of {where}: "
                                         f"{', '.join(map(str, groups[:8]))}")
        pool = cases[cases["group"] == group]
    else:
        pool = cases
    if not case_ids:
        chosen = pool[pool["status"] == "ok"].head(DEFAULT_CASES)
        if chosen.empty:
            scope = f"group {group} of " if group is not None else ""
            raise AnimateError(f"{scope}{where} has no ok case to draw "
                               f"({len(pool)} cases, none simulated to a trajectory)")
        return chosen.reset_index(drop=True)
    case_ids = list(dict.fromkeys(str(c) for c in case_ids))
    if len(case_ids) > MAX_CASES:
        raise _bad("--case", f"{len(case_ids)} ids", f"at most {MAX_CASES} cases in a frame")
    all_ids = list(cases["case_id"])
    rows = []
    for cid in case_ids:
        matches = [i for i in all_ids if i == cid] or [i for i in all_ids if i.startswith(cid)]
        if not matches:
            raise _bad("--case", cid, f"no such case in {where} (it has "
                                      f"{_ids_hint(pool['case_id'])})")
        if len(matches) > 1:
            raise _bad("--case", cid, f"ambiguous: the prefix of {_ids_hint(matches)}; give "
                                      "more of the id")
        row = cases[cases["case_id"] == matches[0]]
        if group is not None and row["group"].iloc[0] != group:
            raise _bad("--case", cid, f"not in --group {group} (it is in "
                                      f"{row['group'].iloc[0]})")
        status = str(row["status"].iloc[0])
        if status != "ok":
            message = str(row["message"].iloc[0] or "")
            raise _bad("--case", cid, f"the case is {status}, it has no trajectory"
                       + (f" ({message})" if message else ""))
        rows.append(row)
    import pandas as pd

    return pd.concat(rows, ignore_index=True)


def _read(run, chosen):
    """The trajectories of the chosen cases, with the columns an animation needs."""
    from .plotting.animation import COMMAND_COLUMNS, REQUIRED_COLUMNS

    tdir = run.path / TRAJECTORIES
    if not run.parts:
        stored = run.manifest.get("trajectory_columns", ())
        why = (" (made with --no-trajectories: run `bikepark run SPEC` again without it)"
               if stored is None or run.manifest.get("trajectories") is False else "")
        raise AnimateError(f"{tdir}: no trajectory parts, nothing to animate{why}")
    have = set(run.trajectory_columns)
    missing = [c for c in REQUIRED_COLUMNS if c not in have]
    if missing:
        raise AnimateError(f"{tdir} lacks trajectory columns {', '.join(missing)} that "
                           f"animate needs (the run stored "
                           f"{', '.join(run.trajectory_columns[1:])}: drop or "
                           "extend options.trajectory_columns and run again)")
    columns = [*REQUIRED_COLUMNS, *(c for c in COMMAND_COLUMNS if c in have)]
    traj = read_trajectories(run, chosen["case_id"], columns)
    found = set(traj["case_id"].unique())
    lost = [c for c in chosen["case_id"] if c not in found]
    if lost:
        raise AnimateError(f"{tdir} has no rows of ok case {lost[0]} (a part file is "
                           "missing: run `bikepark run SPEC` again to redo it)")
    return traj


def _gif_writer(fps: float, n_cases: int):
    """A :class:`~matplotlib.animation.PillowWriter` that quantizes each frame to the
    drawing's palette and writes exact centisecond delays."""
    from matplotlib.animation import PillowWriter
    from PIL import Image

    from .plotting.animation import palette

    colors = palette(n_cases)
    flat = [v for c in colors for v in c]
    pal = Image.new("P", (1, 1))
    pal.putpalette(flat + flat[:3] * (256 - len(colors)))

    class GifWriter(PillowWriter):
        def grab_frame(self, **savefig_kwargs):
            super().grab_frame(**savefig_kwargs)
            frame = self._frames[-1].convert("RGB")
            self._frames[-1] = frame.quantize(palette=pal, dither=Image.Dither.NONE)

        def finish(self):
            self._frames[0].save(self.outfile, format="GIF", save_all=True,
                                 append_images=self._frames[1:], loop=0, optimize=True,
                                 duration=frame_durations(len(self._frames), self.fps),
                                 disposal=1)

    return GifWriter(fps=fps)


def _tmp(out: Path) -> Path:
    """A hidden temporary next to ``out``, with its extension (writers go by it); a name
    too long for the file system is shortened to a digest of it."""
    name = f".{out.stem}.{os.getpid()}.tmp{out.suffix}"
    if len(os.fsencode(name)) > NAME_MAX:
        digest = hashlib.sha256(os.fsencode(out.stem)).hexdigest()[:16]
        name = f".{digest}.{os.getpid()}.tmp{out.suffix}"
    return out.with_name(name)


def animate_run(run_dir, out, case_ids=(), group: str | None = None,
                fps: float = DEFAULT_FPS, speed: float = DEFAULT_SPEED, trail: bool = False,
                size=DEFAULT_SIZE, progress=None) -> AnimateResult:
    """Render a clip of some cases of a run to ``out`` (GIF or MP4).

    Parameters
    ----------
    run_dir : path
        A complete run directory with trajectories.
    out : path
        Output file, ``.gif`` or ``.mp4``; written atomically (a hidden temporary renamed
        over it), its directory created. It is checked before any frame is drawn (its
        name's length, its folder created and writable): one line otherwise.
    case_ids : sequence of str
        Cases to draw, in panel order: ids of ``cases.parquet`` (or unique prefixes; an
        ambiguous one is refused, with some of its matches), at most :data:`MAX_CASES`;
        default: the first :data:`DEFAULT_CASES` ok cases.
    group : str, optional
        Restrict the cases to this group of the spec.
    fps : float
        Frames per second of the clip [1/s], > 0 (GIF: <= :data:`MAX_GIF_FPS`).
    speed : float
        Simulated seconds per second of clip [-], > 0.
    trail : bool
        Draw the whole path so far (default: its last few seconds).
    size : (int, int) or str
        Frame width and height [px], or ``"WxH"``.
    progress : callable, optional
        Called with a :class:`~bikepark.progress.ProgressEvent` of frames before the
        first and after each frame (:mod:`bikepark.progress`).

    Returns
    -------
    AnimateResult

    Raises
    ------
    AnimateError
        One line naming the option, file or case, the value and the rule.
    RunDirError
        If the run directory cannot be read.
    OutputError
        If ``out`` cannot be written (read-only, under a file, under ``/proc``, a name
        too long).
    StorageError
        If the file system fails while the clip is written (disk full): no clip is left.
    """
    import matplotlib as mpl

    out, suffix, fps, speed, size = check_options(out, fps, speed, size)
    check_progress(progress)
    ffmpeg = ffmpeg_path(out) if suffix == ".mp4" else None
    check_name(out, "clip")
    run = open_run(run_dir)
    chosen = select_cases(run, case_ids, group)
    traj = _read(run, chosen)

    from .plotting.animation import animate_cases
    from .plotting.frames import frame_count
    from .plotting.style import STYLE

    t_max = float(traj.groupby("case_id")["t"].max().max())
    n_frames = frame_count(t_max, fps, speed)
    if n_frames > MAX_FRAMES:
        raise _bad("--speed", speed, f"with --fps {fps:g} the {t_max:g} s make {n_frames:.4g} "
                                     f"frames, at most {MAX_FRAMES} (raise --speed or "
                                     "lower --fps)")
    check_output_dir(out.parent, "folder of --out")  # before any frame is drawn
    rc = dict(STYLE)
    if ffmpeg is not None:
        rc["animation.ffmpeg_path"] = ffmpeg
    tmp = _tmp(out)
    with mpl.rc_context(rc):
        anim = animate_cases(chosen, traj, fps=fps, speed=speed, trail=trail, size=size,
                             title=run.name)
        if suffix == ".gif":
            writer = _gif_writer(fps, len(chosen))
        else:
            from matplotlib.animation import FFMpegWriter

            writer = FFMpegWriter(fps=fps, metadata={"comment": "bikepark animate"})
        report = progress or (lambda event: None)
        try:
            report(ProgressEvent(0, anim.n_frames, "frames"))
            with writer.saving(anim.fig, str(tmp), anim.fig.dpi):
                for k in range(anim.n_frames):
                    anim.draw_frame(k)
                    writer.grab_frame()
                    report(ProgressEvent(k + 1, anim.n_frames, "frames"))
            os.replace(tmp, out)
        except OSError as exc:  # disk full, I/O error: one line, no partial clip
            raise write_error(OSError(exc.errno, exc.strerror), out, "no clip written") \
                from None
        except subprocess.CalledProcessError as exc:  # ffmpeg failed writing (disk full)
            raise AnimateError(f"{out}: ffmpeg failed (exit code {exc.returncode}) while "
                               "writing the clip; no clip written") from None
        finally:
            if tmp.exists():
                tmp.unlink()
    return AnimateResult(out, list(anim.case_ids), anim.n_frames, fps, speed,
                         anim.duration, float(anim.times[-1]), size, out.stat().st_size)
