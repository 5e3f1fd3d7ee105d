"""``bikepark animate``: frames sampled at --fps and --speed (read back with Pillow), the
drawn car where the stored trajectory puts it (on the artists' data), byte-identical
GIFs, and one-line errors with exit code 2 for bad input."""

from __future__ import annotations

import math
import shutil

import matplotlib as mpl
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from conftest import SMALL_SPEC, invoke, one_error_line
from matplotlib.backends.backend_agg import FigureCanvasAgg
from PIL import Image, ImageSequence

from bikepark import animate
from bikepark.experiment import runner, spec
from bikepark.iotools import rundir
from bikepark.plotting.animation import REQUIRED_COLUMNS, animate_cases
from bikepark.plotting.style import STYLE

#: The two ideal cases of the small spec (group ``forward``) and one whose steering is
#: clipped at 35 degrees and acceleration at 2 m/s^2 (a realistic plant: the commanded
#: inputs are stored), 2 s at 0.1 s.
TINY = SMALL_SPEC + """\
  clipped:
    plant: {steer_limit: {degrees: 35}, accel_limit: 2.0}
    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: {x: 0.0, y: 1.0, theta: 0.0, v: 0.0}
"""


def _run(tmp_path_factory, name, text=TINY, **kw):
    out = tmp_path_factory.mktemp(name) / "run"
    runner.run(spec.loads_spec(text), out, workers=1, **kw)
    return out


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    return _run(tmp_path_factory, "tiny")


def _cli(*args):
    return invoke("animate", *args)


def _durations(path):
    """Per-frame delays [ms] of a GIF, read back with Pillow."""
    with Image.open(path) as im:
        return [frame.info["duration"] for frame in ImageSequence.Iterator(im)]


def _cases_and_traj(run_dir):
    run = rundir.open_run(run_dir)
    have = set(run.trajectory_columns)
    cols = [*REQUIRED_COLUMNS, *(c for c in ("accel_cmd", "steer_cmd") if c in have)]
    return run.cases, rundir.read_trajectories(run, run.cases["case_id"], cols)


def _same_angle(a, b):
    """Angles ``a`` and ``b`` [rad] equal modulo 2 pi."""
    return abs(math.remainder(a - b, 2 * math.pi)) < 1e-9


def _artist(fig, gid):
    found = fig.findobj(lambda a: a.get_gid() == gid)
    assert len(found) == 1, gid
    return found[0]


# ---------------------------------------------------------------------------
# Frames: count and length from --fps and --speed, read back with Pillow
# ---------------------------------------------------------------------------

@pytest.mark.parametrize(("fps", "speed", "n_frames"), [
    (10.0, 1.0, 21),   # t_k = 0.1 k s up to 2 s: k = 0 .. 20
    (12.0, 0.5, 49),   # t_k = k / 24 s: k = 0 .. 48
    (5.0, 4.0, 4),     # t_k = 0.8 k s: 0, 0.8, 1.6 (2.4 > 2), and the end, 2 s
])
def test_gif_frame_count_and_duration_follow_fps_and_speed(tiny_run, tmp_path, fps, speed,
                                                          n_frames):
    out = tmp_path / "c.gif"
    res = _cli(tiny_run, "--out", out, "--fps", fps, "--speed", speed, "--size", "320x180")
    assert res.exit_code == 0, res.output
    delays = _durations(out)
    assert len(delays) == n_frames
    # the clip lasts n / fps: whole centiseconds summing to round(100 n / fps) cs
    assert sum(delays) == 10 * round(100 * n_frames / fps)
    assert abs(sum(delays) / 1000 - n_frames / fps) <= 0.005
    # no frame drifts by more than one rounding from 1 / fps (the last, ending the run,
    # lasts as long as the others)
    assert all(abs(d - 1000 / fps) < 10 for d in delays)
    with Image.open(out) as im:
        assert im.size == (320, 180)
    assert f"{n_frames} frames" in res.output


def test_frame_durations_end_on_whole_centiseconds():
    """83.3 ms at 12 fps: 80, 90, 80 ms ... ends at round(100 (k + 1) / 12) cs."""
    d = animate.frame_durations(12, 12.0)
    assert d == [80, 90, 80, 80, 90, 80, 80, 90, 80, 80, 90, 80] and sum(d) == 1000


def test_progress_is_called_once_per_frame(tiny_run, tmp_path):
    """A start event, then one per frame (bikepark.progress)."""
    calls = []
    res = animate.animate_run(tiny_run, tmp_path / "p.gif", fps=10, size=(240, 160),
                              progress=lambda e: calls.append((e.done, e.total, e.unit)))
    assert calls == [(k, 21, "frames") for k in range(22)] and res.n_frames == 21


# ---------------------------------------------------------------------------
# The drawing: the car where the trajectory says, on the artists' data
# ---------------------------------------------------------------------------

def _check_car(fig, row, s, L):
    """The drawn car of ``row`` is at the rear-axle pose ``s`` (x, y, theta, steer) of a
    car of wheelbase ``L``: hand geometry, not the drawing code."""
    cid = row.case_id
    x, y, th = s["x"], s["y"], s["theta"]
    heading = np.array([math.cos(th), math.sin(th)])
    rear = _artist(fig, f"axle:rear:{cid}").get_xydata().mean(axis=0)
    front = _artist(fig, f"axle:front:{cid}").get_xydata().mean(axis=0)
    np.testing.assert_allclose(rear, [x, y], atol=1e-9)
    np.testing.assert_allclose(front, [x, y] + L * heading, atol=1e-9)
    # the body: rear and front overhangs 0.2 L, so its centre is L / 2 ahead of the axle
    body = _artist(fig, f"car:{cid}").get_xy()[:4]
    np.testing.assert_allclose(body.mean(axis=0), [x, y] + 0.5 * L * heading, atol=1e-9)
    length = np.linalg.norm(body[1] - body[0])
    assert length == pytest.approx(1.4 * L)
    # the wheels: rear ones along the heading, front ones at theta + phi
    segs = _artist(fig, f"wheels:{cid}").get_segments()
    for seg, angle in zip(segs, (th, th, th + s["steer"], th + s["steer"]), strict=True):
        d = seg[1] - seg[0]
        assert _same_angle(math.atan2(d[1], d[0]), angle)
    # the path so far ends at the car
    path = _artist(fig, f"path:{cid}").get_xydata()
    np.testing.assert_allclose(path[-1], [x, y], atol=1e-12)


def test_the_drawn_car_is_at_the_stored_sample(tiny_run):
    """At 10 fps and speed 1 frame k shows t = 0.1 k s, a stored sample: every case's car
    sits at that row of the trajectory."""
    cases, traj = _cases_and_traj(tiny_run)
    with mpl.rc_context(STYLE):
        anim = animate_cases(cases, traj, fps=10.0, speed=1.0, size=(480, 270))
        for k in (0, 7, 20):
            anim.draw_frame(k)
            for row in cases.itertuples():
                d = traj[traj.case_id == row.case_id].sort_values("t")
                r = d.iloc[k]
                assert r["t"] == pytest.approx(0.1 * k)
                _check_car(anim.fig, row, r, 4.5)
            assert _artist(anim.fig, "clock").get_text() == f"t = {0.1 * k:.1f} s"


def test_the_drawn_car_between_samples_is_interpolated(tiny_run):
    """At 4 fps and speed 0.3 frame 5 shows t = 0.375 s: between the samples at 0.3 and
    0.4 s, three quarters of the way."""
    cases, traj = _cases_and_traj(tiny_run)
    row = next(cases.itertuples())
    d = traj[traj.case_id == row.case_id].sort_values("t").reset_index(drop=True)
    a, b = d.iloc[3], d.iloc[4]
    assert (a["t"], b["t"]) == pytest.approx((0.3, 0.4))
    s = {c: 0.25 * a[c] + 0.75 * b[c] for c in ("x", "y", "theta", "steer")}
    with mpl.rc_context(STYLE):
        anim = animate_cases(cases.iloc[:1], traj, fps=4.0, speed=0.3, size=(320, 180))
        anim.draw_frame(5)
    assert anim.times[5] == pytest.approx(0.375)
    _check_car(anim.fig, row, s, 4.5)


def test_commanded_wheels_are_ghosted_where_they_differ_and_limits_shown(tiny_run):
    """The clipped case: its commanded steering exceeds 35 degrees at the start, so the
    ghost wheels show at theta + steer_cmd; the ideal (forward) cases show none; the
    gauges of a and phi of the clipped case carry its limits."""
    cases, traj = _cases_and_traj(tiny_run)
    clipped = cases[cases.group == "clipped"].iloc[0]
    d = traj[traj.case_id == clipped.case_id].sort_values("t").reset_index(drop=True)
    k = int(np.argmax(np.abs(d.steer_cmd - d.steer).to_numpy() > math.radians(1)))
    assert abs(d.steer_cmd[k]) > math.radians(35) >= abs(d.steer[k]) - 1e-12
    with mpl.rc_context(STYLE):
        anim = animate_cases(cases, traj, fps=10.0, speed=1.0, size=(480, 270))
        anim.draw_frame(k)
    fig = anim.fig
    ghost = _artist(fig, f"wheels_cmd:{clipped.case_id}")
    assert ghost.get_visible()
    for seg in ghost.get_segments():
        dd = seg[1] - seg[0]
        assert _same_angle(math.atan2(dd[1], dd[0]), d.theta[k] + d.steer_cmd[k])
    for row in cases[cases.group == "forward"].itertuples():
        assert not _artist(fig, f"wheels_cmd:{row.case_id}").get_visible()
        assert not fig.findobj(lambda a, r=row: a.get_gid() == f"limit:steer:{r.case_id}")
    marks = _artist(fig, f"limit:steer:{clipped.case_id}").get_xdata()
    span = 90.0  # the phi gauge runs to +-90 degrees
    np.testing.assert_allclose(marks, [-35 / span, 35 / span])
    assert _artist(fig, f"limit:accel:{clipped.case_id}") is not None
    # the phi gauge's bar: applied angle over its range, the tick at the commanded one
    bar = _artist(fig, f"gauge:steer:{clipped.case_id}")
    assert bar.get_width() == pytest.approx(math.degrees(d.steer[k]) / span)
    tick = _artist(fig, f"gauge_cmd:steer:{clipped.case_id}")
    assert tick.get_visible()
    assert tick.get_xdata()[0] == pytest.approx(
        float(np.clip(math.degrees(d.steer_cmd[k]) / span, -1, 1)))


def test_baked_frames_have_the_pixels_of_whole_renders(tiny_run):
    """bake() renders the fixed artists once: every frame's pixels equal those of drawing
    the whole figure."""
    cases, traj = _cases_and_traj(tiny_run)

    def pixels(anim, k):
        anim.draw_frame(k)
        canvas = FigureCanvasAgg(anim.fig)
        canvas.draw()
        return np.asarray(canvas.buffer_rgba()).copy()

    with mpl.rc_context(STYLE):
        baked = animate_cases(cases, traj, fps=10.0, size=(480, 270), bake=True)
        whole = animate_cases(cases, traj, fps=10.0, size=(480, 270), bake=False)
        for k in (0, 3, 20):
            a, b = pixels(baked, k), pixels(whole, k)
            assert (a[..., :3] != 255).any()  # something is drawn
            np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------------------
# Reproducibility
# ---------------------------------------------------------------------------

def test_same_input_gives_byte_identical_gifs(tiny_run, tmp_path):
    a, b = tmp_path / "a.gif", tmp_path / "b.gif"
    for out in (a, b):
        res = _cli(tiny_run, "--out", out, "--fps", 8, "--size", "320x180", "--trail")
        assert res.exit_code == 0, res.output
    assert a.read_bytes() == b.read_bytes()
    assert not list(tmp_path.glob(".*tmp*"))  # no temporary left behind


def test_case_selection_by_id_prefix_and_group(tiny_run, tmp_path):
    cases = pd.read_parquet(tiny_run / rundir.CASES)
    clipped = cases[cases.group == "clipped"].case_id.iloc[0]
    res = animate.animate_run(tiny_run, tmp_path / "s.gif", case_ids=[clipped[:8]],
                              size=(240, 160))
    assert res.case_ids == [clipped]
    res = animate.animate_run(tiny_run, tmp_path / "g.gif", group="forward", size=(240, 160))
    assert res.case_ids == list(cases[cases.group == "forward"].case_id)


# ---------------------------------------------------------------------------
# MP4
# ---------------------------------------------------------------------------

def test_mp4_without_ffmpeg_says_how_to_get_it(tiny_run, tmp_path, monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda name: None)
    monkeypatch.setitem(__import__("sys").modules, "imageio_ffmpeg", None)
    out = tmp_path / "c.mp4"
    one_error_line(_cli(tiny_run, "--out", out), "needs ffmpeg", "pip install 'bikepark[video]'")
    assert not out.exists() and not list(tmp_path.iterdir())


def test_mp4_with_ffmpeg(tiny_run, tmp_path):
    try:
        animate.ffmpeg_path("x.mp4")
    except animate.AnimateError:
        pytest.skip("no ffmpeg (system or imageio-ffmpeg) on this machine")
    out = tmp_path / "c.mp4"
    res = _cli(tiny_run, "--out", out, "--fps", 10, "--size", "320x180")
    assert res.exit_code == 0, res.output
    head = out.read_bytes()[:64]
    assert b"ftyp" in head  # an ISO media file
    assert "21 frames" in res.output


# ---------------------------------------------------------------------------
# Bad input: one line, exit code 2
# ---------------------------------------------------------------------------

@pytest.mark.parametrize(("args", "needles"), [
    (["--case", "nosuchcase"], ["--case", '"nosuchcase"', "no such case", "cases.parquet"]),
    (["--fps", "0"], ["--fps", "fps > 0"]),
    (["--fps", "-3"], ["--fps", "fps > 0"]),
    (["--speed", "0"], ["--speed", "speed > 0"]),
    (["--fps", "60"], ["--fps", "fps <= 50"]),
    (["--size", "big"], ["--size", "WxH"]),
    (["--group", "nope"], ["--group", "one of the groups", "forward, clipped"]),
])
def test_bad_options_are_one_line_errors(tiny_run, tmp_path, args, needles):
    out = tmp_path / "c.gif"
    one_error_line(_cli(tiny_run, "--out", out, *args), *needles)
    assert not out.exists()


def test_unknown_extension_is_a_one_line_error(tiny_run, tmp_path):
    one_error_line(_cli(tiny_run, "--out", tmp_path / "c.avi"),
                    "--out", "c.avi", ".gif or .mp4")


def test_empty_run_is_a_one_line_error(tiny_run, tmp_path):
    empty = tmp_path / "empty"
    shutil.copytree(tiny_run, empty)
    table = pq.read_table(empty / rundir.CASES)
    pq.write_table(table.slice(0, 0), empty / rundir.CASES)
    one_error_line(_cli(empty, "--out", tmp_path / "c.gif"), "cases.parquet", "no cases")
    one_error_line(_cli(tmp_path / "nothing", "--out", tmp_path / "c.gif"),
                    "nothing", "does not exist")


def test_run_without_trajectories_is_a_one_line_error(tmp_path_factory, tmp_path):
    run = _run(tmp_path_factory, "notraj", write_trajectories=False)
    one_error_line(_cli(run, "--out", tmp_path / "c.gif"), "trajectories.parquet",
                    "no trajectory parts")


def test_missing_columns_are_named_in_one_line(tmp_path_factory, tmp_path):
    text = TINY.replace("cases:\n", "options: {trajectory_columns: [x, y, theta, v]}\ncases:\n")
    run = _run(tmp_path_factory, "fewcols", text)
    one_error_line(_cli(run, "--out", tmp_path / "c.gif"), "trajectories.parquet",
                   "lacks trajectory columns accel, steer")
