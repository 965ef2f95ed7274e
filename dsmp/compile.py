"""Compile the numba kernels ahead of the first real run (``dsmp compile``; ``make setup``
runs it), so no command pays the one-off ~40 s: numba caches each compiled kernel on disk
beside the package, and later processes load them in milliseconds.

It fits a small synthetic task with the defaults (which runs the selection rollouts), takes
controller steps on an arm (the Table I step and the QP data) and integrates the region of
applicability: every kernel a command uses.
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


def _control_part(robot: str) -> None:
    """The controller's kernels: the one-call step, the loop's stretches and its monitor (on
    a small model fitted without the selection)."""
    from dsmp.api import Controller
    from dsmp.estimator import MotionLearner

    learner = MotionLearner(components=2, stability="global").fit(synthetic_demonstrations(),
                                                                  dt=0.01)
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


def compile_kernels(robot: str = "katana", parallel: bool = True) -> float:
    """Run every compiled kernel once; return the seconds it took (small when cached).

    The controller's kernels (the largest) compile in a second process while this one
    compiles the QP's, then the fit's, when there is more than one core: numba caches each on
    disk, so both processes fill the same cache, and the controller's step, which reaches the
    QP after its DS queries (about 35 s in), loads it from there (about half the wall time on
    two cores).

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


def _compile_all(robot: str, parallel: bool) -> float:
    import multiprocessing
    import os
    from concurrent.futures import ProcessPoolExecutor

    started = time.perf_counter()
    if parallel and (os.cpu_count() or 1) > 1:
        # forked before this process compiles anything: the child starts from a clean slate
        context = multiprocessing.get_context("fork")
        with ProcessPoolExecutor(max_workers=1, mp_context=context) as pool:
            control = pool.submit(_control_part, robot)
            _qp_part(robot)  # first: cached before the controller's step reaches it
            _fit_part()
            control.result()
    else:
        _qp_part(robot)
        _control_part(robot)
        _fit_part()
    return time.perf_counter() - started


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
