"""controller.json: export through the CLI, round trip, and every refusal of a bad, tampered or re-signed file."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import controller_helpers as h
import paper
from tbmpc_cli import TubeMPC
from tbmpc_cli.core import paper as paper_values
from tbmpc_cli.core.artifacts import sha256_file
from tbmpc_cli.controller import ControllerError
from tbmpc_cli.stages.export import SCHEMA, design_for_config, load_controller
from tbmpc_cli.stages.export import export_controller
from tbmpc_cli.stages.sets import save_sets


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("export")
    sets = d / "sets.json"
    save_sets(sets, h.paper_design(), [])
    out = d / "controller.json"
    export_controller(sets, h.paper_config(), out)
    return {"dir": d, "sets": sets, "controller": out}


def _tbmpc(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tbmpc_cli", *args], capture_output=True, text=True, cwd=h.ROOT)


def _rewrite(src: Path, dst: Path, edit) -> Path:
    """Edit the document and re-seal its checksum (so that only ``edit`` is what is wrong)."""
    from tbmpc_cli.core.artifacts import _canonical  # the frame's canonical form
    import hashlib

    doc = json.loads(src.read_text())
    edit(doc)
    doc["checksum"] = hashlib.sha256(_canonical(doc)).hexdigest()
    dst.write_text(json.dumps(doc))
    return dst


def test_round_trip_holds_every_quantity_of_the_law(files):
    art = load_controller(files["controller"])
    d = h.paper_design()
    for key in ("A", "B", "K", "AK", "Q", "R", "P"):
        np.testing.assert_array_equal(getattr(art, key), getattr(d, key))
    for key in ("X", "U", "W", "Z", "Xbar", "Ubar", "Xf0"):
        # rows are re-normalised on load: equal to rounding
        np.testing.assert_allclose(getattr(art, key).H, getattr(d, key).H, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(getattr(art, key).h, getattr(d, key).h, rtol=1e-14, atol=1e-15)
    assert art.N == paper_N() and art.tau == paper.TAU and art.axes == ("x", "y")
    # P of docs/design.md §3 (published to 3 decimals) and λ(0) = 1 (X̄f(0) touches X̄ or Ū)
    np.testing.assert_allclose(art.P, paper_values.P, atol=2e-3)
    assert art.terminal_lambda(np.zeros(3)) == pytest.approx(1.0, abs=1e-9)
    # the tube rebuilt from the artifact is the design's: same exact support values
    D = np.vstack([np.eye(3), -np.eye(3), art.K])
    np.testing.assert_allclose(art.mrpi.support(D), d.mrpi.support(D), rtol=1e-12)
    doc = json.loads(files["controller"].read_text())
    assert doc["schema"] == SCHEMA
    assert doc["inputs"][0]["sha256"] == sha256_file(files["sets"])


def paper_N() -> int:
    return h.paper_config().controller.N


def test_cli_export_writes_controller_and_json_summary(files, tmp_path):
    out = tmp_path / "c.json"
    r = _tbmpc("export", "--sets", str(files["sets"]), "--config", paper.CONFIG, "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["out"] == str(out) and summary["N"] == 30 and summary["axes"] == ["x", "y"]
    assert summary["Ubar"]["upper"] == pytest.approx(load_controller(out).u_hi)
    ctl = TubeMPC(load_controller(out), axis="y")
    ctl.reset([0.0, 0.0, 0.0], reference=0.1)
    assert np.isfinite(ctl.step([0.0, 0.0, 0.0]))


def test_cli_export_bad_sets_exit_2_one_line_and_no_artifact(files, tmp_path):
    bad = tmp_path / "sets.json"
    bad.write_text(files["sets"].read_text()[:500])  # truncated
    out = tmp_path / "c.json"
    r = _tbmpc("export", "--sets", str(bad), "--config", paper.CONFIG, "--out", str(out))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and str(bad) in lines[0] and "Traceback" not in r.stderr
    assert not out.exists() and not list(tmp_path.glob(".c.json*"))


def test_cli_export_refuses_config_that_does_not_match_the_sets(files, tmp_path):
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text((h.ROOT / paper.CONFIG).read_text().replace("K: [-0.5, -0.4, -1.0]", "K: [-0.6, -0.4, -1.0]"))
    out = tmp_path / "c.json"
    good = files["controller"].read_bytes()
    out.write_bytes(good)
    r = _tbmpc("export", "--sets", str(files["sets"]), "--config", str(cfg), "--out", str(out))
    assert r.returncode == 2
    assert "controller.K" in r.stderr and "rerun tbmpc sets" in r.stderr
    assert out.read_bytes() == good  # a good artifact is never clobbered


def _widen_xbar_keep_vertices(doc: dict) -> None:
    """X̄'s velocity bound 0.5 beyond X ⊖ Z, with the vertices of the box it was listed beside it."""
    import itertools

    h = doc["Xbar"]["h"]
    doc["Xbar"]["vertices"] = [list(v) for v in itertools.product(*zip([-h[3], -h[4], -h[5]], h[:3]))]
    doc["Xbar"]["h"] = [h[0], h[1] + 0.5, *h[2:]]


@pytest.mark.parametrize(
    "case, edit, message",
    [
        ("wrong schema", lambda d: d.update(schema="tbmpc.sets/2"), "expected tbmpc.controller/3"),
        ("future schema", lambda d: d.update(schema="tbmpc.controller/4"), "is not supported"),
        ("previous release", lambda d: d.update(schema="tbmpc.controller/1"), "written by an earlier tbmpc"),
        # re-signed edits: the checksum matches, the math does not (tbmpc_cli.sets.verify)
        ("X̄ = X", lambda d: d["Xbar"].update(h=d["X"]["h"]), "X̄ is not inside X ⊖ Z"),
        ("Ū = U", lambda d: d["Ubar"].update(h=d["U"]["h"]), "Ū is not inside U ⊖ K Z"),
        ("X̄f(0) inflated", lambda d: d["Xf0"].update(h=[2 * v for v in d["Xf0"]["h"]]), "key 'Xf0'"),
        ("Ω_t inflated", lambda d: d["tracking"]["Omega_t"].update(h=[1.5 * v for v in d["tracking"]["Omega_t"]["h"]]),
         "Ω_t is not"),
        ("waypoints widened", lambda d: d["tracking"].update(waypoints=[-0.5, 1.9]), "admissible waypoint range"),
        # ... and vertices listed beside them: the math uses the H-representation, never stored vertices
        ("X̄ widened, its old vertices listed", _widen_xbar_keep_vertices, "X̄ is not inside X ⊖ Z (by 0.5)"),
        ("Ω_t inflated, the origin listed as its vertex",
         lambda d: d["tracking"]["Omega_t"].update(h=[1.5 * v for v in d["tracking"]["Omega_t"]["h"]],
                                                   vertices=[[0.0] * 4]), "Ω_t is not inside the constraints"),
        ("X̄f(0)'s supports halved (λ(X_r) doubled)",
         lambda d: d["Xf0_support"].update(Xbar=[v / 2 for v in d["Xf0_support"]["Xbar"]],
                                           Ubar=[v / 2 for v in d["Xf0_support"]["Ubar"]]), "key 'Xf0_support'"),
        ("unknown law", lambda d: d.update(law="lqr"), "key 'law'"),
        ("unknown solver", lambda d: d["solver"].update(name="gurobi"), "'name' must be one of daqp, osqp"),
        ("wrong shape", lambda d: d.update(A=[[1, 0], [0, 1]]), "key 'A': expected shape 3×3"),
        ("bad polytope", lambda d: d["Xf0"].update(h=[1.0, 2.0]), "key 'Xf0'"),
        ("AK inconsistent", lambda d: d["AK"][0].__setitem__(0, 0.5), "key 'AK'"),
        ("P not Lyapunov", lambda d: d["P"][2].__setitem__(2, 100.0), "key 'P'"),
        ("unknown solver setting", lambda d: d["solver"].update(polish=True), "unknown setting 'polish'"),
        ("solver eps", lambda d: d["solver"].update(eps=0.5), "key 'solver': setting 'eps' must be in (0, 0.01)"),
        ("solver margin", lambda d: d["solver"].update(margin=-1e-3), "setting 'margin' must be in [0, 0.01)"),
        ("horizon", lambda d: d.update(N=0), "key 'N'"),
        ("Xbar not a box", lambda d: d["Xbar"].update(H=d["Xbar"]["H"][::-1]), "key 'Xbar'"),
    ],
)
def test_load_refuses_inconsistent_content(files, tmp_path, case, edit, message):
    bad = _rewrite(files["controller"], tmp_path / "c.json", edit)
    with pytest.raises(ControllerError) as err:
        load_controller(bad)
    assert str(bad) in str(err.value) and message in str(err.value), str(err.value)


def test_load_refuses_damaged_files(files, tmp_path):
    text = files["controller"].read_text()
    cases = {
        "truncated": (text[: len(text) // 2], "not valid JSON"),
        "nan": (text.replace('"tau": 0.05', '"tau": NaN', 1), "not valid JSON"),
        "checksum": (text.replace('"tau": 0.05', '"tau": 0.051', 1), "checksum"),
    }
    doc = json.loads(text)
    doc.pop("checksum")
    cases["no checksum"] = (json.dumps(doc), "missing key 'checksum'")
    for name, (content, message) in cases.items():
        p = tmp_path / f"{name.replace(' ', '_')}.json"
        p.write_text(content)
        with pytest.raises(ControllerError) as err:
            TubeMPC(load_controller(p))
        assert str(p) in str(err.value) and message in str(err.value), (name, str(err.value))
    assert '"tau": 0.05' in text  # the replacements above did hit


def test_from_design_refuses_other_constraints(files):
    cfg = h.paper_config()
    import dataclasses

    other = dataclasses.replace(cfg, constraints=dataclasses.replace(cfg.constraints, input=0.5))
    with pytest.raises(ControllerError, match="constraints"):
        design_for_config(h.paper_design(), other)


def test_export_verifies_the_math_once_and_the_writer_checks_the_law(files, tmp_path, monkeypatch):
    """load_sets re-verifies the design's math; save_controller checks only what export changed
    (the law's settings) and the cheap consistency, so the math runs once per export."""
    import dataclasses

    from tbmpc_cli.stages import design_file
    from tbmpc_cli.stages.export import save_controller

    calls = {"tightening": 0, "tracking": 0}
    real_tight, real_track = design_file.verify_tightening, design_file.verify_tracking

    def tight(*a, **k):
        calls["tightening"] += 1
        return real_tight(*a, **k)

    def track(*a, **k):
        calls["tracking"] += 1
        return real_track(*a, **k)

    monkeypatch.setattr(design_file, "verify_tightening", tight)
    monkeypatch.setattr(design_file, "verify_tracking", track)
    out = tmp_path / "c.json"
    export_controller(files["sets"], h.paper_config(), out)
    assert calls == {"tightening": 1, "tracking": 1}
    load_controller(out)  # the loader re-verifies the file it reads
    assert calls == {"tightening": 2, "tracking": 2}
    art = h.paper_controller()
    bad = tmp_path / "bad.json"
    for change, message in (({"T": -1.0}, "key 'T'"), ({"axes": ("x", "z")}, "key 'axes'"),
                            ({"solver": dataclasses.replace(art.solver, eps=0.5)}, "setting 'eps' must be in")):
        with pytest.raises(ControllerError, match=message):
            save_controller(bad, dataclasses.replace(art, **change))
        assert not bad.exists()


def test_from_design_refuses_an_infeasible_design_exit_1():
    import dataclasses

    from tbmpc_cli.core.errors import DesignError

    d = h.paper_design()
    rows = [dict(r, slack=-1e-3) if i == 0 else r for i, r in enumerate(d.condition8)]
    with pytest.raises(DesignError, match=r"sets\.json: condition \(8\) fails") as err:
        design_for_config(dataclasses.replace(d, condition8=rows), h.paper_config())
    assert err.value.exit_code == 1


def test_load_refuses_a_tube_that_is_not_invariant(files, tmp_path):
    """Z = W (s = 1, α = 0) with everything that depends on Z re-derived and re-signed — Z's faces,
    X̄ = X ⊖ Z, Ū = U ⊖ K Z, the waypoint range — passes every check but A_K^s W ⊆ α W."""
    from tbmpc_cli.core.polytope import Polytope
    from tbmpc_cli.core.tube import MRPI
    from tbmpc_cli.sets.tracking import theta_range

    a = load_controller(files["controller"])
    Z = MRPI(AK=a.AK, W=a.W, s=1, alpha=0.0, epsilon=a.mrpi.epsilon, scale=a.mrpi.scale, M=a.mrpi.M,
             extra_directions=a.K, n_directions=a.mrpi.n_directions)
    xh, uh = a.X.h - Z.support(a.X.H), a.U.h - Z.support(a.U.H @ a.K)
    assert np.all(xh[:3] > a.x_hi + 0.1)  # the edit widens X̄ far beyond X ⊖ Z

    def edit(doc):
        doc["mrpi"].update(s=1, alpha=0.0)
        doc["Z"]["h"] = Z.support(a.Z.H).tolist()
        doc["Xbar"]["h"], doc["Ubar"]["h"] = xh.tolist(), uh.tolist()
        doc["tracking"]["waypoints"] = list(theta_range(a.tracking.Mtheta, Polytope(a.Xbar.H, xh),
                                                        Polytope(a.Ubar.H, uh), a.tracking.lambda_t))

    bad = _rewrite(files["controller"], tmp_path / "c.json", edit)
    with pytest.raises(ControllerError) as err:
        load_controller(bad)
    msg = str(err.value)
    assert str(bad) in msg and "key 'mrpi': Z is not robustly invariant" in msg and "s = 1" in msg, msg
