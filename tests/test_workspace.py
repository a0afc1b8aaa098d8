"""The workspace builds with colcon and its installed executables run on their own."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_colcon_build_yields_runnable_node_executables(tmp_path: Path) -> None:
    colcon = shutil.which("colcon", path=str(Path(sys.executable).parent))
    assert colcon, "colcon is not installed in the environment (requirements/dev.txt)"
    result = subprocess.run(
        [colcon, "--log-base", str(tmp_path / "log"), "build", "--base-paths", str(ROOT / "src"),
         "--build-base", str(tmp_path / "build"), "--install-base", str(tmp_path / "install"),
         "--metas", str(ROOT / "colcon.meta")],
        cwd=tmp_path, capture_output=True, text=True, check=False, timeout=300,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    install = tmp_path / "install"
    packages = sorted(p.name for p in (ROOT / "src").iterdir() if (p / "package.xml").is_file())
    for pkg in packages:
        assert (install / pkg / "share" / "ament_index" / "resource_index" / "packages" / pkg).is_file()
    assert (install / "pliant_core" / "share" / "pliant_core" / "msg_definitions" / "contract.yaml").is_file()
    exe = install / "pliant_nodes" / "lib" / "pliant_nodes" / "pliant_probe"
    assert exe.is_file() and os.access(exe, os.X_OK)

    # What sourcing install/setup.sh does, reduced to the two variables that matter here.
    site = [str(p) for p in install.glob("*/lib/python3*/site-packages")]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(site), ROS_DOMAIN_ID="101",
               AMENT_PREFIX_PATH=os.pathsep.join(str(install / p) for p in packages),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PLIANT_ROOT="")
    env.pop("PLIANT_CONTRACT", None)
    run = subprocess.run(
        [str(exe), "--ros-args", "-p", "exit_after_s:=0.3", "-p", "rate_hz:=20.0"],
        cwd=tmp_path, env=env, capture_output=True, text=True, check=False, timeout=60,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    assert "probe up" in run.stdout + run.stderr
    where = subprocess.run(
        [sys.executable, "-c", "import pliant_core.contract as c; print(c.__file__); print(c.default_contract_path())"],
        cwd=tmp_path, env=env, capture_output=True, text=True, check=True,
    ).stdout.split()
    assert where[0].startswith(str(install)), where
    assert where[1].startswith(str(install)), where
