"""The on-line reproduction loop of the paper's Table I, with injected perturbations.

Every control period ``dt``:

1. read the target pose (it may have jumped or be moving);
2. forward kinematics, and the end-effector pose in the target's frame (Fig. 1);
3. both DS (Eq. 7): velocity and conditional covariance, in the DS's own state;
4. convert to world-frame twists: ``p_dot = p*_dot + w* x (p - p*) + R* x_dot`` and
   ``omega = w* + R* J_l(r) r_dot`` (``J_l`` the left Jacobian of SO(3); for the axis-angle
   state ``r_dot = phi_dot s + phi s_dot``), covariances mapped the same way; the weights
   of Eq. 9 are their inverses;
5. solve the IK (Eq. 9-10) for the joint velocity, fall back to zero velocity if it fails;
6. apply it (through an optional first-order motor lag) and integrate the joints.

On an arm a stall monitor watches the errors and the hand's net motion against the command;
at a stall (a joint on its stop, a singularity) the QP arm homes in joint space towards an IK
solution of the target, then follows the DS again (:mod:`dsmp.sim.recovery`,
``recovery="none"`` to turn it off).
Behind a motor lag the joint limits are checked at the position the lagged joints would come
to rest at (:func:`dsmp.control.ik.lagged_limit_theta`), so no lagged joint crosses them.
Every rollout ends with an outcome: converged, timeout, joint_stop, singular, stalled or
unreachable.

The loop runs until both errors are within tolerance after the last scheduled perturbation, or
until ``duration``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dsmp.control.ik import ACTIVE_SET, IkTask, clip_to_limits, lagged_limit_theta, make_ik
from dsmp.learn.coupling import OrientationCoupling, ProgressCoupling
from dsmp.policy import DynamicalSystem, Policy
from dsmp.rotations import (
    Array,
    quat_conjugate,
    quat_multiply,
    quat_normalize,
    quat_to_matrix,
    quat_to_rotvec,
    rotvec_to_quat,
    skew,
    so3_left_jacobian,
)
from dsmp.sim.kinematics import ArmKinematics, IdealEndEffector, displaced_pose

COVARIANCE_FLOOR = 1e-9  # added to every task covariance before inversion (units^2/s^2)
_IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
# The relative quaternion's sign is kept continuous (no jump of the rotation-vector state at
# the pi branch cut) until the angle exceeds pi + 0.2 rad; then the short rotation is taken
# again, so the DS never steers the long way round (a full extra turn the joints cannot make).
_BRANCH_HYSTERESIS = math.sin(0.1)  # -w threshold: angle > pi + 0.2 rad


@dataclass
class LoopOptions:
    dt: float = 0.002
    duration: float = 10.0
    ik: str = "qp"  # qp | clip | pinv
    coupling: str = "coupled"  # coupled | sequential
    qp_solver: str = "active-set"  # compiled exact solver; osqp; or qpsolvers:NAME
    motor_lag: float = 0.0  # s, first-order lag of the joints behind the command (0: none)
    position_tolerance: float = 2e-3  # m
    orientation_tolerance: float = math.radians(1.0)  # rad
    centering_weight: float = 1e-2
    centering: str = "nullspace"  # nullspace | paper (theta_0 - theta as in Eq. 9)
    sequential_switch: float = 0.01  # m: sequential coupling turns orientation on below this
    seed: int = 0  # sensor noise
    use_orientation: bool = True
    compiled: bool = True  # numba hot path (dsmp.sim.kernel); False: the NumPy reference
    recovery: str = "home"  # home | none: what an arm does at a stall (dsmp.sim.recovery)
    settle: float = 0.0  # s to run on after the first reach (after the last event)
    # compiled loop (arm, QP, active-set): stretches without events in one call; False: one
    # compiled call per step (the same rollout, slower: for tests and timing)
    stretches: bool = True
    # kinematic: the joints integrate the command (this module); mujoco: a simulated arm
    # tracks it (dsmp.sim.mujoco_sim, its settings in physics: a PhysicsSettings or None)
    simulator: str = "kinematic"
    physics: Any = None


@dataclass
class Rollout:
    """Everything recorded per step, plus the summary of the run."""

    time: list[float] = field(default_factory=list)
    q: list[Array] = field(default_factory=list)
    v: list[Array] = field(default_factory=list)
    ee_position: list[Array] = field(default_factory=list)
    ee_quaternion: list[Array] = field(default_factory=list)
    target_position: list[Array] = field(default_factory=list)
    target_quaternion: list[Array] = field(default_factory=list)
    rel_position: list[Array] = field(default_factory=list)
    rel_rotvec: list[Array] = field(default_factory=list)
    command: list[Array] = field(default_factory=list)  # desired [p_dot; omega], world
    qp_ok: list[bool] = field(default_factory=list)
    qp_time: list[float] = field(default_factory=list)
    violations: list[int] = field(default_factory=list)
    step_time: list[float] = field(default_factory=list)  # s, pose read to command (not saved;
    # only the steps run one by one: a compiled stretch is not timed step by step)
    wall_time: float = 0.0  # s, the loop over the steps (not saved; summary: per step)
    events: list[dict[str, Any]] = field(default_factory=list)
    converged_time: float | None = None
    outcome: str = "timeout"  # dsmp.sim.recovery.OUTCOMES
    outcome_detail: dict[str, Any] = field(default_factory=dict)
    stalls: list[dict[str, Any]] = field(default_factory=list)  # each stall, its cause, homing
    # a simulated arm's own arrays (dsmp.sim.mujoco_sim: the reference, torques, forces) and
    # its description; empty and None for the kinematic loop
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    simulator: dict[str, Any] | None = None

    def record(self, t: float, q: Array, v: Array, p: Array, quat: Array, tp: Array,
               tq: Array, rel_position: Array, rel_rotvec: Array, command: Array, ok: bool,
               solve_time: float, violations: int) -> None:
        """One step's row of every recorded array (the caller passes copies it may not
        change later)."""
        self.time.append(t)
        self.q.append(q)
        self.v.append(v)
        self.ee_position.append(p)
        self.ee_quaternion.append(quat)
        self.target_position.append(tp)
        self.target_quaternion.append(tq)
        self.rel_position.append(rel_position)
        self.rel_rotvec.append(rel_rotvec)
        self.command.append(command)
        self.qp_ok.append(ok)
        self.qp_time.append(solve_time)
        self.violations.append(violations)

    def arrays(self) -> dict[str, np.ndarray]:
        out = {}
        for name in ("time", "q", "v", "ee_position", "ee_quaternion", "target_position",
                     "target_quaternion", "rel_position", "rel_rotvec", "command", "qp_time"):
            out[name] = np.asarray(getattr(self, name), dtype=float)
        out["qp_ok"] = np.asarray(self.qp_ok, dtype=np.int8)
        out["violations"] = np.asarray(self.violations, dtype=np.int32)
        out.update(self.extra)
        return out


def _orientation_state(ds: DynamicalSystem, rotvec: Array) -> Array:
    if ds.representation == "rotvec":
        return rotvec
    phi = float(np.linalg.norm(rotvec))
    axis = rotvec / phi if phi > 1e-9 else ds.attractor[:3]
    return np.concatenate([axis, [phi]])


def _rotvec_rate(ds: DynamicalSystem, state: Array, rate: Array, cov: Array) -> tuple[Array, Array]:
    """``r_dot`` and its covariance from the DS's own state derivative."""
    if ds.representation == "rotvec":
        return rate, cov
    s, phi = state[:3], state[3]
    m = np.hstack([phi * np.eye(3), s[:, None]])  # d(phi s) = phi ds + s dphi
    return m @ rate, m @ cov @ m.T


def _weight(cov: Array) -> Array:
    """``W = (sym(cov) + (floor + kappa tr cov) I)^-1``, kappa = ``kernel.RELATIVE_FLOOR``."""
    from dsmp.sim.kernel import RELATIVE_FLOOR

    shift = COVARIANCE_FLOOR + RELATIVE_FLOOR * float(np.trace(cov))
    c = 0.5 * (cov + cov.T) + shift * np.eye(len(cov))
    return np.linalg.inv(c)


def task_reference(pos_ds: DynamicalSystem, ori_ds: DynamicalSystem | None, p: Array,
                   meas_p: Array, meas_q: Array, tp: Array, tq: Array, target_v: Array,
                   target_w: Array, prev_rel_q: Array, orientation_on: bool, sequential: bool,
                   switch: float,
                   coupling: OrientationCoupling | ProgressCoupling | None = None
                   ) -> tuple[Array, Array, Array, Array, Array, bool]:
    """Steps 2-4 of Table I in NumPy (the definition; :func:`dsmp.sim.kernel.task` is its
    compiled twin): ``(p_dot, omega, W_x, W_w, rel_q, orientation_on)``.  With ``coupling``
    the orientation follows the position (:mod:`dsmp.learn.coupling`,
    ``r_dot = J_d(x) x_dot - k (r - r_d(x))``) instead of ``ori_ds``."""
    rot_t = quat_to_matrix(tq)
    x = rot_t.T @ (meas_p - tp)  # Fig. 1: the end effector in the target's frame
    rel_q = quat_multiply(quat_conjugate(tq), meas_q)
    if float(rel_q @ prev_rel_q) < 0.0:  # keep the quaternion sign continuous ...
        rel_q = -rel_q
    if rel_q[0] < -_BRANCH_HYSTERESIS:  # ... but past pi + h, go back to the short way
        rel_q = -rel_q
    r = quat_to_rotvec(rel_q)
    x_dot, cov_x = pos_ds.task_velocity_and_covariance(x)
    p_dot = target_v + skew(target_w) @ (p - tp) + rot_t @ x_dot
    w_x = _weight(rot_t @ cov_x @ rot_t.T)
    omega = np.zeros(3)
    w_w = np.zeros((3, 3))
    if coupling is not None:
        r_dot, cov_r = coupling.rate(x, x_dot, r, cov_x)
        jl = rot_t @ so3_left_jacobian(r)
        omega = target_w + jl @ r_dot
        w_w = _weight(jl @ cov_r @ jl.T)
    elif ori_ds is not None:
        state = _orientation_state(ori_ds, r)
        rate, cov = ori_ds.velocity_and_covariance(state)
        r_dot, cov_r = _rotvec_rate(ori_ds, state, rate, cov)
        jl = rot_t @ so3_left_jacobian(r)
        if sequential and not orientation_on:
            orientation_on = float(np.linalg.norm(x)) < switch
        # the two-stage baseline holds the orientation while the hand travels
        omega = target_w + jl @ r_dot if orientation_on else target_w
        w_w = _weight(jl @ cov_r @ jl.T)
    return p_dot, omega, w_x, w_w, rel_q, orientation_on


class CompiledTask:
    """Steps 2-4 of Table I compiled (:func:`dsmp.sim.kernel.task`) for one policy: its DS
    packed once, then one call per control step.  ``ori_ds`` None: position only; with
    ``coupling`` the orientation follows the position instead of ``ori_ds``."""

    def __init__(self, pos_ds: DynamicalSystem, ori_ds: DynamicalSystem | None,
                 coupling: OrientationCoupling | ProgressCoupling | None) -> None:
        from dsmp.sim import kernel

        self._task = kernel.task
        self.pos = kernel.pack_ds(pos_ds)
        self.ori = kernel.pack_ds(None if coupling is not None else ori_ds)
        self.coup = kernel.pack_coupling(coupling)
        self.use_orientation = ori_ds is not None and coupling is None
        self.coupled = coupling is not None
        self.axis = (np.asarray(ori_ds.attractor[:3], float)
                     if ori_ds is not None and ori_ds.representation == "axis-angle"
                     else np.zeros(3))

    def __call__(self, p: Array, meas_p: Array, meas_q: Array, tp: Array, tq: Array,
                 target_v: Array, target_w: Array, prev_rel_q: Array, orientation_on: bool,
                 sequential: bool, switch: float
                 ) -> tuple[Array, Array, Array, Array, Array, bool]:
        """``(p_dot, omega, W_x, W_w, rel_q, orientation_on)`` as :func:`task_reference`."""
        return self._task(p, meas_p, meas_q, tp, tq, target_v, target_w, prev_rel_q,
                          *self.pos, *self.ori, self.use_orientation, orientation_on,
                          sequential, switch, _BRANCH_HYSTERESIS, COVARIANCE_FLOOR, self.axis,
                          *self.coup, self.coupled)


@dataclass
class _State:
    """What the steps read and change: the arm, the target, and the loop's memory (the sign
    of the relative quaternion, whether the sequential baseline's orientation is on)."""

    q: Array
    v_applied: Array
    tp: Array
    tq: Array
    prev_rel_q: Array
    orientation_on: bool


@dataclass
class _Inputs:
    """What the scenario sets at one step: the target's motion, a hold, sensor noise, and
    whether an event fired now."""

    target_v: Array
    target_w: Array
    holding: bool = False
    fired_now: bool = False
    noise_p: float = 0.0
    noise_r: float = 0.0


@dataclass
class _Loop:
    """The pieces of one rollout's loop, built once by :func:`run`."""

    kin: ArmKinematics | IdealEndEffector
    options: LoopOptions
    pos_ds: DynamicalSystem | None
    ori_ds: DynamicalSystem | None
    coupling: OrientationCoupling | None
    ik: Any  # dsmp.control.ik solver, None on the ideal end effector
    compiled_task: CompiledTask | None
    recovery: Any  # dsmp.sim.recovery.Recovery, None on the ideal end effector
    fast: Any  # dsmp.sim.fast_loop.FastLoop, None where the step is not compiled whole
    clock: Any  # dsmp.sim.scenario.EventClock, None without a scenario
    rng: np.random.Generator
    last_event_end: float
    relative: Any  # (p, quat, tp, tq) -> the end effector in the target's frame
    fired: set[int] = field(default_factory=set)


def run(policy: Policy, kin: ArmKinematics | IdealEndEffector, q0: Array,
        target_position: Array, target_quaternion: Array, options: LoopOptions,
        scenario: Any = None) -> Rollout:
    """Reproduce the task from ``q0`` towards the target, applying ``scenario``'s events.

    Each step is taken one of three ways, the same step: on an arm with the QP and the
    active-set solver (the defaults), and on the ideal end effector, a stretch of steps
    without events, noise or homing in one compiled call (:func:`_compiled_stretch`), any
    other step in one compiled call (:func:`_compiled_step`); elsewhere the NumPy/OSQP step
    (:func:`_reference_step`).  :func:`_advance` applies the command and records the step.
    The kinematic simulator (:mod:`dsmp.sim.simulators` chooses between it and MuJoCo)."""
    loop = _loop(policy, kin, options, scenario)
    state = _State(np.array(q0, float), np.zeros(kin.nv), np.array(target_position, float),
                   quat_normalize(target_quaternion), _IDENTITY.copy(),
                   options.coupling == "coupled")
    out = Rollout()
    steps = round(options.duration / options.dt)
    step = 0
    started_run = time.perf_counter()  # the steps only (the kernels are loaded by now)
    while step <= steps:
        started = time.perf_counter()
        t = step * options.dt
        inputs = _scenario_inputs(loop, state, t, out)
        if loop.fast is not None and options.stretches and not (
                inputs.fired_now or inputs.noise_p or inputs.noise_r) and (
                loop.recovery is None or loop.recovery.homing is None):
            change = loop.clock.next_change() if loop.clock is not None else math.inf
            n = loop.fast.stretch(step, steps, change)
            if n >= 2:  # a stretch with the events fixed: one compiled call
                done, finished = _compiled_stretch(loop, state, inputs, step, n, steps, out)
                step += done
                if finished:
                    break
                continue
        noise = None
        if inputs.noise_p or inputs.noise_r:
            noise = (inputs.noise_p * loop.rng.normal(size=3),
                     inputs.noise_r * loop.rng.normal(size=3))
        homing = None if loop.recovery is None else loop.recovery.command(state.q)
        take = _compiled_step if loop.fast is not None else _reference_step
        taken = take(loop, state, inputs, noise, homing, out.converged_time)
        if _advance(loop, state, inputs, taken, t, step < steps, started, out):
            break
        step += 1
    out.wall_time = time.perf_counter() - started_run
    converged = out.converged_time is not None
    if loop.recovery is not None:
        out.outcome, out.outcome_detail = loop.recovery.outcome(converged, out.q[-1],
                                                                (state.tp, state.tq))
        out.stalls = loop.recovery.events
    else:
        out.outcome = "converged" if converged else "timeout"
    return out


def _loop(policy: Policy, kin: ArmKinematics | IdealEndEffector, options: LoopOptions,
          scenario: Any) -> _Loop:
    """The IK, the compiled task and loop, the stall monitor and the event clock of a run."""
    pos_ds = policy.position
    ori_ds = policy.orientation if options.use_orientation else None
    # orientation in step with position; the sequential baseline keeps the paper's DS
    coupling = (policy.coupling if ori_ds is not None and pos_ds is not None
                and options.coupling != "sequential" else None)
    ideal = isinstance(kin, IdealEndEffector)
    ik = None if ideal else make_ik(options.ik, kin.joints, options.dt, options.qp_solver,
                                    options.centering_weight, options.centering,
                                    options.compiled)
    compiled_task = CompiledTask(pos_ds, ori_ds, coupling) if options.compiled else None
    recovery = None
    if not ideal:  # stalls are watched on every arm; homing is the QP's (baselines stay pure)
        from dsmp.sim.recovery import Recovery

        recovery = Recovery(kin, options.dt, options.position_tolerance,
                            options.orientation_tolerance, ori_ds is not None,
                            options.recovery if options.ik == "qp" else "none", options.seed)
    last_event_end, clock = 0.0, None
    if scenario is not None:
        from dsmp.sim.scenario import EventClock

        last_event_end = scenario.end_time
        clock = EventClock(scenario)  # the events starting at each step, and those active
    fast = None
    if options.compiled and (ideal or (options.ik == "qp" and options.qp_solver == ACTIVE_SET)):
        from dsmp.sim.fast_loop import FastLoop

        fast = FastLoop(kin, compiled_task, ik, options, _BRANCH_HYSTERESIS, COVARIANCE_FLOOR,
                        last_event_end, None if recovery is None else recovery.monitor,
                        options.coupling == "sequential")
    relative = relative_pose
    if options.compiled:
        from dsmp.sim import kernel

        relative = kernel.relative_pose
    return _Loop(kin, options, pos_ds, ori_ds, coupling, ik, compiled_task, recovery, fast,
                 clock, np.random.default_rng(options.seed), last_event_end, relative)


def _scenario_inputs(loop: _Loop, state: _State, t: float, out: Rollout) -> _Inputs:
    """Fire the events starting at ``t`` (each once: pushes move the joints, shifts the
    target) and sum the active ones (overlapping velocities and variances add)."""
    zero3 = np.zeros(3)
    inputs = _Inputs(zero3, zero3)
    if loop.clock is None:
        return inputs
    starting, active = loop.clock.advance(t)
    for event in starting:
        if id(event) in loop.fired:  # each event fires once
            continue
        loop.fired.add(id(event))
        inputs.fired_now = True
        before = loop.kin.pose_and_jacobian(state.q)[:2] if type(event).__name__ == "Push" \
            else None
        state.q, state.tp, state.tq = _apply_event(event, loop.kin, state.q, state.tp,
                                                   state.tq, loop.rng)
        if type(event).__name__ in ("Push", "JointPush"):
            state.v_applied = np.zeros(loop.kin.nv)  # displaced, and released at rest
        record = applied_record(event, loop.kin, t)
        if before is not None:  # what the arm's IK could make of it (a joint stop may cut it)
            record.update(realised_push(before, loop.kin.pose_and_jacobian(state.q)[:2]))
        out.events.append(record)
    for event in active:
        kind = type(event).__name__
        if kind == "TargetMotion":
            inputs.target_v = inputs.target_v + np.asarray(event.velocity, float)
            inputs.target_w = inputs.target_w + np.asarray(
                getattr(event, "angular_velocity", zero3), float)
        elif kind == "Hold":
            inputs.holding = True
        elif kind == "SensorNoise":
            inputs.noise_p = float(np.hypot(inputs.noise_p, event.position_std))
            inputs.noise_r = float(np.hypot(inputs.noise_r, event.angle_std))
    return inputs


def _compiled_stretch(loop: _Loop, state: _State, inputs: _Inputs, step: int, n: int,
                      steps: int, out: Rollout) -> tuple[int, bool]:
    """Up to ``n`` steps with the events fixed in one compiled call, recorded into ``out``:
    the steps done and whether the rollout is finished.  A stall found in it is handed to
    the recovery (its cause and the homing are Python's)."""
    fast, kin = loop.fast, loop.kin
    fast.load(state.q, state.v_applied, state.tp, state.tq, state.prev_rel_q, inputs.target_v,
              inputs.target_w, inputs.holding, state.orientation_on, out.converged_time)
    done, reason, last = fast.run(step, n, steps, out)
    (state.q, state.v_applied, state.tp, state.tq, state.prev_rel_q, state.orientation_on,
     out.converged_time) = fast.unload()
    if reason == "stalled":
        loop.recovery.stall_found(last["t"], state.q, (state.tp, state.tq), last["x"],
                                  last["r"])
        if step + done - 1 < steps:
            state.q = kin.integrate(state.q, state.v_applied, loop.options.dt)
            if inputs.target_v.any() or inputs.target_w.any():
                state.tp, state.tq = fast.moved_target(state.tp, state.tq, inputs.target_v,
                                                       inputs.target_w)
    return done, reason == "finished"


Step = tuple[Array, bool, Array, Array, Array, Array, float]  # v_cmd, ok, p, quat, command,
#                                                              theta, solve time


def _compiled_step(loop: _Loop, state: _State, inputs: _Inputs,
                   noise: tuple[Array, Array] | None, homing: Array | None,
                   converged_time: float | None) -> Step:
    """One step in one compiled call, from the configuration to the command (a homing's
    joint-space line clipped to the limits in Python)."""
    fast, options = loop.fast, loop.options
    fast.load(state.q, state.v_applied, state.tp, state.tq, state.prev_rel_q, inputs.target_v,
              inputs.target_w, inputs.holding, state.orientation_on, converged_time,
              None if noise is None else noise[0], None if noise is None else noise[1],
              homing is not None)
    v_cmd, ok, p, quat, command, theta = fast.step()
    state.prev_rel_q, state.orientation_on = fast.relative_quaternion(), fast.orientation_on()
    if homing is not None and ok:  # a straight joint-space line inside the limits
        limit_theta = lagged_limit_theta(theta, state.v_applied, options.motor_lag, options.dt)
        v_cmd = clip_to_limits(homing, limit_theta, loop.kin.joints, options.dt)
    return v_cmd, ok, p, quat, command, theta, 0.0


def _reference_step(loop: _Loop, state: _State, inputs: _Inputs,
                    noise: tuple[Array, Array] | None, homing: Array | None,
                    converged_time: float | None) -> Step:
    """One step of Table I in NumPy (the DS compiled or not) with any IK: steps 2-5."""
    kin, options = loop.kin, loop.options
    sequential = options.coupling == "sequential"
    p, quat, jac = kin.pose_and_jacobian(state.q)
    meas_p, meas_q = p, quat
    if noise is not None:
        meas_p = p + noise[0]
        meas_q = quat_normalize(quat_multiply(rotvec_to_quat(noise[1]), quat))
    if loop.compiled_task is not None:
        p_dot, omega, w_x, w_w, rel_q, state.orientation_on = loop.compiled_task(
            p, meas_p, meas_q, state.tp, state.tq, inputs.target_v, inputs.target_w,
            state.prev_rel_q, state.orientation_on, sequential, options.sequential_switch)
    else:
        p_dot, omega, w_x, w_w, rel_q, state.orientation_on = task_reference(
            loop.pos_ds, loop.ori_ds, p, meas_p, meas_q, state.tp, state.tq, inputs.target_v,
            inputs.target_w, state.prev_rel_q, state.orientation_on, sequential,
            options.sequential_switch, loop.coupling)
    state.prev_rel_q = rel_q
    theta = kin.theta(state.q)
    command = np.concatenate([p_dot, omega])
    ds_failed = not math.isfinite(float(command.sum()))
    if ds_failed:  # a diverged DS: stop (counted as a failure), record zeros, not inf
        command = np.zeros(6)
        p_dot, omega = command[:3], command[3:]
    limit_theta = lagged_limit_theta(theta, state.v_applied, options.motor_lag, options.dt)
    if loop.ik is None:
        v_cmd, ok, solve_time = command, True, 0.0
    elif homing is not None:  # a straight joint-space line inside the limits
        v_cmd, ok, solve_time = clip_to_limits(homing, limit_theta, kin.joints,
                                               options.dt), True, 0.0
    else:
        result = loop.ik.solve(IkTask(jac, p_dot, omega, w_x, w_w, limit_theta), theta)
        v_cmd, ok, solve_time = result.velocity, result.ok, result.solve_time
    if ds_failed or not ok or not math.isfinite(float(v_cmd.sum())):  # NaN or inf
        v_cmd, ok = np.zeros(kin.nv), False
    return v_cmd, ok, p, quat, command, theta, solve_time


def _advance(loop: _Loop, state: _State, inputs: _Inputs, taken: Step, t: float,
             integrate: bool, started: float, out: Rollout) -> bool:
    """Step 6: the command through the motor lag (or a hold), recorded; the convergence
    check; the stall monitor; the joints and a moving target integrated over ``dt``.
    Whether the rollout is finished."""
    v_cmd, ok, p, quat, command, theta, solve_time = taken
    kin, options = loop.kin, loop.options
    lag = options.motor_lag
    if lag > 0:
        state.v_applied = state.v_applied + min(1.0, options.dt / lag) * (v_cmd - state.v_applied)
    else:
        state.v_applied = v_cmd
    if inputs.holding:
        state.v_applied = np.zeros(kin.nv)
    out.step_time.append(time.perf_counter() - started)
    true_x, true_r = loop.relative(p, quat, state.tp, state.tq)
    out.record(t, state.q.copy(), state.v_applied.copy(), p, quat, state.tp.copy(),
               state.tq.copy(), true_x, true_r, command, ok, solve_time,
               kin.joints.violations(theta))
    reached = (math.sqrt(float(true_x @ true_x)) <= options.position_tolerance
               and (loop.ori_ds is None or math.sqrt(float(true_r @ true_r))
                    <= options.orientation_tolerance))
    if reached and t >= loop.last_event_end and out.converged_time is None:
        out.converged_time = t
    if out.converged_time is not None and t >= out.converged_time + options.settle - 1e-12:
        return True
    if loop.recovery is not None:
        loop.recovery.observe(t, state.q, (state.tp, state.tq), true_x, true_r, command,
                              inputs.holding or inputs.fired_now)
    if integrate:
        state.q = kin.integrate(state.q, state.v_applied, options.dt)
        if inputs.target_v.any() or inputs.target_w.any():
            if loop.fast is not None:
                state.tp, state.tq = loop.fast.moved_target(state.tp, state.tq,
                                                            inputs.target_v, inputs.target_w)
            else:
                state.tp = state.tp + inputs.target_v * options.dt
                state.tq = quat_normalize(quat_multiply(
                    rotvec_to_quat(inputs.target_w * options.dt), state.tq))
    return False


def relative_pose(p: Array, quat: Array, tp: Array, tq: Array) -> tuple[Array, Array]:
    """The end effector in the target's frame: position and rotation vector (angle <= pi)."""
    rel_q = quat_multiply(quat_conjugate(tq), quat)
    rel_q = rel_q if rel_q[0] >= 0 else -rel_q
    return quat_to_matrix(tq).T @ (p - tp), quat_to_rotvec(rel_q)


def _apply_event(event: Any, kin: ArmKinematics | IdealEndEffector, q: Array, tp: Array,
                 tq: Array, rng: np.random.Generator) -> tuple[Array, Array, Array]:
    """Instantaneous events: pushes move the joints, target shifts move the target."""
    kind = type(event).__name__
    if kind == "Push":
        p, quat, _ = kin.pose_and_jacobian(q)
        want_p, want_q = displaced_pose(p, quat, np.asarray(event.displacement, float),
                                        np.asarray(event.rotation, float))
        q, _, _ = kin.solve_pose(want_p, want_q, q, rng, restarts=0, iterations=50)
    elif kind == "JointPush":
        names = list(kin.joint_names)
        index = event.joint_index(names)
        v = np.zeros(kin.nv)
        v[kin.joint_velocity_index(index)] = event.delta
        q = kin.clip(kin.integrate(q, v, 1.0))
    elif kind == "TargetShift":
        tp, tq = displaced_pose(tp, tq, np.asarray(event.displacement, float),
                                np.asarray(event.rotation, float))
    return q, tp, tq


def realised_push(before: tuple[Array, Array], after: tuple[Array, Array]) -> dict[str, Any]:
    """The push the hand underwent, from its pose ``(p, quat)`` before and after: the world
    displacement ``p1 - p0`` and rotation vector of ``quat1 quat0^-1`` (the scenario's
    convention, :func:`dsmp.sim.kinematics.displaced_pose`)."""
    q = quat_normalize(quat_multiply(after[1], quat_conjugate(before[1])))
    turn = quat_to_rotvec(q if q[0] >= 0 else -q)  # the shorter way round
    return {"realised_displacement": [float(v) for v in after[0] - before[0]],
            "realised_rotation": [float(v) for v in turn]}


def applied_record(event: Any, kin: Any, t: float) -> dict[str, Any]:
    """An event as the rollout records it: its scenario fields, ``applied_at`` (s) and, for a
    joint push, its joint's ``unit`` (``rad``, or ``m`` for a prismatic joint) — the keys of
    :data:`dsmp.sim.scenario.APPLIED_KEYS` beyond the scenario's."""
    record = {"applied_at": t, **event.to_dict()}
    if type(event).__name__ == "JointPush":
        index = kin.joint_velocity_index(event.joint_index(list(kin.joint_names)))
        record["unit"] = kin.units[index]
    return record


def summary(rollout: Rollout, options: LoopOptions) -> dict[str, Any]:
    """Final errors, convergence, QP statistics, limit violations."""
    a = rollout.arrays()
    final_p = float(np.linalg.norm(a["rel_position"][-1]))
    final_r = float(np.linalg.norm(a["rel_rotvec"][-1]))
    times = a["qp_time"][a["qp_time"] > 0]
    out = {
        "steps": len(a["time"]),
        "duration_s": float(a["time"][-1]),
        "converged": rollout.converged_time is not None,
        "converged_time_s": rollout.converged_time,
        "final_position_error_m": final_p,
        "final_orientation_error_deg": math.degrees(final_r),
        "qp_failures": int((a["qp_ok"] == 0).sum()),
        "joint_limit_violations": int(a["violations"].sum()),
        # solver time of the steps timed one by one (None if none: a compiled stretch is
        # timed as a whole, see loop_step_us)
        "qp_time_us": {k: float(np.percentile(times, q) * 1e6) if len(times) else None
                       for k, q in (("p50", 50), ("p99", 99), ("max", 100))},
        "loop_step_us": rollout.wall_time / len(a["time"]) * 1e6,  # the steps' loop, per step
        "events": len(rollout.events),
        "outcome": rollout.outcome,
        "outcome_detail": rollout.outcome_detail,
        "stalls": rollout.stalls,
        # rel_rotvec is taken from the w >= 0 quaternion: its norm is the angle, in [0, pi]
        "orientation_angle_deg_start": math.degrees(float(np.linalg.norm(a["rel_rotvec"][0]))),
    }
    return out
