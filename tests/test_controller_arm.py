"""The generated C code on ARM (docs/design.md §3, *C code*): cross-compiled for 32-bit ARM hard float
(arm-linux-gnueabihf-gcc) and AArch64 (aarch64-linux-gnu-gcc), its driver run under qemu-user
(qemu-arm / qemu-aarch64 -L /usr/<triple>) against the Python runtime:

* double precision over the test manoeuvres of tests/test_controller_codegen.py: the inputs to 1e-9,
  the same refusals, fallbacks and clipping (:func:`test_controller_codegen.compare`);
* float32: on the δ sample of :mod:`tbmpc_cli.controller.precision` the inputs within the δ that
  controller.json states, with no reset refused by one law and accepted by the other and no fallback;
  over the manoeuvre the same refusals and fallbacks as the host's float32 build.

Without the cross compilers or qemu-user a test skips naming the packages (CI installs them: .ci/run).
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import controller_helpers as h
import test_controller_codegen as tc
from tbmpc_cli.controller.precision import measure_delta
from tbmpc_cli.core.config import load_config
from tbmpc_cli.stages.export import export_controller, generate_c_code, load_controller

MAKE = shutil.which("make")
TARGETS = {  # triple: (compiler, qemu, apt packages)
    "arm-linux-gnueabihf": ("arm-linux-gnueabihf-gcc", "qemu-arm", "gcc-arm-linux-gnueabihf qemu-user"),
    "aarch64-linux-gnu": ("aarch64-linux-gnu-gcc", "qemu-aarch64", "gcc-aarch64-linux-gnu qemu-user"),
}
DEMO = h.ROOT / "build" / "demo"


def tools(triple: str) -> tuple[str, list[str]]:
    """(the cross compiler, the qemu command prefix), or skip naming what to install."""
    cc, qemu, pkgs = TARGETS[triple]
    cc_path, qemu_path = shutil.which(cc), shutil.which(qemu)
    if cc_path is None or qemu_path is None or MAKE is None or not Path(f"/usr/{triple}").is_dir():
        pytest.skip(f"needs {cc}, {qemu} and /usr/{triple} (apt-get install -y {pkgs})")
    return cc_path, [qemu_path, "-L", f"/usr/{triple}"]


def cross_build(art, folder: Path, cc: str, precision: str | None = None) -> Path:
    """The generated code built with the cross compiler (portable flags: no -march=native)."""
    from tbmpc_cli.controller.codegen import c_sources

    folder.mkdir(parents=True, exist_ok=True)
    for rel, data in c_sources(art, precision).items():
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        (folder / rel).write_bytes(data)
    r = subprocess.run([MAKE, "-s", "-j2", f"CC={cc}", "CFLAGS=-O2", "tbmpc_driver"], cwd=folder,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    return folder / "tbmpc_driver"


def qdrive(prefix: list[str], exe: Path, cmds: list[str], axis: str = "x") -> list[list[str]]:
    r = subprocess.run([*prefix, str(exe), axis], input="\n".join(cmds) + "\n", capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    return [ln.split() for ln in r.stdout.splitlines()]


@pytest.mark.parametrize("triple", list(TARGETS))
@pytest.mark.parametrize("law", tc.LAWS)
def test_double_precision_on_arm_equals_the_python_runtime(tmp_path, triple, law):
    cc, prefix = tools(triple)
    art = tc.law_artifact(law)
    exe = cross_build(art, tmp_path / "c", cc)
    arch = subprocess.run(["file", str(exe)], capture_output=True, text=True).stdout if shutil.which("file") else ""
    assert not arch or ("ARM" in arch or "aarch64" in arch), arch
    cmds, codes, py = tc.manoeuvre(art, 600, seed={"tracking": 1, "paper": 2}[law])
    tc.compare(qdrive(prefix, exe, cmds), codes, py)  # U, Ū, X̄ to 1e-9; refusals, fallbacks, clipping equal


@pytest.fixture(scope="module")
def f32_art(tmp_path_factory):
    if not (DEMO / "sets.json").is_file():
        pytest.skip("needs the demo's design: run `make demo` first")
    if shutil.which("cc") is None and shutil.which("gcc") is None:
        pytest.skip("needs a host C compiler (the float32 export measures δ on the host)")
    root = tmp_path_factory.mktemp("arm32")
    out = root / "controller.json"
    export_controller(DEMO / "sets.json", load_config(h.ROOT / "pipelines" / "ardrone2.yaml"), out, root / "c",
                      precision="float32")
    tc.make(root / "c")
    return load_controller(out).without_time_limit(), root / "c"


@pytest.mark.parametrize("triple", list(TARGETS))
def test_float32_on_arm_is_within_delta_with_the_same_refusals_and_fallbacks(f32_art, tmp_path, triple):
    cc, prefix = tools(triple)
    art, host = f32_art
    exe = cross_build(art, tmp_path / "c", cc)
    sample = measure_delta(art, [*prefix, str(exe)], n=300, seed=5)
    assert sample.steps > 1000 and sample.refusals_differ == 0
    assert sample.fallbacks_c == sample.fallbacks_py == 0
    assert 0 < sample.max_du <= art.c_code.delta
    # the manoeuvre (the runtime's states): the ARM build refuses, falls back and clips as the host's
    cmds, codes, _ = tc.manoeuvre(art, 600, seed=3)
    arm, x86 = qdrive(prefix, exe, cmds), tc.drive(host, cmds)
    assert [ln[:2] for ln in arm if ln[0] == "ref"] == [ln[:2] for ln in x86 if ln[0] == "ref"]
    assert [int(ln[1]) for ln in arm if ln[0] == "ref"] == codes
    a = np.array([[float(v) for v in ln[2:]] for ln in arm if ln[0] == "step"])
    b = np.array([[float(v) for v in ln[2:]] for ln in x86 if ln[0] == "step"])
    np.testing.assert_array_equal(a[:, [5, 8]], b[:, [5, 8]])  # fallback, clipped
    assert np.abs(a[:, 0] - b[:, 0]).max() <= art.c_code.delta
