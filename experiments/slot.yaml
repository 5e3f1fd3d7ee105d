# A real parallel-parking slot (docs/controllers.md, "the car's body and the scene"): two
# parked cars of our body's size (4.7 x 1.85 m, rear overhang 1.0 m) with a gap of 1.1 to
# 2.0 car lengths between their bumpers, a curb 0.25 m beyond the parked car's right side,
# the target the middle of the slot. The starts are beside the front car, at rest, parallel
# to the slot, our side 1.25 m from the parked cars' side (y0 = 3.1 m): the rear axle at
# x0 = 8 m (beside the front car in every slot) and 10 m (beside it in the long slots,
# ahead of it in the short ones).
# Controllers: the paper's law (forward gains, L = 2.7 m) on the ideal plant and on the
# nominal car (|phi| <= 35 deg, |dphi/dt| <= 25 deg/s, |a| <= 2 m/s^2, Ts = 0.02 s, as in
# experiments/realism.yaml); reeds_shepp (scene-blind) and optimal (plans in the scene) on
# the nominal car. The paper's law and aicardi know nothing of obstacles; reeds_shepp
# plans the shortest path of the empty plane. The report gives per controller the shortest
# slot in which it parks without contact and its cusps, beside Blackburn's one-move
# minimum (make slot).
name: slot
description: "Parallel parking into a slot of 1.1-2.0 car lengths from beside the front car: the paper's law (ideal plant, nominal car), reeds_shepp and optimal (nominal car)"
wheelbase: 2.7                      # L [m], the controllers' and the plants'
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 40.0                       # T [s]
dt: 0.02                            # output step [s]
park_tolerance: {rho: 0.1, theta: {degrees: 2}, v: 0.05}
scene:
  slot: {length: {linspace: [5.17, 9.4, 10]}, curb_gap: 0.25}   # 1.1, 1.2, ..., 2.0 x 4.7 m
options: {chunk_size: 10}
cases:
  paper.ideal:
    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    plant: {body: &body {length: 4.7, width: 1.85, rear_overhang: 1.0}}
    initial: &starts {x: [8.0, 10.0], y: 3.1, theta: 0.0, v: 0.0}
  paper.car:
    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    plant: &car {steer_limit: {degrees: 35}, steer_rate_limit: {degrees: 25}, accel_limit: 2.0,
                 body: *body}
    sensing: &sampled {sample_time: 0.02}
    initial: *starts
  reeds_shepp.car:
    controller: {type: reeds_shepp}
    plant: *car
    sensing: *sampled
    initial: *starts
  optimal.car:
    controller: {type: optimal}
    plant: *car
    sensing: *sampled
    initial: *starts
