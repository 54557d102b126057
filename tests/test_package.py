"""tbmpc as a real package: what a wheel (``python -m build``, the same build as a git-URL install)
holds and that, installed into a fresh venv outside the clone, it runs a user's first commands.

The shipped pipeline configs of ``pipelines/`` are the templates of ``tbmpc inspect --write-config``;
pyproject.toml ships them as the package ``tbmpc_cli.templates`` (docs/design.md §5, *Starter config*),
so a wheel carries the very files of the clone.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from tbmpc_cli.stages.inspect import DEFAULT_TEMPLATE, PX4_TEMPLATE

ROOT = Path(__file__).resolve().parents[1]
LOGS = sorted((ROOT / "data").glob("*.mcap"))


def _setuptools_config() -> dict:
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]


def _package_folder(name: str, package_dir: dict[str, str]) -> Path:
    if name in package_dir:
        return ROOT / package_dir[name]
    return ROOT.joinpath(*name.split("."))


def test_every_package_folder_is_in_the_wheel() -> None:
    """pyproject.toml names its packages (one of them is pipelines/): every folder of tbmpc_cli with
    Python code is one, and every one listed exists, so no module is left out of a wheel."""
    st = _setuptools_config()
    packages, package_dir = set(st["packages"]), st["package-dir"]
    with_code = {".".join(d.relative_to(ROOT).parts) for d in (ROOT / "tbmpc_cli").rglob("*")
                 if d.is_dir() and "__pycache__" not in d.parts and any(d.glob("*.py"))}
    assert with_code | {"tbmpc_cli"} <= packages, sorted(with_code - packages)
    for name in packages:
        assert _package_folder(name, package_dir).is_dir(), name
    assert package_dir == {"tbmpc_cli.templates": "pipelines"}
    assert st["package-data"]["tbmpc_cli.templates"] == ["*.yaml"]


def test_the_templates_are_the_pipelines_of_the_clone() -> None:
    """In a clone (and an editable install) the templates of inspect --write-config are pipelines/*.yaml."""
    assert DEFAULT_TEMPLATE == ROOT / "pipelines" / "ardrone2.yaml" and DEFAULT_TEMPLATE.is_file()
    assert PX4_TEMPLATE == ROOT / "pipelines" / "px4.yaml" and PX4_TEMPLATE.is_file()


def _copy_source(dst: Path) -> Path:
    """The clone's files as a user's checkout has them (no venv, build output or caches)."""
    skip = shutil.ignore_patterns(".git", ".venv", "build", "*.egg-info", "__pycache__", ".pytest_cache",
                                  ".hypothesis", "*.pyc")
    shutil.copytree(ROOT, dst, ignore=skip)
    return dst


def _run(argv: list[str | Path], cwd: Path, env: dict[str, str], timeout: float = 240) -> subprocess.CompletedProcess:
    p = subprocess.run([str(a) for a in argv], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, (argv, p.stdout[-2000:], p.stderr[-2000:])
    return p


@pytest.mark.slow
def test_a_wheel_in_a_fresh_venv_runs_inspect_run_and_report(tmp_path: Path) -> None:
    """Build the wheel, install it (no dependencies: they come from this venv's site-packages) into a
    venv outside the clone, and run what a new user runs first on the sample logs: inspect
    --write-config, run, report. Nothing may come from the clone."""
    pytest.importorskip("build")
    src = _copy_source(tmp_path / "src")
    dist = tmp_path / "dist"
    _run([sys.executable, "-m", "build", "--wheel", "--outdir", dist, src], tmp_path, dict(os.environ))
    (wheel,) = dist.glob("tbmpc-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    assert {"tbmpc_cli/templates/ardrone2.yaml", "tbmpc_cli/templates/px4.yaml",
            "tbmpc_cli/controller/c/tbmpc_controller.c"} <= names
    assert not [n for n in names if n.startswith(("pipelines/", "tests/", "data/"))]
    for name in ("ardrone2.yaml", "px4.yaml"):  # the very files of pipelines/
        assert zipfile.ZipFile(wheel).read(f"tbmpc_cli/templates/{name}") == (ROOT / "pipelines" / name).read_bytes()

    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv], tmp_path, dict(os.environ))
    py = venv / "bin" / "python"
    site = Path(_run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp_path,
                     dict(os.environ)).stdout.strip())
    (site / "tbmpc_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")  # numpy, scipy, ... of this venv
    _run([sys.executable, "-m", "pip", "--python", py, "install", "--no-deps", "--no-index", "--quiet", wheel],
         tmp_path, dict(os.environ))

    work = tmp_path / "user"
    (work / "logs").mkdir(parents=True)
    for log in LOGS:
        shutil.copy2(log, work / "logs" / log.name)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    where = _run([py, "-c", "import tbmpc_cli; print(tbmpc_cli.__file__)"], work, env).stdout.strip()
    assert Path(where).is_relative_to(venv), where  # the installed wheel, not the clone
    tbmpc = venv / "bin" / "tbmpc"
    _run([tbmpc, "inspect", *[f"logs/{log.name}" for log in LOGS], "--write-config", "my.yaml"], work, env)
    assert "logs/" in (work / "my.yaml").read_text()
    _run([tbmpc, "run", "my.yaml", "-o", "build", "-q"], work, env)
    _run([tbmpc, "report", "build", "-o", "build/again.md"], work, env)
    for name in ("controller.json", "replay.json", "report.html", "again.md", "again.html"):
        assert (work / "build" / name).is_file(), name
    assert not (ROOT / "pipelines" / "my.yaml").exists()
