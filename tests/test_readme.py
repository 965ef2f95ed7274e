"""The README is a working tutorial: its ``sh`` and ``python`` blocks run, in order, in a fresh
folder holding a copy of the sample data, and each succeeds; the figures it states for them
are the ones the tool prints."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

from conftest import ROOT

FENCE = re.compile(r"^```(\w+)\n(.*?)^```", re.MULTILINE | re.DOTALL)


def readme_blocks() -> list[tuple[str, str]]:
    """``(language, text)`` of the README's fenced blocks, in order."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    return [(m.group(1), m.group(2)) for m in FENCE.finditer(text)]


def test_every_readme_command_block_runs_in_order(tmp_path: Path) -> None:
    blocks = [(lang, body) for lang, body in readme_blocks() if lang in ("sh", "python")]
    assert len(blocks) >= 8  # the tutorial is there
    shutil.copytree(ROOT / "sample_data", tmp_path / "sample_data",
                    ignore=shutil.ignore_patterns("*.py", "__pycache__"))
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}"
               f"{os.environ.get('PATH', '')}", MPLBACKEND="Agg")
    printed: dict[str, str] = {}
    for lang, body in blocks:
        if lang == "python":
            commands = [[sys.executable, "-c", body]]
        else:
            lines = [ln.split("   #")[0].strip() for ln in body.splitlines()]
            commands = [["bash", "-c", ln] for ln in lines if ln and not ln.startswith("#")]
        for command in commands:
            result = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True,
                                    text=True, timeout=300)
            output = result.stdout[-2000:] + result.stderr[-2000:]
            assert result.returncode == 0, f"{command[-1][:200]}\n{output}"
            printed[command[-1]] = result.stdout + result.stderr
    # the Python example converges
    python_out = printed[next(b for lang, b in blocks if lang == "python" and "integrate(x0" in b)]
    millimetres, degrees = (float(v) for v in re.findall(r"([\d.]+) (?:mm|deg)", python_out))
    assert millimetres <= 1.0 and degrees <= 1.0, python_out
    # the Python API example reaches the target
    api_out = printed[next(b for lang, b in blocks if lang == "python" and "Controller" in b)]
    assert float(re.findall(r"([\d.]+) mm from the target", api_out)[0]) <= 2.0, api_out
    # the model-size figure stated beside the inspect example is the one inspect prints
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    stated = re.search(r"([\d,]+) bytes of parameters against ([\d,]+) bytes of .*?\(([\d.]+)x",
                       readme, re.DOTALL)
    assert stated is not None
    shown = next(v for k, v in printed.items() if k.startswith("dsmp inspect"))
    got = re.search(r"parameters (\d+) bytes vs demonstrations (\d+) bytes \(([\d.]+)x", shown)
    assert got is not None, shown
    assert [stated.group(i).replace(",", "") for i in (1, 2, 3)] == list(got.groups()), shown
    # the held-out evaluation's row stated in the README is the one evaluate prints
    held_out = next(v for k, v in printed.items()
                    if k.startswith("dsmp evaluate tutorial/held_out"))
    stated_row = re.search(r"^(tutorial/held_out/rollouts/rollout_000\.h5 .*)$", readme,
                           re.MULTILINE)
    assert stated_row is not None
    rows = [ln.split() for ln in held_out.splitlines() if ln.startswith("tutorial/held_out")]
    assert rows and rows[0] == stated_row.group(1).split(), held_out
