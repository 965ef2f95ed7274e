"""The simulator of a reproduction: the kinematic loop (:func:`dsmp.sim.loop.run`: the joints
integrate the command) or a simulated arm (:func:`dsmp.sim.mujoco_sim.run_mujoco`: MuJoCo's
physics tracks it), chosen by ``LoopOptions.simulator``; above both, so neither imports the
other's runner."""

from __future__ import annotations

from typing import Any

from dsmp.rotations import Array
from dsmp.sim import loop

SIMULATORS = ("kinematic", "mujoco")


def check(options: loop.LoopOptions) -> None:
    """Refuse before any work what the chosen simulator cannot run (a simulated arm needs
    mujoco, and has its own dynamics instead of a motor lag)."""
    if options.simulator not in SIMULATORS:
        raise ValueError(f"unknown simulator {options.simulator!r}; one of "
                         f"{', '.join(SIMULATORS)}")
    if options.simulator == "mujoco":
        from dsmp.sim.mujoco_sim import check_options

        check_options(options)


def run(policy: Any, kin: Any, q0: Array, target_position: Array, target_quaternion: Array,
        options: loop.LoopOptions, scenario: Any = None) -> loop.Rollout:
    """One reproduction from ``q0`` on the chosen simulator (the same arguments and record
    for both)."""
    check(options)
    if scenario is not None:
        scenario.check_simulator(options.simulator)
    if options.simulator == "mujoco":
        from dsmp.sim.mujoco_sim import run_mujoco

        return run_mujoco(policy, kin, q0, target_position, target_quaternion, options,
                          scenario)
    return loop.run(policy, kin, q0, target_position, target_quaternion, options, scenario)


def summary(recording: loop.Rollout, options: loop.LoopOptions) -> dict[str, Any]:
    """:func:`dsmp.sim.loop.summary`, with a simulated arm's torques, forces and
    description."""
    out = loop.summary(recording, options)
    if recording.simulator is not None:
        from dsmp.sim.mujoco_sim import physics_summary

        out.update(physics_summary(recording.arrays(), recording.simulator))
    return out
