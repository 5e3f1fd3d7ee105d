"""Contact of the car's body with a parking scene in both engines: min_clearance against
an independent rectangle geometry (shapely: GEOS) at the stored output samples, collided
exactly where min_clearance < 0, the stop at the first contact, the travel bound between
checks, t_contact by hand, and the spec's body and scene keys."""

from __future__ import annotations

import math

import numpy as np
import pytest
from click.testing import CliRunner

from bikepark.cli import main
from bikepark.controllers import PolarBicycle
from bikepark.experiment.spec import SpecError, loads_spec
from bikepark.plant import Plant
from bikepark.plant.body import Body
from bikepark.plant.geometry import rectangle_corners
from bikepark.plant.scene import Rectangle, Slot
from bikepark.sim.case import Case, Sensing
from bikepark.sim.contact import CONTACT_TRAVEL, clearance_samples, contact_summary
from bikepark.sim.engines import simulate_chunk, summarize_chunk
from bikepark.sim.metrics import OUTCOMES

shapely = pytest.importorskip("shapely")
from shapely.geometry import MultiPoint, Point, Polygon  # noqa: E402

BODY = Body(4.7, 1.85, 1.0)
L = 2.7
LAW = PolarBicycle(0.6, 1.4, 1.0, 2.0, L)


def _truth(scene, x, y, theta) -> float:
    """Signed distance of BODY at a rear-axle pose to the scene, by shapely: the distance
    when apart; minus the penetration depth when overlapping (a rectangle: the distance
    from the origin to the boundary of the Minkowski difference; the curb: the farthest
    point of the overlap from the curb line)."""
    body = BODY.corners(x, y, theta)
    pb = Polygon(body)
    best = math.inf
    for ob in scene.obstacles:
        oc = rectangle_corners(*ob.as_tuple())
        po = Polygon(oc)
        if pb.intersects(po):
            diff = MultiPoint([tuple(q - p) for p in body for q in oc]).convex_hull
            d = -diff.exterior.distance(Point(0.0, 0.0))
        else:
            d = pb.distance(po)
        best = min(best, d)
    c = scene.curb
    if c is None:
        return best
    u = np.array([math.cos(c.psi), math.sin(c.psi)])
    n = np.array([-u[1], u[0]])
    p = np.array([c.x, c.y])
    solid = Polygon([p - 100 * u, p + 100 * u, p + 100 * u - 100 * n, p - 100 * u - 100 * n])
    if pb.intersects(solid):
        line = shapely.geometry.LineString([p - 100 * u, p + 100 * u])
        inter = pb.intersection(solid)
        d = -max(line.distance(Point(q)) for q in inter.exterior.coords)
    else:
        d = pb.distance(solid)
    return min(best, d)


def _cases():
    """Starts beside the front car of a 1.5 L slot (the paper's law on three loops), and
    one far from a lone obstacle (no contact)."""
    slot = Slot(1.5 * BODY.length, 0.25)
    beside = dict(body=BODY, slot=slot, horizon=1.0, dt=0.02)
    nominal = Plant(L, steer_limit=math.radians(35.0), steer_rate_limit=math.radians(25.0),
                    accel_limit=2.0)
    return [
        Case(6.5, 2.3, 0.0, 0.0, LAW, **beside),  # the normalized loop
        Case(6.5, 2.3, 0.0, 0.0, LAW, plant=Plant(2.8), **beside),  # continuous Cartesian
        Case(6.5, 2.0, 0.0, 0.0, LAW, plant=nominal, sensing=Sensing(0.02), **beside),
        Case(0.0, 1.0, 0.0, 0.0, LAW, horizon=1.0, dt=0.02, body=BODY,
             obstacles=(Rectangle(0.0, 8.0, 0.3, 4.7, 1.85),)),
        Case(0.0, 1.0, 0.0, 0.0, LAW, horizon=1.0, dt=0.02),  # no scene
    ]


@pytest.fixture(scope="module")
def both():
    """The chunk of :func:`_cases` in each engine: cases, result, summary, finite."""
    cases = _cases()
    out = {}
    for engine in ("numba", "scipy"):
        result = simulate_chunk(cases, engine)
        out[engine] = (cases, result, *summarize_chunk(result, cases, engine))
    return out


@pytest.fixture(params=["numba", "scipy"])
def run(request, both):
    return both[request.param]


def test_min_clearance_agrees_with_shapely_at_the_output_samples(run):
    cases, result, summary, finite = run
    assert all(s == "ok" for s in result.status) and finite.all()
    for i, case in enumerate(cases[:4]):
        n = int(result.n_valid[i])
        truth = min(_truth(case.scene, result.columns["x"][i, j], result.columns["y"][i, j],
                           result.columns["theta"][i, j]) for j in range(n))
        got = summary["min_clearance"][i]
        assert got <= truth + 1e-6, (i, got, truth)
        assert got >= truth - CONTACT_TRAVEL, (i, got, truth)
    assert math.isnan(summary["min_clearance"][4]) and math.isnan(summary["t_contact"][4])


def test_collided_exactly_where_min_clearance_is_negative_and_the_case_stops(run):
    cases, result, summary, _ = run
    outcomes = [OUTCOMES[int(o)] for o in summary["outcome"]]
    for i in range(len(cases)):
        c = summary["min_clearance"][i]
        assert (outcomes[i] == "collided") == (c < 0), (i, outcomes[i], c)
    assert outcomes[:3] == ["collided"] * 3  # the law knows nothing of the cars
    assert outcomes[3] != "collided" and summary["min_clearance"][3] > 3.0
    for i in range(3):
        t_c, t_end = summary["t_contact"][i], summary["t_end"][i]
        # stopped at the first output sample at or after the contact
        assert t_c <= t_end < t_c + cases[i].dt + 1e-12
        assert np.isnan(result.columns["x"][i, int(result.n_valid[i]):]).all()
        assert math.isnan(summary["t_park"][i])
    assert outcomes[4] == "not_parked" and result.n_valid[4] == cases[4].n_samples


def test_both_engines_find_the_same_contact(both):
    got = {engine: both[engine][2] for engine in both}
    for name in ("t_contact", "t_end"):
        np.testing.assert_allclose(got["numba"][name], got["scipy"][name], atol=1e-6)
    np.testing.assert_allclose(got["numba"]["min_clearance"], got["scipy"]["min_clearance"],
                               atol=1e-5)


def test_travel_bound_and_clearance_of_a_straight_drive_by_hand():
    """The body driving straight at 2 m/s towards a wall 1 m ahead of its front bumper:
    the clearance falls by 2 cm per 10 ms sample, the travel bound is h v."""
    t = np.arange(101) * 0.01
    x = 2.0 * t
    zeros = np.zeros_like(t)
    wall = Rectangle(BODY.front + 1.0 + 0.5, 0.0, 0.0, 1.0, 10.0)
    from bikepark.plant.scene import Scene

    data = Scene((wall,)).to_array()
    clearance, travel = np.empty(101), np.empty(101)
    worst = clearance_samples(t, 101, x, zeros, zeros, zeros + 2.0, zeros, zeros, L, data,
                              BODY.length, BODY.width, BODY.rear_overhang, clearance, travel)
    np.testing.assert_allclose(clearance, 1.0 - x, atol=1e-12)
    np.testing.assert_allclose(travel[1:], 0.02, rtol=1e-12)
    assert worst == pytest.approx(0.02)
    # contact between samples 50 (0.0) and 51 (-0.02): touching at 0.5 s exactly is not
    # below 0, so the first sample below is 51 and the interpolation gives 0.5 s
    n_out, least, t_contact = contact_summary(t, clearance, 101, 2)
    assert t_contact == pytest.approx(0.5, abs=1e-12)
    assert n_out == 27  # output samples every 2: the first at or after sample 51 is 52
    assert least == pytest.approx(1.0 - x[52])


def test_a_scene_without_a_body_is_one_line_and_exit_2(tmp_path):
    spec = tmp_path / "s.yaml"
    spec.write_text("""\
name: s
wheelbase: 2.7
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 1.0
dt: 0.1
scene:
  slot: {length: 7.5, curb_gap: 0.25}
cases:
  a:
    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: {x: 6.0, y: 2.2, theta: 0.0, v: 0.0}
""")
    out = CliRunner().invoke(main, ["run", str(spec), "--out", str(tmp_path / "r")])
    assert out.exit_code == 2
    lines = [ln for ln in out.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "scene" in lines[0] and "plant.body" in lines[0]
    assert str(spec) in lines[0]
    assert not (tmp_path / "r").exists()


SPEC = """\
name: s
wheelbase: 2.7
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 1.0
dt: 0.1
plant:
  wheelbase: 2.7
  body: {length: 4.7, width: 1.85, rear_overhang: [0.9, 1.0]}
scene:
  slot: {length: {linspace: [7.0, 8.0, 3]}, curb_gap: 0.25}
  obstacles:
    - {x: 12.0, y: [3.0, 4.0], theta: {degrees: 10}, length: 4.7, width: 1.85}
cases:
  a:
    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: {x: 6.0, y: 2.2, theta: 0.0, v: 0.0}
  b:
    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: {x: 6.0, y: 2.2, theta: 0.0, v: 0.0}
    plant: {wheelbase: 2.7}
    scene: null
"""


def test_body_and_scene_keys_sweep_and_enter_the_case_and_its_id():
    spec = loads_spec(SPEC)
    a, b = spec.groups
    assert len(a) == 2 * 3 * 2 and len(b) == 1
    cases = [spec.case_at(k) for k in range(len(a))]
    assert {c.case.body.rear_overhang for c in cases} == {0.9, 1.0}
    assert {c.case.slot.length for c in cases} == {7.0, 7.5, 8.0}
    assert {c.case.obstacles[0].y for c in cases} == {3.0, 4.0}
    assert cases[0].case.obstacles[0].theta == pytest.approx(math.radians(10.0))
    assert len({c.case_id for c in cases}) == len(cases)
    last = spec.case_at(len(a)).case
    assert last.body is None and last.scene is None


@pytest.mark.parametrize("change, words", [
    (("  body: {length: 4.7, width: 1.85, rear_overhang: [0.9, 1.0]}",
      "  body: {length: 4.7, widht: 1.85, rear_overhang: 1.0}"), "did you mean 'width'"),
    (("  body: {length: 4.7, width: 1.85, rear_overhang: [0.9, 1.0]}",
      "  body: {length: 4.7, width: 1.85, rear_overhang: 4.7}"), "rear_overhang"),
    (("curb_gap: 0.25", "curb_gap: -0.1"), "scene.slot.curb_gap"),
    (("  obstacles:", "  obstacle:"), "did you mean 'obstacles'"),
    (("length: 4.7, width: 1.85}\ncases", "length: 4.7}\ncases"),
     "scene.obstacles[0].width"),
])
def test_bad_body_and_scene_keys_are_one_line(change, words):
    with pytest.raises(SpecError) as info:
        loads_spec(SPEC.replace(*change))
    assert words in str(info.value) and "\n" not in str(info.value)


class _Planned(Exception):
    pass


def test_optimal_plans_in_the_case_scene_and_reeds_shepp_does_not(monkeypatch):
    """The case's scene and body reach the optimal planner (and its keywords), never the
    scene-blind reeds_shepp planner."""
    from bikepark.controllers import CONTROLLERS
    from bikepark.planning import optimal as op
    from bikepark.sim.case import controller_parameters

    seen = {}

    def fake(start, target, **kw):
        seen.update(kw, start=start, target=target)
        raise _Planned

    monkeypatch.setattr(op, "plan_optimal", fake)
    car = Plant(L, steer_limit=math.radians(35.0), accel_limit=2.0)
    slot = Slot(1.6 * BODY.length, 0.25)
    case = Case(11.3, 3.1, 0.0, 0.0, CONTROLLERS["optimal"].make(wheelbase=L), plant=car,
                body=BODY, slot=slot, horizon=1.0, dt=0.02)
    with pytest.raises(_Planned):
        controller_parameters(case)
    assert seen["scene"] == case.scene and seen["body"] == BODY
    assert len(seen["scene"].obstacles) == 2 and seen["scene"].curb is not None
    blind = Case(11.3, 3.1, 0.0, 0.0, CONTROLLERS["reeds_shepp"].make(wheelbase=L),
                 plant=car, body=BODY, slot=slot, horizon=1.0, dt=0.02)
    p, _ = controller_parameters(blind)  # no scene keyword: it plans the empty plane
    assert np.isfinite(p).all()


# ---------------------------------------------------------------------------
# The report and the clip of a run with a scene
# ---------------------------------------------------------------------------

REPORT_SPEC = """\
name: slotty
wheelbase: 2.7
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 1.0
dt: 0.02
plant:
  body: {length: 4.7, width: 1.85, rear_overhang: 1.0}
  steer_limit: {degrees: 35}
scene:
  slot: {length: [7.05, 9.4], curb_gap: 0.25}
cases:
  law:
    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: {x: 6.5, y: 2.3, theta: 0.0, v: 0.0}
  law-parked:
    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: {x: 0.0, y: 0.0, theta: 0.0, v: 0.0}
"""


@pytest.fixture(scope="module")
def scene_run(tmp_path_factory):
    from bikepark.iotools.rundir import open_run

    root = tmp_path_factory.mktemp("scene")
    spec = root / "slotty.yaml"
    spec.write_text(REPORT_SPEC)
    out = CliRunner().invoke(main, ["run", str(spec), "--out", str(root / "run"),
                                    "--workers", "1", "-q"])
    assert out.exit_code == 0, out.output
    return open_run(root / "run")


def test_scene_pages_draw_the_scene_the_footprints_and_the_contact(scene_run):
    from bikepark.plotting import scene as S
    from bikepark.plotting.data import scene_cases, shortest_slots
    from bikepark.report.pages import build_figures

    cases = scene_run.cases
    assert set(cases["outcome"]) == {"collided", "parked"}
    pages = dict(build_figures(scene_run)[0])
    assert {"slot_table", "scene_trajectories", "run_clearance"} <= set(pages)
    ids = scene_cases(cases)
    gids = {a.get_gid() for ax in pages["scene_trajectories"].axes
            for a in [*ax.patches, *ax.lines] if a.get_gid()}
    collided = cases.loc[cases["outcome"] == "collided", "case_id"]
    assert any(f"contact:{cid}" in gids for cid in collided)
    assert {f"contact:{cid}" for cid in ids} & gids == {f"contact:{cid}" for cid in ids
                                                      if cid in set(collided)}
    assert any(g.startswith("footprint:") for g in gids)
    assert any(g.endswith(":curb") for g in gids)
    for ax in pages["scene_trajectories"].axes[:len(ids)]:  # each panel: its two cars
        assert sum(str(p.get_gid()).startswith("scene:obstacle:") for p in ax.patches) == 2
    # the clearance page: one line per drawn case, from the stored samples
    lines = {ln.get_gid(): ln for ln in pages["run_clearance"].axes[0].lines if ln.get_gid()}
    assert {f"clearance:{cid}" for cid in ids} == set(lines)
    for cid in ids:
        row = cases.set_index("case_id").loc[cid]
        assert lines[f"clearance:{cid}"].get_ydata().min() >= row["min_clearance"] - 1e-9
    # only the parked starts park: in both slots, the shortest 1.5 car lengths, 0 cusps
    (best,) = shortest_slots(cases)
    assert best["slot"] == pytest.approx(1.5) and best["cusps"] == 0 and best["parked"] == 2
    assert best["collided"] == 2
    assert S.plot_clearance(cases.iloc[:0], {}).axes  # an empty page still draws


def test_slot_table_gives_the_shortest_parked_slot_and_blackburn():
    """By hand on a made-up cases table: the shortest slot with outcome parked, its start
    and cusps; Blackburn's minimum at the plants' steering limit with its radius."""
    import pandas as pd

    from bikepark.planning.parking import one_move_min_slot
    from bikepark.report.tables import one_move_text, slot_table

    rows = []
    for factor, outcome, cusps in ((1.2, "collided", 0), (1.4, "parked", 3),
                                   (1.6, "parked", 1), (1.3, "not_parked", 2)):
        rows.append({"case_id": f"c{factor}", "group": "g", "controller": "optimal",
                     "status": "ok", "outcome": outcome, "cusps": cusps, "x0": 8.0,
                     "y0": 3.1, "body_length": 4.7, "body_width": 1.85,
                     "body_rear_overhang": 1.0, "scene_slot_length": factor * 4.7,
                     "scene_slot_curb_gap": 0.25, "target_x": 0.0, "target_y": 0.0,
                     "target_theta": 0.0, "plant_wheelbase": 2.7, "wheelbase": 2.7,
                     "plant_steer_limit": math.radians(35.0)})
    table = slot_table(pd.DataFrame(rows))
    assert table.loc[0, "shortest slot [L]"] == "1.40" and table.loc[0, "cusps"] == "3"
    assert table.loc[0, "collided"] == "1" and table.loc[0, "parked"] == "2"
    text = one_move_text(pd.DataFrame(rows))
    slot = one_move_min_slot(BODY, L, math.radians(35.0))
    assert f"{slot:.3g} m" in text and f"{L / math.tan(math.radians(35.0)):.3g} m" in text
    assert "Blackburn" in text


def test_animation_draws_the_scene_and_flags_the_contact(scene_run):
    from bikepark.plotting.animation import animate_cases
    from bikepark.report.reduce import scan_trajectories

    cases = scene_run.cases
    hit = cases[cases["outcome"] == "collided"].iloc[:1]
    traj = scan_trajectories(scene_run, keep_ids=list(hit["case_id"])).kept
    anim = animate_cases(hit, traj, fps=4.0, size=(320, 200))
    cid = hit["case_id"].iloc[0]
    artists = {a.get_gid(): a for ax in anim.fig.axes for a in [*ax.lines, *ax.patches]
               if a.get_gid()}
    assert f"contact:{cid}" in artists and f"scene:{cid}:curb" in artists
    anim.draw_frame(0)
    assert not artists[f"contact:{cid}"].get_visible()
    anim.draw_frame(len(anim.times) - 1)
    assert artists[f"contact:{cid}"].get_visible()


def test_the_paper_figure_of_a_small_run_draws_its_scenes(scene_run):
    from bikepark.plotting.figures import plot_trajectories
    from bikepark.report.reduce import scan_trajectories

    cases = scene_run.cases
    traj = scan_trajectories(scene_run, keep_ids=list(cases["case_id"])).kept
    fig = plot_trajectories(cases, traj)
    main_ax, strips = fig.axes[0], fig.axes[1:]
    assert any(str(p.get_gid()).startswith("scene0:obstacle") for p in main_ax.patches)
    for strip, row in zip(strips, cases.itertuples(), strict=True):
        gids = {str(a.get_gid()) for a in [*strip.lines, *strip.patches]}
        assert f"scene:{row.case_id}:curb" in gids
        assert (f"contact:{row.case_id}" in gids) == (row.outcome == "collided")


def test_checks_are_refined_until_no_body_point_travels_more_than_1_cm_between_two():
    """The paper's law on the ideal plant steers near 90 degrees at once: the first
    refined grid is too coarse and is refined. Every scan's travel bound holds for the
    corners' actual displacement between its samples, and the last one is within 1 cm."""
    from bikepark.sim.contact import simulate_with_contact
    from bikepark.sim.engines.numba.engine import simulate_chunk_numba

    scans = []

    def spy(t, n, x, y, theta, v, accel, steer, *rest):
        worst = clearance_samples(t, n, x, y, theta, v, accel, steer, *rest)
        scans.append((n, x[:n].copy(), y[:n].copy(), theta[:n].copy(), rest[-1][:n].copy()))
        return worst

    case = _cases()[0]
    result = simulate_with_contact(lambda cs, ks: simulate_chunk_numba(cs, keys=ks), [case],
                                   None, spy)
    assert result.collided[0] and len(scans) >= 2
    for n, x, y, th, travel in scans:
        corners = np.array([BODY.corners(x[j], y[j], th[j]) for j in range(n)])
        moved = np.linalg.norm(np.diff(corners, axis=0), axis=2).max(axis=1)
        assert (moved <= travel[1:] * (1 + 1e-9) + 1e-12).all()
    assert scans[-1][4].max() <= CONTACT_TRAVEL
