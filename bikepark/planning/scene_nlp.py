"""The scene part of the optimal control problem: the body keeps a margin from a scene's
obstacles and curb at every check point.

A separating line per check point and obstacle (eq. ocp_separation), the body's corners
on the road side of the curb (eq. ocp_curb), the margin grown by the travel bound of a
sub-step (eq. ocp_travel): :func:`separation_rows` writes these constraints into the NLP
of :mod:`.transcription`, :class:`SceneWorld` carries the scene in the target frame (its
parameters and the separators' start from a guess), and :func:`parking_guess` is the
multi-move warm start into the slot (:mod:`.parking`, eq. park_unpark;
``docs/optimal.md``, "parking in a scene").
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ParameterError, check_finite
from .limits import Limits
from .warm_start import Segment, path_guess

#: Clearance the plan keeps from a scene's obstacles and curb at its check points [m]
#: (eq. ocp_separation), and the factor on it of the warm start's moves (eq. park_unpark).
MARGIN = 0.05
GUESS_MARGIN = 1.0
#: IPOPT iterations of a scene-blind warm start in a scene (where the multi-move search
#: finds no way out of the slot): it starts across the obstacles and, in the slots
#: studied, did not converge in 3000 iterations either.
FALLBACK_MAX_ITER = 300
#: The factor c of the travel term of the margin (eq. ocp_travel), and the smoothing
#: [m/s and -] of |v| and |tan phi| in it.
TRAVEL_FACTOR = 1.0
TRAVEL_SMOOTHING = 1e-2
#: Parameters of the NLP before the obstacles' corners in a scene: L, the energy
#: weight, the jerk bound, the body (length, width, rear overhang) and the margin.
SCENE_PARAMETERS = 7


def parameter_count(n_obstacles: int, curb: bool) -> int:
    """Length of the NLP's parameter vector in a scene of ``n_obstacles`` and a curb."""
    return SCENE_PARAMETERS + 8 * n_obstacles + (3 if curb else 0)


def separation_rows(ca, points, p, h_point, S, n_obstacles: int, curb: bool) -> list:
    """The rows ``>= 0`` of eq. ocp_separation and ocp_curb at the check ``points``.

    Parameters
    ----------
    ca : module
        CasADi.
    points : list of casadi.SX
        The states ``(x, y, theta, v, phi)`` at the check points.
    p : casadi.SX
        The NLP's parameters (:func:`parameter_count`; ``p[0]`` the wheelbase L [m]).
    h_point : casadi.SX
        The time between check points, a sub-step [s] (eq. ocp_travel).
    S : casadi.SX
        The separators ``(psi, c)`` per check point and obstacle, check point-major.
    n_obstacles : int
        Obstacles of the scene.
    curb : bool
        Whether the scene has a curb.
    """
    wheelbase = p[0]
    length, width, rear, margin0 = p[3], p[4], p[5], p[6]
    offsets = [(length - rear, width / 2), (-rear, width / 2), (-rear, -width / 2),
               (length - rear, -width / 2)]
    radius = ca.sqrt(ca.fmax(rear, length - rear) ** 2 + width ** 2 / 4)
    eps = TRAVEL_SMOOTHING
    rows = []
    for j, zj in enumerate(points):
        # eq. ocp_travel: the margin grows by the travel bound of a sub-step
        speed = ca.sqrt(zj[3] ** 2 + eps ** 2)
        turn = ca.sqrt(ca.tan(zj[4]) ** 2 + eps ** 2) / wheelbase
        margin = margin0 + TRAVEL_FACTOR * h_point * speed * (1 + radius * turn)
        c, s = ca.cos(zj[2]), ca.sin(zj[2])
        corners = [(zj[0] + c * ox - s * oy, zj[1] + s * ox + c * oy) for ox, oy in offsets]
        for m in range(n_obstacles):
            psi = S[2 * (j * n_obstacles + m)]
            off = S[2 * (j * n_obstacles + m) + 1]
            nx, ny = ca.cos(psi), ca.sin(psi)
            rows += [nx * bx + ny * by - off - margin / 2 for bx, by in corners]
            base = SCENE_PARAMETERS + 8 * m
            rows += [off - nx * p[base + 2 * i] - ny * p[base + 2 * i + 1] - margin / 2
                     for i in range(4)]
        if curb:                                                        # eq. ocp_curb
            base = SCENE_PARAMETERS + 8 * n_obstacles
            rows += [p[base] * bx + p[base + 1] * by - p[base + 2] - margin
                     for bx, by in corners]
    return rows


class SceneWorld:
    """The scene in the target frame for the NLP (eq. ocp_separation, ocp_curb): the
    body, the margin, the obstacles' corners and the curb's normal and offset."""

    def __init__(self, scene, body, margin: float):
        from ..plant.geometry import rectangle_corners

        self.body = body
        self.margin = margin
        self.scene = scene
        self.obstacles = scene.obstacles
        self.curb = scene.curb
        self.corners = [rectangle_corners(*ob.as_tuple()) for ob in self.obstacles]

    def parameters(self) -> list[float]:
        b = self.body
        out = [b.length, b.width, b.rear_overhang, self.margin]
        for corners in self.corners:
            out += [float(v) for v in corners.ravel()]
        if self.curb is not None:
            nx, ny = -math.sin(self.curb.psi), math.cos(self.curb.psi)
            out += [nx, ny, nx * self.curb.x + ny * self.curb.y]
        return out

    def separators(self, guess, substeps: int) -> np.ndarray:
        """``(psi, c)`` per check point and obstacle: the separating axis of the guess's
        body and the obstacle (eq. geo_sat), its line midway between their projections."""
        from ..plant.geometry import separating_axis

        X = guess[1]
        n = len(X) - 1
        t_nodes = np.linspace(0.0, 1.0, n + 1)
        t_points = (np.arange(n * substeps) + 1.0) / (n * substeps)
        Xp = np.stack([np.interp(t_points, t_nodes, X[:, i]) for i in range(3)], axis=1)
        out = np.zeros((len(Xp), len(self.obstacles), 2))
        for j, (x, y, th) in enumerate(Xp):
            body = self.body.rectangle(x, y, th)
            mine = self.body.corners(x, y, th)
            for m, ob in enumerate(self.obstacles):
                ux, uy, _ = separating_axis(*body, *ob.as_tuple())
                u = np.array([ux, uy])
                out[j, m] = (math.atan2(uy, ux),
                             0.5 * (np.max(self.corners[m] @ u) + np.min(mine @ u)))
        return out.ravel()


def check_scene(scene, body, margin):
    """``scene`` (None for an empty one), after checking ``body`` and ``margin``."""
    from ..plant.body import Body
    from ..plant.scene import Scene

    if scene is None:
        return None
    if not isinstance(scene, Scene):
        raise ParameterError("scene", scene, "a bikepark.plant.scene.Scene or None")
    if not isinstance(body, Body):
        raise ParameterError("body", body, "a bikepark.plant.body.Body (a scene needs one)")
    margin = check_finite("margin", margin)
    if not margin >= 0:
        raise ParameterError("margin", margin, "margin >= 0")
    return None if scene.empty else scene


def scene_world(scene, target, body, margin) -> SceneWorld:
    """The scene in the target frame for the NLP; a target whose parked body touches the
    scene is one :class:`~bikepark.errors.ParameterError`. A target nearer the scene than
    the margin keeps half its own clearance."""
    local = scene.in_frame(target)
    parked_clearance = local.clearance(body, 0.0, 0.0, 0.0)
    if not parked_clearance > 0:
        raise ParameterError("scene", f"clearance {parked_clearance:.3g} m at the target",
                             "the body parked at the target clear of the scene")
    return SceneWorld(local, body, min(float(margin), 0.5 * parked_clearance))


def parking_guess(z0, n, limits: Limits, world: SceneWorld):
    """The multi-move warm start into the slot (eq. park_unpark) from where a moving start
    stops (:func:`~.warm_start.path_guess`); None where no way out of the slot is found. Its moves
    keep :data:`GUESS_MARGIN` times the plan's margin."""
    from .parking import parking_path

    def path(stop):
        segments = parking_path(stop, world.scene, world.body, limits.turning_radius,
                                GUESS_MARGIN * world.margin)
        return None if segments is None else [Segment(*seg) for seg in segments]

    return path_guess(z0, n, limits, path)
