"""``dsmp replay``: one self-contained, offline page whose scene is the rollout's.

The page's scene is decoded here the way meshcat's viewer reads it (base64, msgpack) and
compared with the rollout and Pinocchio's forward kinematics; where a headless Chromium is
installed the page is also loaded, and shown to animate and to put the hand where the
rollout has it.
"""

from __future__ import annotations

import base64
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from conftest import SAMPLE, run_captured, run_cli

pytest.importorskip("meshcat", reason="dsmp replay needs the sim extra")
import umsgpack

from dsmp.formats.rollout import read_rollout
from dsmp.replay import (
    DEFAULT_FPS,
    MAX_PATH_POINTS,
    frame_indices,
    path_indices,
    simplify_mesh,
)

SCENARIOS = SAMPLE / "scenarios"
F32 = 1e-5  # the page's numbers are float32 (metres: 10 micrometres)


@pytest.fixture(scope="module")
def rollouts(sample_files, tmp_path_factory) -> dict[str, Path]:
    """Short rollouts: the KATANA pushed (no meshes: drawn from its links), the HOAP-3 arm
    held, the UR5 pushed (collision meshes), the ideal end effector."""
    out = tmp_path_factory.mktemp("replay-rollouts")
    katana = sample_files["katana_brick"]["model"]
    hoap3 = sample_files["hoap3_grasp"]["model"]
    runs = {"katana": (katana, "katana", "push.toml"), "hoap3": (hoap3, "hoap3-arm", "hold.toml"),
            "ur5": (katana, "ur5", "push.toml"), "ideal": (katana, "none", "push.toml")}
    files = {}
    for name, (model, robot, scenario) in runs.items():
        files[name] = out / f"{name}.h5"
        assert run_cli(["reproduce", model, "--robot", robot, "--scenario",
                        SCENARIOS / scenario, "--duration", "2.5", "-o", files[name]]) == 0
    return files


def page_of(args: list[Any], out: Path, capsys: pytest.CaptureFixture[str]) -> str:
    code, stdout, stderr = run_captured(["replay", *args, "-o", out], capsys)
    assert code == 0, stderr
    assert stdout == "" and "wrote" in stderr
    return out.read_text(encoding="utf-8")


def script_json(page: str, element: str) -> Any:
    match = re.search(rf'<script type="application/json" id="{element}">(.*?)</script>', page,
                      re.DOTALL)
    assert match is not None, element
    return json.loads(match.group(1).replace("<\\/", "</"))


def _decode(value: Any) -> Any:
    """msgpack's typed-array extensions (meshcat's viewer reads them so) as numpy arrays."""
    if isinstance(value, umsgpack.Ext):
        dtype = {0x17: np.float32, 0x14: np.uint16, 0x16: np.uint32, 0x12: np.uint8}[value.type]
        return np.frombuffer(value.data, dtype=dtype)
    if isinstance(value, dict):
        return {k: _decode(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_decode(v) for v in value]
    return value


def commands(page: str) -> list[dict[str, Any]]:
    return [_decode(umsgpack.unpackb(base64.b64decode(b)))
            for b in script_json(page, "dsmp-commands")]


def clips(page: str) -> dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """``{path: {track: (times, values (k, width))}}`` of the page's animation."""
    animation = [c for c in commands(page) if c["type"] == "set_animation"]
    assert len(animation) == 1
    out = {}
    for a in animation[0]["animations"]:
        tracks = {}
        for t in a["clip"]["tracks"]:
            times = t["times"]
            tracks[t["name"].lstrip(".")] = (times, t["values"].reshape(len(times), -1))
        out[a["path"]] = tracks
    return out


def objects(page: str) -> dict[str, dict[str, Any]]:
    return {c["path"]: c["object"] for c in commands(page) if c["type"] == "set_object"}


# --------------------------------------------------------------------------------------------
# the page is one file, offline
# --------------------------------------------------------------------------------------------

NETWORK = re.compile(r"""(?:src|href)\s*=\s*["']?\s*(?:https?:)?//|<script[^>]*\ssrc\s*=|"""
                     r"""<link\b|@import|url\(\s*["']?(?:https?:)?//""", re.IGNORECASE)


def test_the_page_is_one_file_without_a_network_resource(rollouts, sample_files, tmp_path,
                                                         capsys) -> None:
    out = tmp_path / "site"
    out.mkdir()
    page = page_of([rollouts["katana"], "--dataset", sample_files["katana_brick"]["dataset"]],
                   out / "replay.html", capsys)
    assert [p.name for p in out.iterdir()] == ["replay.html"]  # nothing beside it
    assert page.startswith("<!DOCTYPE html>") and page.rstrip().endswith("</html>")
    assert NETWORK.search(page) is None, NETWORK.search(page)
    assert "new WebSocket" not in page.split("</script>")[-2]  # the page's own script
    assert "MeshCat.Viewer" in page and 'id="dsmp-slider"' in page and 'id="dsmp-play"' in page
    assert len(page.encode()) < 1.5e6  # the viewer script (~0.85 MB) and a little scene


# --------------------------------------------------------------------------------------------
# the scene is the rollout's
# --------------------------------------------------------------------------------------------

def _fk(robot: str, q: np.ndarray) -> list[np.ndarray]:
    """``oMi`` of every joint from Pinocchio directly."""
    import pinocchio as pin

    from dsmp.robots import load_robot

    arm = load_robot(robot)
    data = arm.model.createData()
    pin.forwardKinematics(arm.model, data, q)
    return [np.asarray(data.oMi[j].homogeneous) for j in range(arm.model.njoints)]


def _quat_matrix(xyzw: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(np.asarray(xyzw, float)).as_matrix()


@pytest.mark.parametrize("name", ["katana", "ur5"])
def test_the_scene_is_the_rollout(rollouts, tmp_path, capsys, name) -> None:
    page = page_of([rollouts[name]], tmp_path / "replay.html", capsys)
    arrays, attrs = read_rollout(rollouts[name])
    meta = script_json(page, "dsmp-replay")
    animation = clips(page)
    t = arrays["time"]
    instants = [e["applied_at"] for e in attrs["events"] if not e.get("duration")]
    idx = frame_indices(t, DEFAULT_FPS, instants)
    # the frame count: one key per 1/fps (plus the samples either side of each push)
    assert meta["rollouts"][0]["frames"] == meta["frames"] == len(idx)
    assert len(idx) >= round((t[-1] - t[0]) * DEFAULT_FPS) + 1
    assert len(idx) <= round((t[-1] - t[0]) * DEFAULT_FPS) + 1 + 2 * len(instants)
    assert meta["duration"] == pytest.approx(t[-1] - t[0])
    # the end-effector path drawn is the rollout's (every step, or strided for a long one)
    path = objects(page)["/dsmp/rollout0/path"]
    drawn = path["geometries"][0]["data"]["attributes"]["position"]["array"].reshape(-1, 3)
    steps = path_indices(t, instants)
    assert steps[0] == 0 and steps[-1] == len(t) - 1
    assert min(len(t), MAX_PATH_POINTS // 2) <= len(steps) <= MAX_PATH_POINTS + 4
    np.testing.assert_allclose(drawn, arrays["ee_position"][steps], atol=F32)
    # the tool's keys: the rollout's hand at the frame times
    times, positions = animation["/dsmp/rollout0/tool"]["position"]
    np.testing.assert_allclose(times, t[idx] - t[0], atol=F32)
    np.testing.assert_allclose(positions, arrays["ee_position"][idx], atol=F32)
    # the target's keys
    np.testing.assert_allclose(animation["/dsmp/rollout0/target"]["position"][1],
                               arrays["target_position"][idx], atol=F32)
    # every joint's pose at a frame is Pinocchio's forward kinematics of q there
    joints = {int(p.rsplit("/j", 1)[1]): tracks for p, tracks in animation.items()
              if "/arm/j" in p}
    assert joints
    for k in (0, len(idx) // 2, len(idx) - 1):
        placements = _fk(attrs["robot"], arrays["q"][idx[k]])
        for j, tracks in joints.items():
            np.testing.assert_allclose(tracks["position"][1][k], placements[j][:3, 3], atol=F32)
            np.testing.assert_allclose(_quat_matrix(tracks["quaternion"][1][k]),
                                       placements[j][:3, :3], atol=1e-5)
    # the pushes are marked where the hand was when they came
    for k, event in enumerate(attrs["events"]):
        marks = [c for c in commands(page) if c["type"] == "set_transform"
                 and c["path"] == f"/dsmp/rollout0/events/e{k}/mark"]
        i = int(np.searchsorted(t, event["applied_at"]))
        np.testing.assert_allclose(np.reshape(marks[0]["matrix"], (4, 4)).T[:3, 3],
                                   arrays["ee_position"][max(i - 1, 0)], atol=1e-9)
    assert [e["type"] for e in meta["rollouts"][0]["events"]] == ["push", "push"]


def test_the_arms_are_drawn(rollouts, tmp_path, capsys) -> None:
    """The UR5 from its URDF's meshes (within the triangle budget), the KATANA from its links,
    the ideal end effector as its frame alone."""
    page = page_of([rollouts["ur5"], rollouts["katana"], rollouts["ideal"]],
                   tmp_path / "replay.html", capsys)
    meta = script_json(page, "dsmp-replay")
    assert [r["drawn"] for r in meta["rollouts"]] == ["collision meshes", "links",
                                                      "end effector"]
    shapes: dict[int, list[str]] = {0: [], 1: [], 2: []}
    triangles = 0
    for path, obj in objects(page).items():
        m = re.match(r"/dsmp/rollout(\d)/arm/", path)
        if m:
            geometry = obj["geometries"][0]
            shapes[int(m.group(1))].append(geometry["type"])
            if geometry["type"] == "BufferGeometry":
                triangles += len(geometry["data"]["index"]["array"]) // 3
    assert shapes[0].count("BufferGeometry") >= 6  # a mesh a link (and the URDF's boxes)
    assert shapes[1] and set(shapes[1]) == {"CylinderGeometry"}
    assert shapes[2] == []
    assert 1000 < triangles <= 20_000
    # side by side: the second rollout one spacing over
    offsets = [np.array(r["offset"]) for r in meta["rollouts"]]
    assert len({tuple(o) for o in offsets}) == 3


def test_several_rollouts_overlaid_or_from_a_sweep_folder(rollouts, sample_files, tmp_path,
                                                          capsys) -> None:
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    for name in ("katana", "hoap3"):
        shutil.copy(rollouts[name], sweep / f"rollout_{name}.h5")
    page = page_of([sweep, "--layout", "overlay", "--fps", "10", "--dataset",
                    sample_files["katana_brick"]["dataset"]], tmp_path / "replay.html", capsys)
    meta = script_json(page, "dsmp-replay")
    assert [r["label"] for r in meta["rollouts"]] == ["sweep/rollout_hoap3.h5",
                                                        "sweep/rollout_katana.h5"]
    assert all(r["offset"] == [0.0, 0.0, 0.0] for r in meta["rollouts"])
    assert meta["fps"] == 10 and meta["layout"] == "overlay"
    # the demonstrations once (overlaid), each in the target frame
    demos = [p for p in objects(page) if "/demonstrations/" in p]
    assert len(demos) == meta["dataset"] == 4
    assert all(p.startswith("/dsmp/rollout0/target/") for p in demos)
    assert [e["type"] for e in meta["rollouts"][0]["events"]] == ["hold", "hold"]
    assert all(e["end"] > e["start"] for e in meta["rollouts"][0]["events"])


def test_the_page_is_deterministic(rollouts, tmp_path, capsys) -> None:
    a = page_of([rollouts["katana"]], tmp_path / "a.html", capsys)
    b = page_of([rollouts["katana"]], tmp_path / "b.html", capsys)
    assert a == b


def test_simplify_mesh_keeps_the_budget_and_the_shape() -> None:
    # a finely tessellated sphere
    n = 80
    theta, phi = np.meshgrid(np.linspace(0, np.pi, n), np.linspace(0, 2 * np.pi, 2 * n))
    v = np.column_stack([np.sin(theta).ravel() * np.cos(phi).ravel(),
                         np.sin(theta).ravel() * np.sin(phi).ravel(), np.cos(theta).ravel()])
    rows, cols = theta.shape
    f = []
    for i in range(rows - 1):
        for j in range(cols - 1):
            a, b, c, d = i * cols + j, i * cols + j + 1, (i + 1) * cols + j, (i + 1) * cols + j + 1
            f += [[a, b, d], [a, d, c]]
    faces = np.array(f)
    small_v, small_f = simplify_mesh(v, faces, 1000)
    assert 0 < len(small_f) <= 1000
    assert small_f.max() < len(small_v)
    np.testing.assert_allclose(np.linalg.norm(small_v, axis=1), 1.0, atol=0.1)
    _, same_f = simplify_mesh(v, faces, 10 * len(faces))
    assert len(same_f) <= len(faces)


# --------------------------------------------------------------------------------------------
# in a browser
# --------------------------------------------------------------------------------------------

BROWSERS = ("chromium-headless-shell", "chromium", "chromium-browser", "google-chrome")


def _browser() -> str | None:
    return next((b for b in map(shutil.which, BROWSERS) if b), None)


def _probe(browser: str, page: Path, fragment: str) -> dict[str, Any]:
    result = subprocess.run(
        [browser, "--headless", "--no-sandbox", "--enable-unsafe-swiftshader",
         "--use-angle=swiftshader", "--window-size=800,600", "--virtual-time-budget=8000",
         "--enable-logging=stderr", "--v=0", "--dump-dom",
         f"{page.resolve().as_uri()}#{fragment}"],
        capture_output=True, text=True, timeout=120)
    found = re.search(r'<pre id="dsmp-probe">([^<]*)</pre>', result.stdout)
    assert found is not None, result.stderr[-2000:]
    errors = [line for line in result.stderr.splitlines() if ":CONSOLE" in line
              and ("Uncaught" in line or "rror" in line)]
    assert not errors, errors  # the page's scripts ran without an error
    return json.loads(found.group(1))


@pytest.mark.skipif(_browser() is None, reason="no headless Chromium installed")
def test_the_page_loads_and_animates_in_a_browser(rollouts, tmp_path, capsys) -> None:
    browser = _browser()
    assert browser is not None
    out = tmp_path / "replay.html"
    page_of([rollouts["katana"]], out, capsys)
    arrays, _ = read_rollout(rollouts["katana"])
    t = arrays["time"]
    # paused at 1 s: the hand where the rollout has it then
    at = _probe(browser, out, "t=1.0&probe=500")
    assert at["t"] == pytest.approx(1.0) and at["playing"] is False
    i = int(np.argmin(np.abs(t - (t[0] + 1.0))))
    np.testing.assert_allclose(at["tools"][0], arrays["ee_position"][i], atol=2e-3)
    # opened without a time, it plays: later the hand has moved along the path
    played = _probe(browser, out, "probe=3000")
    assert played["t"] > 0.1
    start = _probe(browser, out, "t=0&probe=300")
    assert np.linalg.norm(np.subtract(played["tools"][0], start["tools"][0])) > 1e-3


# --------------------------------------------------------------------------------------------
# mistakes: one error line, nothing written
# --------------------------------------------------------------------------------------------

def assert_user_error(args: list[Any], out: Path, capsys, *phrases: str) -> str:
    code, stdout, stderr = run_captured(["replay", *args, "-o", out], capsys)
    assert code != 0 and stdout == ""
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), stderr
    for phrase in phrases:
        assert phrase in lines[0], lines[0]
    assert not out.exists()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}")]
    return lines[0]


def test_a_file_that_is_not_a_rollout(sample_files, tmp_path, capsys) -> None:
    dataset = sample_files["katana_brick"]["dataset"]
    assert_user_error([dataset], tmp_path / "replay.html", capsys, str(dataset),
                      "not a rollout", "dsmp reproduce")
    text = tmp_path / "notes.h5"
    text.write_text("hello\n")
    assert_user_error([text], tmp_path / "replay.html", capsys, str(text), "not an HDF5 file")


def test_a_missing_file_or_empty_folder(tmp_path, capsys) -> None:
    assert_user_error([tmp_path / "nothere.h5"], tmp_path / "replay.html", capsys,
                      "nothere.h5", "no such file", "dsmp reproduce")
    empty = tmp_path / "empty"
    empty.mkdir()
    assert_user_error([empty], tmp_path / "replay.html", capsys, "empty", "dsmp reproduce")


def test_a_rollout_whose_robot_cannot_be_found(rollouts, tmp_path, capsys) -> None:
    moved = tmp_path / "moved.h5"
    shutil.copy(rollouts["katana"], moved)
    with h5py.File(moved, "a") as f:
        f.attrs["robot"] = "/somewhere/else/arm.urdf"
    assert_user_error([moved], tmp_path / "replay.html", capsys, str(moved), "--robot-urdf")
    with h5py.File(moved, "a") as f:
        f.attrs["robot"] = "hoap3-arm"  # a named arm with fewer joints than the rollout's q
        f.attrs["ee_frame"] = "hoap3_hand"
    assert_user_error([moved], tmp_path / "replay.html", capsys, str(moved), "nq")


def test_an_existing_output_needs_force(rollouts, tmp_path, capsys) -> None:
    out = tmp_path / "replay.html"
    out.write_text("old")
    code, _, stderr = run_captured(["replay", rollouts["katana"], "-o", out], capsys)
    assert code != 0 and "--force" in stderr and out.read_text() == "old"


def test_without_meshcat_one_line_names_the_extra(rollouts, tmp_path, capsys,
                                                  monkeypatch) -> None:
    for name in [m for m in sys.modules if m == "meshcat" or m.startswith("meshcat.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "meshcat", None)  # import meshcat raises ImportError
    line = assert_user_error([rollouts["katana"]], tmp_path / "replay.html", capsys,
                             "meshcat", "pip install 'dsmp[sim]'")
    assert "Traceback" not in line


# --------------------------------------------------------------------------------------------
# dsmp report links each task's replay
# --------------------------------------------------------------------------------------------

def test_report_links_the_replay_of_each_task_folder(rollouts, tmp_path, capsys) -> None:
    task = tmp_path / "tasks" / "katana_brick"
    task.mkdir(parents=True)
    page_of([rollouts["katana"]], task / "replay.html", capsys)
    (tmp_path / "site").mkdir()
    for report, href in ((tmp_path / "tasks" / "report.html", "katana_brick/replay.html"),
                         (tmp_path / "site" / "report.html",
                          "../tasks/katana_brick/replay.html")):
        assert run_cli(["report", task, "-o", report]) == 0
        text = report.read_text(encoding="utf-8")
        assert f'<a href="{href}">replay.html</a>' in text
        assert "1 rollout on katana" in text
        assert "<script" not in text  # the report itself stays script-free
        assert (report.parent / href).resolve() == (task / "replay.html").resolve()
    # a folder without one: no link
    bare = tmp_path / "bare"
    bare.mkdir()
    shutil.copyfile(Path(__file__).parent / "bad_inputs" / "good" / "dataset.h5",
                    bare / "dataset.h5")
    assert run_cli(["report", bare, "-o", tmp_path / "bare.html"]) == 0
    assert "3-D replay" not in (tmp_path / "bare.html").read_text(encoding="utf-8")


# --------------------------------------------------------------------------------------------
# every arm replays
# --------------------------------------------------------------------------------------------

def _still_rollout(arm: Any) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """A rollout's arrays of ``arm`` moving from its middle configuration by 0.2 rad."""
    from dsmp.robots import ee_pose, integrate

    times = np.linspace(0.0, 1.0, 51)
    qs = np.array([integrate(arm, arm.q_middle, np.full(arm.nv, 0.2 * s)) for s in times])
    poses = [ee_pose(arm, q) for q in qs]
    p = np.array([pose[0] for pose in poses])
    quat = np.array([pose[1] for pose in poses])
    arrays = {"time": times, "q": qs, "ee_position": p, "ee_quaternion": quat,
              "target_position": np.repeat(p[-1:], len(times), axis=0),
              "target_quaternion": np.repeat(quat[-1:], len(times), axis=0)}
    attrs = {"robot": arm.name, "ee_frame": arm.ee_frame, "events": [],
             "summary": {"converged": True, "final_position_error_m": 0.0}}
    return arrays, attrs


def test_every_registry_arm_replays() -> None:
    from dsmp.replay import ReplayRollout, build_scene
    from dsmp.robots import list_robots, load_robot

    arms = [load_robot(info.name) for info in list_robots() if info.has_model]
    assert {"katana", "hoap3-arm", "ur5", "panda", "kinova", "z1", "xarm7"} <= {
        a.name for a in arms}
    items = []
    for arm in arms:
        arrays, attrs = _still_rollout(arm)
        items.append(ReplayRollout(arm.name, arrays, attrs, arm))
    scene = build_scene(items)
    drawn = {r["robot"]: r["drawn"] for r in scene.meta["rollouts"]}
    assert drawn["katana"] == drawn["hoap3-arm"] == "links"
    assert drawn["ur5"] == drawn["panda"] == "collision meshes"
    animation = next(c for c in scene.commands if c["type"] == "set_animation")
    for i, item in enumerate(items):
        arm = item.robot
        placements = _fk(arm.name, item.arrays["q"][-1])
        paths = [a for a in animation["animations"]
                 if a["path"].startswith(f"/dsmp/rollout{i}/arm/j")]
        assert paths, arm.name
        for a in paths:
            j = int(a["path"].rsplit("/j", 1)[1])
            track = next(t for t in a["clip"]["tracks"] if t["name"] == ".position")
            last = np.frombuffer(track["values"].data, np.float32).reshape(-1, 3)[-1]
            np.testing.assert_allclose(last, placements[j][:3, 3], atol=F32, err_msg=arm.name)
