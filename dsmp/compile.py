"""Compile the numba kernels ahead of the first real run (``dsmp compile``; ``make setup``
runs it), so no command pays the one-off compile: numba caches each compiled kernel on disk
beside the package, and later processes load them in milliseconds.

It fits a small synthetic task with the defaults (which runs the selection rollouts), takes
controller steps on an arm (the Table I step and the QP data) and integrates the region of
applicability: every kernel a command uses. On two cores or more, two processes share the
work (:func:`compile_kernels`).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np


def synthetic_demonstrations(n: int = 3, samples: int = 120) -> list[np.ndarray]:
    """Smooth rest-to-rest reaches with a turn about z, rows ``[x, y, z, qw, qx, qy, qz]``."""
    s = np.linspace(0.0, 1.0, samples)[:, None]
    blend = 3 * s**2 - 2 * s**3
    goal = np.array([0.3, -0.1, 0.25])
    demos = []
    for i in range(n):
        start = np.array([0.35, 0.1 + 0.03 * i, 0.35])
        angle = (0.5 + 0.1 * i) * (1.0 - blend[:, 0])
        quat = np.stack([np.cos(angle / 2), 0 * angle, 0 * angle, np.sin(angle / 2)], axis=1)
        demos.append(np.hstack([start + (goal - start) * blend, quat]))
    return demos


def run_loop(policy, kin, q0: np.ndarray) -> None:
    """A short reproduction on the arm with a push and a moving target: the compiled loop's
    stretches, its single steps and the stall monitor."""
    from dsmp.sim.loop import LoopOptions, run
    from dsmp.sim.scenario import Push, Scenario, TargetMotion

    p, quat, _ = kin.pose_and_jacobian(q0)
    scenario = Scenario("compile", events=(Push(time=0.02, displacement=(0.0, 0.0, 0.005)),
                                TargetMotion(time=0.04, duration=0.02,
                                             velocity=(0.01, 0.0, 0.0))))
    run(policy, kin, q0, p + np.array([0.02, 0.0, 0.0]), quat, LoopOptions(duration=0.1),
        scenario)


def _any_configuration(nq: int, nv: int) -> np.ndarray:
    """A ``q`` to compile the kernels with: zeros, and a leading 1 when ``nq > nv`` (a
    continuous joint's ``(cos, sin)`` pair, on the sample arms the first)."""
    return np.zeros(nq) if nq == nv else np.r_[np.ones(1), np.zeros(nq - 1)]


def _fit_part() -> None:
    """The fit's kernels (EM, the stable constructions, the selection's rollouts), the region
    study's and evaluate's imitation measure."""
    from dsmp.estimator import MotionLearner
    from dsmp.metrics import dtw_pairs
    from dsmp.region import region_of_applicability

    learner = MotionLearner(components="auto").fit(synthetic_demonstrations(), dt=0.01)
    for ds in learner.model_.systems:
        region_of_applicability(ds, 2.0, 4, 0, time_budget=0.05)
    dtw_pairs(np.zeros((2, 3)), np.ones((3, 3)))


def _small_model():
    """A small model fitted without the selection (the controller's kernels' data)."""
    from dsmp.estimator import MotionLearner

    return MotionLearner(components=2, stability="global").fit(synthetic_demonstrations(),
                                                               dt=0.01)


def _control_part(robot: str, learner=None) -> None:
    """The controller's kernels: the one-call step, the loop's stretches and its monitor (on
    ``learner``, default :func:`_small_model`)."""
    from dsmp.api import Controller

    learner = learner if learner is not None else _small_model()
    controller = Controller(learner.policy_, robot=robot)
    q = controller.integrate(_any_configuration(controller.nq, controller.nv),
                             np.full(controller.nv, 0.1), 1.0)
    for _ in range(3):
        q = controller.integrate(q, controller.step(q))
    run_loop(learner.model_, controller.kinematics, q)


def _qp_part(robot: str) -> None:
    """The QP of Eq. 9-10 on the arm (its data and the box-QP solver), as the NumPy loop's IK
    calls it: the same signatures as the controller's compiled step, so that step loads them
    from the cache."""
    from dsmp.control.ik import IkTask, make_ik
    from dsmp.robots import load_robot
    from dsmp.sim.kinematics import ArmKinematics

    kin = ArmKinematics(load_robot(robot))
    q = _any_configuration(kin.nq, kin.nv)
    _, _, jac = kin.pose_and_jacobian(q)
    weight = np.eye(3)
    make_ik("qp", kin.joints, 0.002).solve(IkTask(jac, np.full(3, 0.01), np.zeros(3), weight,
                                                  weight), kin.theta(q))


def _leaf_signatures() -> dict[str, tuple]:
    """The signatures with which the controller's step calls its largest callees (every array
    C-contiguous float64 or int64): compiled by name in the other process, so that the step,
    typing its call, finds them in numba's disk cache instead of compiling them again.
    ``tests/test_usability.py`` checks them against the packed arguments of a model."""
    from numba import types

    f1, f2, i1 = types.float64[::1], types.float64[:, ::1], types.int64[::1]
    return {
        "ds_query": (f1, f1, i1),  # x, the packed DS
        "progress_rate": (f1, f1, f1, f2, f1, i1, f1, f1, i1),  # x, x_dot, r, cov_x, coupling, DS
        "coupled_rate": (f1, f1, f1, f2, f1, i1, f1),  # x, x_dot, r, cov_x, coupling
        "chain_pose_jacobian": (f1, f1, i1),  # q, the packed chain
        "qmatrix": (f1,), "rotvec": (f1,), "left_jacobian": (f1,),  # the task's rotations
        "weight": (f2, types.float64),  # the task's variance weight
    }


def _compile_leaf(name: str) -> None:
    from dsmp.robots import chain
    from dsmp.sim import kernel

    function = {"ds_query": kernel._ds_query, "progress_rate": kernel.progress_rate,
                "coupled_rate": kernel.coupled_rate, "qmatrix": kernel._qmatrix,
                "rotvec": kernel._rotvec, "left_jacobian": kernel._left_jacobian,
                "weight": kernel._weight, "chain_pose_jacobian": chain.chain_pose_jacobian}[name]
    function.compile(_leaf_signatures()[name])


def compile_kernels(robot: str = "katana", parallel: bool = True) -> float:
    """Run every compiled kernel once; return the seconds it took (small when cached).

    With more than one core the work is split between two processes that fill the same disk
    cache (numba caches each kernel on its own, and a kernel that types a call to another
    loads the callee from the cache when it is there). The controller's step is a chain of
    kernels, each compiled after its callees: the DS query, the orientation's progress rate,
    the task, the step, the compiled loop. A second process takes that chain; this one
    compiles, meanwhile, the step's other large callees (the QP, the chain kinematics, the
    coupled rate, each before the step reaches it), then the fit's kernels. Two events order
    them, so no kernel is compiled twice.

    LLVM's loop vectorizer is off while they compile (about 10 % of the time): without
    fastmath it may not reorder a floating-point sum, so the code computes the same bits (a
    fit's model is identical), and most of the kernels' loops run over 3 to 7 coordinates."""
    import numba

    vectorize = numba.config.LOOP_VECTORIZE
    numba.config.LOOP_VECTORIZE = 0
    try:
        return _compile_all(robot, parallel)
    finally:
        numba.config.LOOP_VECTORIZE = vectorize


WAIT_S = 900.0  # the most a process waits for the other's kernels before compiling them itself


def _wait(event, other_alive) -> None:
    """Wait for ``event`` while ``other_alive()``, at most :data:`WAIT_S`."""
    deadline = time.monotonic() + WAIT_S
    while not event.wait(0.5) and other_alive() and time.monotonic() < deadline:
        pass


def _chain_process(robot: str, query_done, leaves_done, parent: int, models,
                   results) -> None:
    """The second process: the DS query, the progress rate, then (once the other process has
    cached the coupled rate and sent the small model) the controller's step and loop. Sends
    ``None`` or the error's traceback."""
    import traceback

    from dsmp.sweep import worker_init

    worker_init(parent)  # it dies with this process, even by SIGKILL; Ctrl-C is the parent's
    try:
        try:
            _compile_leaf("ds_query")
        finally:
            query_done.set()
        _compile_leaf("progress_rate")
        _wait(leaves_done, lambda: os.getppid() == parent)
        learner = models.get() if leaves_done.is_set() else None  # else fitted here
        _control_part(robot, learner)
        results.put(None)
    except BaseException:  # reported to the parent, which raises it
        results.put(traceback.format_exc()[-20000:])  # within a pipe's buffer


def _compile_all(robot: str, parallel: bool) -> float:
    import multiprocessing

    started = time.perf_counter()
    if not (parallel and (os.cpu_count() or 1) > 1):
        _qp_part(robot)
        _control_part(robot)
        _fit_part()
        return time.perf_counter() - started
    # forked before this process compiles anything: the child starts from a clean slate
    context = multiprocessing.get_context("fork")
    query_done, leaves_done = context.Event(), context.Event()
    models, results = context.SimpleQueue(), context.SimpleQueue()
    child = context.Process(target=_chain_process, name="dsmp-compile",
                            args=(robot, query_done, leaves_done, os.getpid(), models,
                                  results))
    child.start()
    try:
        _compile_leaf("chain_pose_jacobian")
        _qp_part(robot)
        _wait(query_done, child.is_alive)
        _compile_leaf("coupled_rate")
        learner = _small_model()  # its EM, compiled here, is the fit's too
        leaves_done.set()  # first: the child reads the model as it arrives (a pipe's buffer
        models.put(learner)  # holds less than a model)
        for name in ("qmatrix", "rotvec", "left_jacobian", "weight"):  # before the task's
            _compile_leaf(name)
        _fit_part()
        child.join()
        error = results.get() if not results.empty() else \
            f"the compiling process ended with exit code {child.exitcode}"
    finally:
        if child.is_alive():
            child.terminate()
            child.join()
    if error is not None:
        raise RuntimeError(f"compiling the controller's kernels failed:\n{error}")
    return time.perf_counter() - started


KERNELS = ("kernel.task-", "qp_kernel.qp_data-", "fast_loop.run_steps-")  # cache file prefixes


def kernels_cached(places: list[Path] | None = None) -> bool:
    """Whether numba's disk cache holds the control kernels (``kernel.task``,
    ``qp_kernel.qp_data`` and the compiled loop's ``fast_loop.run_steps``) in ``places``
    (default: ``NUMBA_CACHE_DIR`` if set, else the package's ``__pycache__`` folders)."""
    if places is None:
        package = Path(__file__).resolve().parent
        given = os.environ.get("NUMBA_CACHE_DIR")  # numba then caches there alone
        places = [Path(given)] if given else [package / "sim" / "__pycache__",
                                              package / "control" / "__pycache__"]
    found = {name for place in places if place.is_dir()
             for name in KERNELS if any(place.rglob(f"{name}*.nbi"))}
    return len(found) == len(KERNELS)
