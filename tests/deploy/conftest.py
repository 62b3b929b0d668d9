"""Helpers of the deployment tests: an offline wheel of the checkout, running the HIL scripts."""

from __future__ import annotations

import base64
import hashlib
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from tests.conftest import ROOT

HIL = ROOT / "deploy" / "hil"


def build_wheel(dest: Path) -> Path:
    """A pure-Python wheel (PEP 427) of the checkout's packages, built without the network.

    The project's build back-end needs a newer setuptools than the test venv has, and fetching one
    would reach the package index; the packages are pure Python, so the wheel is zipped here: the
    ``companion`` and ``sitl_harness`` sources with their package data, and the console scripts of
    ``pyproject.toml``. Dependencies are declared but the tests install with ``--no-deps``.
    """
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    name, version = meta["name"].replace("-", "_"), meta["version"]
    info = f"{name}-{version}.dist-info"
    files: dict[str, bytes] = {}
    for pkg in ("companion", "sitl_harness"):
        for path in sorted((ROOT / pkg).rglob("*")):
            if path.is_file() and "__pycache__" not in path.parts and path.suffix in (".py", ".toml", ".xml"):
                files[path.relative_to(ROOT).as_posix()] = path.read_bytes()
    requires = "".join(f"Requires-Dist: {d}\n" for d in meta["dependencies"])
    files[f"{info}/METADATA"] = (f"Metadata-Version: 2.1\nName: {meta['name']}\nVersion: {version}\n"
                                 f"Requires-Python: {meta['requires-python']}\n{requires}").encode()
    files[f"{info}/WHEEL"] = b"Wheel-Version: 1.0\nGenerator: tests.deploy\nRoot-Is-Purelib: true\nTag: py3-none-any\n"
    files[f"{info}/entry_points.txt"] = ("[console_scripts]\n" + "".join(
        f"{k} = {v}\n" for k, v in meta["scripts"].items())).encode()
    record = [f"{p},sha256={base64.urlsafe_b64encode(hashlib.sha256(d).digest()).rstrip(b'=').decode()},{len(d)}"
              for p, d in files.items()]
    files[f"{info}/RECORD"] = ("\n".join([*record, f"{info}/RECORD,,"]) + "\n").encode()
    wheel = dest / f"{name}-{version}-py3-none-any.whl"
    with zipfile.ZipFile(wheel, "w", zipfile.ZIP_DEFLATED) as z:
        for p, d in files.items():
            z.writestr(p, d)
    return wheel


@pytest.fixture(scope="session")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_wheel(tmp_path_factory.mktemp("wheel"))


def run_hil(script: str, *args: str, timeout_s: float = 90.0) -> subprocess.CompletedProcess[str]:
    """Run ``deploy/hil/<script>`` with the test interpreter; its output and exit status."""
    return subprocess.run([sys.executable, str(HIL / script), *args], capture_output=True, text=True,
                          timeout=timeout_s, cwd=ROOT)
