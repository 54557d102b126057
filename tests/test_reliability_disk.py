"""A full disk, temporary files of killed writers, errors of the machine on the real CLI.

A write that fails on the disk (ENOSPC, EDQUOT) must be one ``error:`` line
naming the file, exit 2, and leave no partial file, no temporary file and no
folder the write created: for a JSON artifact, the C code (whose copy errors
``shutil`` collects into one exception holding every file), the figures of a
replay and the two pages of a report. The full disk is simulated by making the
write functions raise ``OSError(ENOSPC)`` and, where the machine allows it (root
and ``mount -t tmpfs``), by a real 64 KiB tmpfs. A temporary file left by a
``kill -9`` is removed by the next write of the same target.
"""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from robustness_helpers import CONFIG, assert_user_error, digest_tree, invoke, pristine_build, temp_leftovers

from tbmpc_cli.core.artifacts import atomic_path

DS = ("dataset.npz", "dataset.json")


def _enospc(*_: Any, **__: Any) -> None:
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _work(tmp_path: Path, *names: str) -> Path:
    d = tmp_path / "work"
    d.mkdir()
    src = pristine_build()
    for n in names:
        (shutil.copytree if (src / n).is_dir() else shutil.copy2)(src / n, d / n)
    return d


def test_full_disk_on_an_artifact_leaves_the_old_one(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    d = _work(tmp_path, *DS, "model.json")
    before = digest_tree(d)
    monkeypatch.setattr(os, "fsync", _enospc)
    r = invoke("identify", d / "dataset.npz", "--config", CONFIG, "--out", d / "model.json")
    assert_user_error(r, str(d / "model.json"), "no space left on the device")
    assert digest_tree(d) == before and not temp_leftovers(d)


def test_full_disk_removes_the_folders_the_write_made(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    d = _work(tmp_path, *DS)
    out = d / "new" / "deeper" / "model.json"
    monkeypatch.setattr(os, "fsync", _enospc)
    r = invoke("identify", d / "dataset.npz", "--config", CONFIG, "--out", out)
    assert_user_error(r, str(out), "no space left")
    assert not (d / "new").exists()


def test_full_disk_on_the_c_code_is_one_short_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    d = _work(tmp_path, "sets.json", "controller.json")
    before = digest_tree(d)
    real_bytes, real_text = Path.write_bytes, Path.write_text

    def full(real: Any) -> Any:
        def write(self: Path, *a: Any, **k: Any) -> Any:
            if self.is_relative_to(d) and any(q.name.startswith(".c.") for q in self.parents):
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self))
            return real(self, *a, **k)
        return write

    monkeypatch.setattr(Path, "write_bytes", full(real_bytes))
    monkeypatch.setattr(Path, "write_text", full(real_text))
    r = invoke("export", "--sets", d / "sets.json", "--config", CONFIG, "--out", d / "controller.json",
               "--c-code", d / "c")
    line = assert_user_error(r, str(d / "c"), "no space left")
    assert len(line) < 300, line
    assert digest_tree(d) == before and not (d / "c").exists() and not temp_leftovers(d)


def test_a_copy_error_of_many_files_is_summarised() -> None:
    """shutil.copytree gathers every failed file into one shutil.Error (kilobytes as text): the reason of
    the first file and how many more."""
    from tbmpc_cli.core.artifacts import describe_os_error, is_disk_error

    err = shutil.Error([(f"/src/f{i}.c", f"/dst/f{i}.c", f"[Errno 28] No space left on device: '/dst/f{i}.c'")
                        for i in range(120)])
    assert len(str(err)) > 3000 and is_disk_error(err)
    assert describe_os_error(err) == "No space left on device (and 119 more files)"


def test_full_disk_on_the_figures_leaves_no_figures_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from matplotlib.figure import Figure

    d = _work(tmp_path, "validation.mcap", "controller.json", "replay.json")
    before = digest_tree(d)
    monkeypatch.setattr(Figure, "savefig", _enospc)
    r = invoke("replay", d / "validation.mcap", "--controller", d / "controller.json", "--config", CONFIG,
               "--out", d / "replay.json", "--figures", d / "figs")
    assert_user_error(r, str(d / "figs"), "no space left")
    assert not (d / "figs").exists()
    assert digest_tree(d) == before and not temp_leftovers(d)


def test_full_disk_on_the_html_report_leaves_no_new_markdown(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """report.md and report.html are renamed into place together: the HTML write failing leaves the old
    pair (and, into a new folder, neither page)."""
    d = _work(tmp_path, "model.json", "sweep.json", "heatmap.png", "disturbance.json", "sets.json",
              "controller.json", "replay.json", "figures", "report.md", "report.html")
    real = Path.write_text

    def write_text(self: Path, *a: Any, **k: Any) -> int:
        if self.name.startswith(".report.html."):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(self, *a, **k)

    monkeypatch.setattr(Path, "write_text", write_text)
    old = {n: (d / n).read_bytes() for n in ("report.md", "report.html")}
    r = invoke("report", d, "--out", d / "report.md")
    assert_user_error(r, str(d / "report.html"), "cannot write the report", "no space left")
    assert {n: (d / n).read_bytes() for n in old} == old and not temp_leftovers(d)
    fresh = tmp_path / "fresh"
    r = invoke("report", d, "--out", fresh / "report.md")
    assert_user_error(r, str(fresh / "report.html"), "no space left")
    assert not (fresh / "report.md").exists() and not (fresh / "report.html").exists()


def test_machine_errors_reaching_the_command_line_are_exit_2(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """An OSError of a full disk or quota, input nested past the stack, a number beyond the float range:
    wherever they are raised, one line and exit 2 (never 'internal error', exit 3)."""
    import tbmpc_cli.cli.identify as identify_cli

    d = _work(tmp_path, *DS)
    for exc, needles in (
        (OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), "/data/x.json"), ("/data/x.json", "no space left", "free space")),
        (OSError(errno.EDQUOT, os.strerror(errno.EDQUOT), "/data/y.json"), ("/data/y.json", "quota")),
        (RecursionError("maximum recursion depth exceeded"), ("nested too deeply",)),
        (OverflowError("int too large to convert to float"), ("beyond the float range",)),
    ):
        def boom(*a: Any, exc: BaseException = exc, **k: Any) -> None:
            raise exc

        monkeypatch.setattr(identify_cli, "run_identify", boom)
        r = invoke("identify", d / "dataset.npz", "--config", CONFIG, "--out", d / "model.json")
        assert_user_error(r, *needles)


def _tmpfs(where: Path, size: str = "64k") -> bool:
    if os.geteuid() != 0 or not shutil.which("mount"):
        return False
    where.mkdir()
    return subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                          capture_output=True).returncode == 0


def test_a_real_full_disk(tmp_path: Path) -> None:
    """A 64 KiB tmpfs (root only): the replay's figures do not fit; one line, nothing left on the disk."""
    mnt = tmp_path / "small"
    if not _tmpfs(mnt):
        pytest.skip("needs root and mount -t tmpfs")
    try:
        d = _work(tmp_path, "validation.mcap", "controller.json")
        r = invoke("replay", d / "validation.mcap", "--controller", d / "controller.json", "--config", CONFIG,
                   "--out", mnt / "replay.json", "--figures", mnt / "figures")
        assert_user_error(r, str(mnt), "no space left on the device")
        assert list(mnt.iterdir()) == []
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


# --------------------------------------------------------------------------- temporary files of killed writers

KILLED_WRITER = """
import os, signal, sys
from tbmpc_cli.core.artifacts import atomic_path
cm = atomic_path(sys.argv[1])
tmp = cm.__enter__()
tmp.write_text("half of an artifact")
print(tmp, flush=True)
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_the_next_write_removes_a_temp_file_left_by_kill_9(tmp_path: Path) -> None:
    d = _work(tmp_path, *DS, "model.json")
    target = d / "model.json"
    before = target.read_bytes()
    p = subprocess.run([sys.executable, "-c", KILLED_WRITER, str(target)], capture_output=True, text=True)
    assert p.returncode == -9
    left = Path(p.stdout.strip())
    assert left.exists() and left.name.startswith(".model.json.") and left.name.endswith(".tmp")
    assert target.read_bytes() == before  # the kill never touched the artifact
    alive = d / ".model.json.1-running.tmp"  # pid 1 is alive: a write in progress, kept
    alive.write_text("another writer")
    other = d / ".sweep.json.999999999-x.tmp"  # another target: not this write's business
    other.write_text("x")
    r = invoke("identify", d / "dataset.npz", "--config", CONFIG, "--out", target)
    assert r.exit_code == 0, r.stderr
    assert not left.exists() and alive.exists() and other.exists()


def test_an_interrupted_folder_swap_is_put_back(tmp_path: Path) -> None:
    """Killed between 'folder -> .folder.old' and 'new -> folder': the next write of that folder starts
    from the complete old one (it is restored, then replaced), and a failed write keeps it."""
    target = tmp_path / "c"
    old = tmp_path / ".c.old"
    old.mkdir()
    (old / "tbmpc_controller.h").write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_path(target, directory=True) as tmp:
            raise RuntimeError("the new write fails")
    assert (target / "tbmpc_controller.h").read_text() == "old" and not old.exists()
    with atomic_path(target, directory=True) as tmp:
        tmp.mkdir()
        (tmp / "tbmpc_controller.h").write_text("new")
    assert (target / "tbmpc_controller.h").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c"]
