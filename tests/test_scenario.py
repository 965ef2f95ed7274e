"""Perturbation scenarios (``dsmp.sim.scenario``): the TOML format, its schema and semantics.

* every example in ``sample_data/scenarios/`` validates against ``scenario.schema.json`` and
  loads, and round-trips through ``to_dict`` and ``to_toml``;
* events are sorted by time, stably; ``events_at`` windows apply each event exactly once
  (an event at time 0 at the first step); ``active`` is ``[time, time + duration)``;
* ``random_scenario`` is deterministic given its seed, realistic and valid;
* every bad file is one :class:`DsmpError` naming the file and the fix, and the schema
  rejects it too wherever JSON Schema can express the rule.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from dsmp.errors import DsmpError
from dsmp.sim.scenario import (
    EVENT_TYPES,
    RANDOM_KINDS,
    Hold,
    JointPush,
    Obstacle,
    Push,
    Scenario,
    SensorNoise,
    TargetMotion,
    TargetShift,
    allowed_fields,
    load_scenario,
    random_scenario,
    required_fields,
    scenario_from_dict,
)

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = sorted((ROOT / "sample_data" / "scenarios").glob("*.toml"))
SCHEMA = json.loads((ROOT / "schemas" / "scenario.schema.json").read_text(encoding="utf-8"))
VALIDATOR = jsonschema.Draft202012Validator(SCHEMA)


def write(tmp_path: Path, text: str | bytes, name: str = "scenario.toml") -> Path:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8")
    return path


def document(s: Scenario) -> dict:
    """``to_dict`` without ``source``: the TOML document's layout."""
    return {k: v for k, v in s.to_dict().items() if k != "source"}


# --------------------------------------------------------------------------------------------
# the examples and the schema
# --------------------------------------------------------------------------------------------

def test_examples_exist() -> None:
    names = {p.name for p in EXAMPLES}
    assert {"push.toml", "target_shift.toml", "hold.toml", "mixed.toml"} <= names
    mixed = load_scenario(ROOT / "sample_data" / "scenarios" / "mixed.toml")
    # every perturbation; an obstacle's place depends on the arm (tests/test_mujoco.py)
    assert {e.type for e in mixed.events} == set(EVENT_TYPES) - {"obstacle"}


def test_schema_is_valid_draft_2020_12() -> None:
    assert SCHEMA["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    jsonschema.Draft202012Validator.check_schema(SCHEMA)


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_example_validates_loads_and_round_trips(path: Path, tmp_path: Path) -> None:
    text = path.read_text(encoding="utf-8")
    assert text.startswith("#"), "each example opens with a comment saying what it shows"
    VALIDATOR.validate(tomllib.loads(text))
    s = load_scenario(path)
    assert s.source == str(path) and s.name and s.events
    # magnitudes for a KATANA-sized arm (reach ~0.5 m) and a ~4 s reproduction
    assert s.end_time <= 4.0
    for e in s.events:
        if isinstance(e, Push | TargetShift):
            assert math.hypot(*e.displacement) <= 0.06 and math.hypot(*e.rotation) <= 0.3
    VALIDATOR.validate(document(s))
    assert scenario_from_dict(s.to_dict()) == s
    assert scenario_from_dict(json.loads(json.dumps(s.to_dict()))) == s
    again = load_scenario(write(tmp_path, s.to_toml(), path.name))
    assert (again.name, again.description, again.events) == (s.name, s.description, s.events)


def test_schema_fields_match_the_parser() -> None:
    defs = SCHEMA["$defs"]
    assert defs["event"]["properties"]["type"]["enum"] == list(EVENT_TYPES)
    for kind in EVENT_TYPES:
        assert tuple(defs[kind]["properties"]) == allowed_fields(kind), kind
        assert set(defs[kind]["required"]) == set(required_fields(kind)), kind
        assert defs[kind]["additionalProperties"] is False


# --------------------------------------------------------------------------------------------
# data model: defaults, ordering, dicts, TOML
# --------------------------------------------------------------------------------------------

def test_empty_scenario_is_no_perturbation(tmp_path: Path) -> None:
    s = load_scenario(write(tmp_path, "# nothing happens\n", "calm.toml"))
    assert s.events == () and s.name == "calm" and s.description == ""
    assert s.events_at(None, 10.0) == () and s.active(1.0) == () and s.end_time == 0.0
    VALIDATOR.validate({})
    assert load_scenario(write(tmp_path, 'name = "n"\nevent = []\n')).events == ()


def test_defaults_and_types(tmp_path: Path) -> None:
    s = load_scenario(write(tmp_path, """
[[event]]
type = "push"
time = 1
displacement = [0, 0.01, 0]
[[event]]
type = "target_motion"
time = 2
duration = 1
angular_velocity = [0, 0, 0.1]
[[event]]
type = "sensor_noise"
time = 0
duration = 2
angle_std = 0.01
[[event]]
type = "joint_push"
time = 3
joint = "elbow"
delta = -0.1
"""))
    noise, push, motion, joint = s.events
    assert push == Push(1.0, (0.0, 0.01, 0.0), (0.0, 0.0, 0.0))
    assert isinstance(push.time, float) and all(isinstance(x, float) for x in push.displacement)
    assert motion == TargetMotion(2.0, 1.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.1))
    assert noise == SensorNoise(0.0, 2.0, 0.0, 0.01)
    assert joint == JointPush(3.0, "elbow", -0.1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        push.time = 2.0  # type: ignore[misc]


def test_an_impulse_push_is_read_recorded_and_refused_by_the_kinematic_loop(
        tmp_path: Path) -> None:
    """``impulse_Ns`` / ``angular_impulse_Nms``: an impulse push (the other field zeros), its
    record and TOML carry only the fields given, the schema accepts it, and only the simulated
    arm takes it (one error naming the file and the fix)."""
    text = PUSH + "impulse_Ns = [0, 12.5, 0]\n"
    path = write(tmp_path, text, "impulse.toml")
    s = load_scenario(path)
    (push,) = s.events
    assert push.is_impulse and push.impulse() == ((0.0, 12.5, 0.0), (0.0, 0.0, 0.0))
    assert push.to_dict() == {"type": "push", "time": 0.8, "impulse_Ns": [0.0, 12.5, 0.0]}
    assert VALIDATOR.is_valid(tomllib.loads(text))
    assert load_scenario(write(tmp_path, s.to_toml(), "again.toml")).events == s.events
    assert scenario_from_dict(s.to_dict()).events == s.events
    s.check_simulator("mujoco")
    with pytest.raises(DsmpError) as info:
        s.check_simulator("kinematic")
    assert info.value.path == str(path) and "--simulator mujoco" in info.value.message
    assert "displacement / rotation" in info.value.message
    # a displacement push's record is what it always was, and the kinematic loop takes it
    plain = Push(1.0, (0.0, 0.01, 0.0))
    assert not plain.is_impulse
    assert plain.to_dict() == {"type": "push", "time": 1.0, "displacement": [0.0, 0.01, 0.0],
                               "rotation": [0.0, 0.0, 0.0]}
    Scenario("p", events=(plain,)).check_simulator("kinematic")


def test_events_sorted_by_time_stably() -> None:
    a, b, c = Hold(1.0, 0.5), Push(1.0, (0.01, 0, 0)), TargetShift(0.5, (0.02, 0, 0))
    d = JointPush(1.0, 0, 0.1)
    s = Scenario("s", events=(a, b, c, d))
    assert s.events == (c, a, b, d)
    assert Scenario("s", events=(b, a, d, c)).events == (c, b, a, d)


def test_file_order_kept_for_equal_times(tmp_path: Path) -> None:
    text = "".join(f'[[event]]\ntype = "joint_push"\ntime = {t}\njoint = {j}\ndelta = 0.1\n'
                   for j, t in enumerate([2.0, 1.0, 2.0, 1.0, 0.0]))
    s = load_scenario(write(tmp_path, text))
    assert [(e.time, e.joint) for e in s.events] == [(0.0, 4), (1.0, 1), (1.0, 3), (2.0, 0),
                                                      (2.0, 2)]


def test_to_dict_is_json_with_stable_key_order(tmp_path: Path) -> None:
    s = load_scenario(ROOT / "sample_data" / "scenarios" / "mixed.toml")
    d = s.to_dict()
    assert list(d) == ["name", "description", "source", "event"]
    assert list(d["event"][0]) == ["type", "time", "duration", "position_std", "angle_std"]
    assert [list(e)[:2] for e in d["event"]] == [["type", "time"]] * len(d["event"])
    assert json.dumps(d) == json.dumps(scenario_from_dict(d).to_dict())


def test_to_toml_escapes_strings(tmp_path: Path) -> None:
    s = Scenario('quote " back \\ tab \t nl \n é \x7f', 'multi\nline "d"',
                 (Push(0.25, (1e-5, -0.0, 0.02)), JointPush(1.0, "j\"x", 0.1)), "src")
    again = load_scenario(write(tmp_path, s.to_toml()))
    assert (again.name, again.description, again.events) == (s.name, s.description, s.events)


# --------------------------------------------------------------------------------------------
# events_at and active
# --------------------------------------------------------------------------------------------

def test_events_at_boundaries() -> None:
    p0, p8 = Push(0.0, (0.01, 0, 0)), Push(0.8, (0.01, 0, 0))
    h = Hold(0.5, 0.4)
    s = Scenario("s", events=(p0, h, p8))
    dt = 0.01
    assert s.events_at(None, 0.0) == (p0,)  # time 0 fires at the first step, t = 0
    assert s.events_at(-1.0, 0.0) == (p0,)
    assert s.events_at(0.0, dt) == ()  # and never again: (0, dt] does not contain 0
    assert s.events_at(None, dt) == (p0,)
    assert s.events_at(0.79, 0.8) == (p8,)  # (t_prev, t_now]: the upper end is included
    assert s.events_at(0.8, 0.81) == ()  # the lower end is not
    assert s.events_at(0.4, 0.5) == (h,)  # an interval event appears at its start
    assert s.events_at(0.0, 1.0) == (h, p8)
    assert s.events_at(None, 1.0) == (p0, h, p8)
    with pytest.raises(ValueError, match="backwards"):
        s.events_at(0.5, 0.4)


@pytest.mark.parametrize("dt", [0.002, 0.01, 0.03, 0.1, 0.7])
def test_events_at_fires_every_event_exactly_once(dt: float) -> None:
    s = random_scenario(11, 4.0, n_events=12, kinds=tuple(EVENT_TYPES))
    s = Scenario(s.name, events=(*s.events, Push(0.0, (0.01, 0, 0)), Hold(4.0, 0.1)))
    fired = list(s.events_at(None, 0.0))
    n = math.ceil(4.0 / dt)
    for k in range(1, n + 1):
        fired += s.events_at((k - 1) * dt, k * dt)
    assert fired == list(s.events)


def test_active_is_half_open() -> None:
    h = Hold(0.5, 0.4)
    m = TargetMotion(0.7, 1.0, (0.01, 0, 0))
    n = SensorNoise(0.0, 3.0, 0.001, 0.01)
    s = Scenario("s", events=(Push(0.6, (0.01, 0, 0)), h, m, n))
    assert s.active(0.0) == (n,)
    assert s.active(np.nextafter(0.5, 0.0)) == (n,)
    assert s.active(0.5) == (n, h)
    assert s.active(0.75) == (n, h, m)
    assert s.active(np.nextafter(h.end, 0.0)) == (n, h, m)
    assert s.active(h.end) == (n, m)
    assert s.active(m.end) == (n,)
    assert s.active(3.0) == ()
    assert s.end_time == 3.0


# --------------------------------------------------------------------------------------------
# joints
# --------------------------------------------------------------------------------------------

def test_check_joints(tmp_path: Path) -> None:
    path = write(tmp_path, '[[event]]\ntype = "joint_push"\ntime = 1\njoint = "elbow"\n'
                           'delta = 0.1\n[[event]]\ntype = "joint_push"\ntime = 2\njoint = 3\n'
                           'delta = 0.1\n', "joints.toml")
    s = load_scenario(path)
    s.check_joints(4, ["base", "shoulder", "elbow", "wrist"])
    assert s.events[0].joint_index(["base", "shoulder", "elbow", "wrist"]) == 2
    assert s.events[1].joint_index() == 3
    with pytest.raises(DsmpError, match=r"joints\.toml: joint_push at t = 2 s: joint index 3 "
                                        r"is out of range for a robot with 3 joints \(indices "
                                        r"0\.\.2\)"):
        s.check_joints(3, ["base", "shoulder", "elbow"])
    with pytest.raises(DsmpError, match="unknown joint 'elbow' \\(did you mean 'elbow1'\\?\\)"):
        s.check_joints(4, ["base", "shoulder", "elbow1", "wrist"])
    with pytest.raises(DsmpError, match="unknown joint 'elbow'"):
        s.check_joints(4)
    Scenario("no joints", events=(Push(0.0, (0.01, 0, 0)),)).check_joints(0)


# --------------------------------------------------------------------------------------------
# random scenarios
# --------------------------------------------------------------------------------------------

def test_random_scenario_is_deterministic() -> None:
    a = random_scenario(7, 4.0)
    assert a.to_dict() == random_scenario(7, 4.0).to_dict()
    assert a.name == "random seed 7"
    dicts = [json.dumps(random_scenario(seed, 4.0).to_dict()["event"]) for seed in range(20)]
    assert len(set(dicts)) == 20
    assert random_scenario(7, 4.0, kinds=("hold",)).to_dict() != a.to_dict()


@pytest.mark.parametrize("seed", range(25))
def test_random_scenario_is_realistic_and_valid(seed: int, tmp_path: Path) -> None:
    duration = 4.0
    s = random_scenario(seed, duration, n_events=None if seed % 2 else 6,
                        kinds=None if seed % 3 else tuple(EVENT_TYPES))
    assert 2 <= len(s.events) <= 6
    kinds = RANDOM_KINDS if seed % 3 else tuple(EVENT_TYPES)
    for e in s.events:
        assert e.type in kinds
        assert 0.0 <= e.time <= 0.6 * duration
        if e.is_interval:
            assert 0.0 < e.duration and e.end <= duration + 1e-9
        if isinstance(e, Push):
            assert 0.0099 <= math.hypot(*e.displacement) <= 0.0501
            assert math.hypot(*e.rotation) <= 0.3001
        elif isinstance(e, TargetShift):
            assert 0.0199 <= math.hypot(*e.displacement) <= 0.0501 and e.displacement[2] == 0
            assert abs(e.rotation[2]) <= 0.2001
        elif isinstance(e, TargetMotion):
            assert math.hypot(*e.velocity) <= 0.0301 and abs(e.angular_velocity[2]) <= 0.1
        elif isinstance(e, Hold):
            assert 0.2 <= e.duration <= 0.6
        elif isinstance(e, SensorNoise):
            assert 0.0005 <= e.position_std <= 0.0015 and 0.005 <= e.angle_std <= 0.015
        elif isinstance(e, Obstacle):  # a box on the floor, out of a table-top arm's reach
            assert 1.5 <= math.hypot(*e.position[:2]) <= 2.0001
            assert all(0.05 <= v <= 0.15 for v in e.size) and e.position[2] > 0
        else:
            assert e.joint in (0, 1, 2) and 0.05 <= abs(e.delta) <= 0.2
    VALIDATOR.validate(document(s))
    again = load_scenario(write(tmp_path, s.to_toml()))
    assert again.events == s.events


def test_random_scenario_spreads_events() -> None:
    s = random_scenario(3, 10.0, n_events=6)
    times = [e.time for e in s.events]
    assert [int(t // 1.0) for t in times] == [0, 1, 2, 3, 4, 5]  # one per slice of 6 s
    assert random_scenario(3, 10.0, n_events=0).events == ()


@pytest.mark.parametrize(("kwargs", "phrase"), [
    ({"seed": -1, "duration": 4.0}, "--seed must be a non-negative integer"),
    ({"seed": 1, "duration": 0.0}, "positive number of seconds"),
    ({"seed": 1, "duration": math.inf}, "positive number of seconds"),
    ({"seed": 1, "duration": 4.0, "kinds": ("psuh",)}, "did you mean 'push'"),
    ({"seed": 1, "duration": 4.0, "kinds": ()}, "no event kinds"),
    ({"seed": 1, "duration": 4.0, "n_events": -2}, "integer >= 0"),
])
def test_random_scenario_rejects_bad_arguments(kwargs: dict, phrase: str) -> None:
    with pytest.raises(DsmpError, match=phrase):
        random_scenario(**kwargs)


# --------------------------------------------------------------------------------------------
# bad files: one DsmpError naming the file and the fix; the schema agrees where it can
# --------------------------------------------------------------------------------------------

PUSH = '[[event]]\ntype = "push"\ntime = 0.8\n'
HOLD = '[[event]]\ntype = "hold"\ntime = 0.5\n'

# (id, text, key phrases, whether the schema rejects it: True, or None where JSON Schema
# cannot express the rule or the text is not a TOML document)
BAD = [
    ("not-toml", 'name = "x"\n[[event]\ntype = "push"\n',
     ["not valid TOML", "line 2"], None),
    ("not-toml-value", 'name = "x"\n\n[[event]]\ntype = push\n',
     ["not valid TOML", "line 4"], None),
    ("not-utf8", b'name = "caf\xe9"\n', ["not UTF-8", "save the scenario as UTF-8"], None),
    ("unknown-type", '[[event]]\ntype = "shove"\ntime = 1.0\n',
     ["event 1 at line 1", "unknown event type 'shove'",
      "push, joint_push, target_shift, target_motion, hold, sensor_noise"], True),
    ("near-miss-type", '[[event]]\ntype = "target-shift"\ntime = 1.0\n',
     ["did you mean 'target_shift'"], True),
    ("no-type", '[[event]]\ntime = 1.0\n', ["event 1 at line 1 has no 'type'"], True),
    ("type-not-string", '[[event]]\ntype = 3\ntime = 1.0\n', ["'type' must be a string"], True),
    ("negative-time", PUSH.replace("0.8", "-0.5") + "displacement = [0.01, 0, 0]\n",
     ["event 1 (push) at line 1", "'time' is -0.5 s", ">= 0"], True),
    ("negative-duration", HOLD + "duration = -0.4\n",
     ["event 1 (hold)", "'duration' is -0.4 s", "> 0"], True),
    ("zero-duration", HOLD + "duration = 0\n", ["'duration' is 0 s", "> 0"], True),
    ("missing-time", '[[event]]\ntype = "hold"\nduration = 1.0\n',
     ["event 1 (hold)", "missing required field 'time' (s)"], True),
    ("missing-duration", HOLD, ["missing required field 'duration' (s)"], True),
    ("missing-joint", '[[event]]\ntype = "joint_push"\ntime = 1\ndelta = 0.1\n',
     ["event 1 (joint_push)", "missing required field 'joint'"], True),
    ("push-does-nothing", PUSH, ["'displacement' (m) and/or 'rotation' (rad)",
                                 "does nothing"], True),
    ("noise-does-nothing", '[[event]]\ntype = "sensor_noise"\ntime = 0\nduration = 1\n',
     ["'position_std' (m) and/or 'angle_std' (rad)"], True),
    ("typo-field", PUSH + "displacment = [0.01, 0, 0]\n",
     ["unknown field 'displacment'", "did you mean 'displacement'",
      "a push event allows type, time, displacement, rotation"], True),
    ("field-of-other-type", HOLD + "duration = 1\ndisplacement = [0.01, 0, 0]\n",
     ["event 1 (hold)", "unknown field 'displacement'", "allows type, time, duration"], True),
    ("short-vector", PUSH + "displacement = [0.01, 0.02]\n",
     ["'displacement' has 2 numbers; give 3, [x, y, z] in m"], True),
    ("vector-not-array", PUSH + "rotation = 0.3\n",
     ["'rotation' must be a list of 3 numbers", "got the number 0.3"], True),
    ("nan-in-vector", PUSH + "displacement = [nan, 0.0, 0.0]\n",
     ["'displacement[0]' is nan", "finite"], None),
    ("inf-time", PUSH.replace("0.8", "inf") + "displacement = [0.01, 0, 0]\n",
     ["'time' is inf", "finite"], None),
    ("quoted-number", PUSH.replace("0.8", '"0.8"') + "displacement = [0.01, 0, 0]\n",
     ["'time' must be a number (s), got the string '0.8'", "remove the quotes"], True),
    ("bool-number", '[[event]]\ntype = "joint_push"\ntime = 1\njoint = 0\ndelta = true\n',
     ["'delta' must be a number (rad), got the boolean true"], True),
    ("string-in-vector", PUSH + 'displacement = [0.01, "a", 0]\n',
     ["'displacement[1]' must be a number (m)"], True),
    ("negative-joint", '[[event]]\ntype = "joint_push"\ntime = 1\njoint = -1\ndelta = 0.1\n',
     ["joint index -1 is negative", "numbered from 0"], True),
    ("float-joint", '[[event]]\ntype = "joint_push"\ntime = 1\njoint = 2.0\ndelta = 0.1\n',
     ["'joint' must be an integer index (from 0) or a joint name"], None),
    ("empty-joint-name", '[[event]]\ntype = "joint_push"\ntime = 1\njoint = ""\ndelta = 0.1\n',
     ["empty name"], True),
    ("displacement-in-mm", PUSH + "displacement = [30, 0, -20]\n",
     ["certainly a unit mistake", "give metres, not millimetres"], True),
    ("displacement-norm", PUSH + "displacement = [1.5, 1.5, 0.5]\n",
     ["norm of 2.17", "more than 2 m"], None),
    ("rotation-in-degrees", '[[event]]\ntype = "target_shift"\ntime = 1\n'
                            'rotation = [0, 0, 17]\n',
     ["event 1 (target_shift)", "more than 2 pi rad", "give radians, not degrees"], True),
    ("velocity-in-cm", '[[event]]\ntype = "target_motion"\ntime = 1\nduration = 1\n'
                       'velocity = [3, 0, 0]\n', ["give m/s"], True),
    ("joint-delta-degrees", '[[event]]\ntype = "joint_push"\ntime = 1\njoint = 0\n'
                            'delta = 20\n', ["give radians"], True),
    ("noise-in-mm", '[[event]]\ntype = "sensor_noise"\ntime = 0\nduration = 1\n'
                    'position_std = 1\n', ["'position_std' is 1 m", "give metres"], True),
    ("negative-std", '[[event]]\ntype = "sensor_noise"\ntime = 0\nduration = 1\n'
                     'angle_std = -0.01\n', ["standard deviation must be >= 0"], True),
    ("second-event-line", PUSH + "displacement = [0.01, 0, 0]\n\n" + HOLD,
     ["event 2 (hold) at line 6", "missing required field 'duration'"], True),
    ("events-plural", '[[events]]\ntype = "hold"\ntime = 0\nduration = 1\n',
     ["unknown top-level key 'events'", "[[event]] header"], True),
    ("event-single-table", '[event]\ntype = "hold"\ntime = 0\nduration = 1\n',
     ["'event' must be an array of tables", "[[event]] header"], True),
    ("event-not-table", "event = [1, 2]\n", ["event 1 must be a table of fields"], True),
    ("top-level-typo", 'nmae = "x"\n', ["unknown top-level key 'nmae'",
                                        "did you mean 'name'", "name, description, event"],
     True),
    ("name-not-string", "name = 3\n", ["'name' must be a string"], True),
    ("obstacle-flat", '[[event]]\ntype = "obstacle"\ntime = 0\nposition = [0.5, 0, 0]\n'
                      'size = [1, 1, 0]\n', ["event 1 (obstacle)", "edge lengths > 0"], True),
    ("obstacle-no-size", '[[event]]\ntype = "obstacle"\ntime = 0\nposition = [0.5, 0, 0]\n',
     ["missing required field 'size' (m)"], True),
    ("obstacle-in-mm", '[[event]]\ntype = "obstacle"\ntime = 0\nposition = [0.5, 0, 0]\n'
                       'size = [100, 100, 20]\n', ["'size'", "give metres"], True),
    ("description-not-string", "description = [1]\n", ["'description' must be a string"], True),
    ("push-displacement-and-impulse", PUSH + "rotation = [0, 0, 0.1]\n"
                                             "angular_impulse_Nms = [0, 0, 1]\n",
     ["gives both 'rotation' and 'angular_impulse_Nms'", "split it into two push events"],
     True),
    ("impulse-unit-mistake", PUSH + "impulse_Ns = [0, 0, 2000]\n",
     ["'impulse_Ns' has a norm of 2000 N s", "give N s"], True),
    ("impulse-short", PUSH + "angular_impulse_Nms = [0, 1]\n",
     ["'angular_impulse_Nms' has 2 numbers; give 3, [x, y, z] in N m s"], True),
]


@pytest.mark.parametrize(("text", "phrases", "schema_rejects"),
                         [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_scenario(tmp_path: Path, text: str | bytes, phrases: list[str],
                      schema_rejects: bool | None) -> None:
    path = write(tmp_path, text, "bad-scenario.toml")
    with pytest.raises(DsmpError) as info:
        load_scenario(path)
    message = str(info.value)
    assert "bad-scenario.toml" in message and info.value.path == str(path)
    assert "\n" not in message
    for phrase in phrases:
        assert phrase in info.value.message, (phrase, message)
    if schema_rejects:
        assert not VALIDATOR.is_valid(tomllib.loads(text)), message


def test_bad_case_count() -> None:
    assert len(BAD) >= 15


def test_missing_file_and_directory(tmp_path: Path) -> None:
    with pytest.raises(DsmpError, match=r"nope\.toml: no such file; give the path"):
        load_scenario(tmp_path / "nope.toml")
    with pytest.raises(DsmpError, match="is a directory"):
        load_scenario(tmp_path)


def test_utf8_bom_is_accepted(tmp_path: Path) -> None:
    s = load_scenario(write(tmp_path, '\ufeffname = "bom"\n'.encode()))
    assert s.name == "bom"


def test_scenario_from_dict_rejects_like_the_file() -> None:
    with pytest.raises(DsmpError, match="event 1 \\(hold\\): missing required field"):
        scenario_from_dict({"event": [{"type": "hold", "time": 1.0}]}, source="memory")
    with pytest.raises(TypeError):
        Scenario("s", events=({"type": "hold"},))  # type: ignore[arg-type]


def test_an_event_after_the_rollouts_end_is_one_warning_and_the_rollout_runs(
        sample_files, tmp_path: Path, capsys) -> None:
    """A rollout cut short on purpose (or a time in the wrong unit): the events past its end
    do not happen, and one ``warning:`` line says which, naming the file."""
    from conftest import run_cli

    late = tmp_path / "late.toml"
    late.write_text('[[event]]\ntype = "push"\ntime = 0.1\ndisplacement = [0.01, 0.0, 0.0]\n'
                    '[[event]]\ntype = "hold"\ntime = 50.0\nduration = 0.1\n')
    out = tmp_path / "rollout.h5"
    assert run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", "none",
                    "--duration", "0.2", "--scenario", late, "-o", out]) == 0
    warned = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("warning:")]
    assert warned == [f"warning: {late}: hold at t = 50 s start(s) after the rollout ends "
                      "(--duration 0.2 s) and will not happen"], warned
    assert out.exists()
