"""`tbmpc report`: the numbers of a real build directory beside the paper's, the figures linked
(Markdown) and embedded (HTML), missing optional artifacts stated, required ones refused (exit 2)."""

from __future__ import annotations

import base64
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import controller_helpers as ch
import report_helpers as rh
from tbmpc_cli.core.artifacts import write_json_artifact
from tbmpc_cli.cli import app
from tbmpc_cli.replay.figures import fig_time
from tbmpc_cli.replay.errors import ReplayError
from tbmpc_cli.stages.replay import load_replay
from tbmpc_cli.stages.report import write_report
from tbmpc_cli.stages.sets import save_sets

runner = CliRunner()


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    root = tmp_path_factory.mktemp("build")
    info = rh.write_build(root)
    write_report(root)
    return info


def tables(md: str) -> dict[str, list[str]]:
    """Every Markdown table row keyed by its first cell (cells unescaped)."""
    rows = {}
    for line in md.splitlines():
        if line.startswith("| ") and not line.startswith("|---"):
            cells = [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
            rows.setdefault(cells[0], cells[1:])
    return rows


def test_report_shows_the_builds_numbers_beside_the_papers(build):
    root = build["root"]
    md = (root / "report.md").read_text()
    rows = tables(md)
    d = ch.paper_design()
    assert rows["A"] == ["[1 0.049 0.0524; 0 0.97 0.4294; 0 0 0.9389]"] * 2 + ["0"]
    assert rows["B"][:2] == ["[0.005 0.01 0.0695]ᵀ"] * 2
    assert rows["α (bound on a_v)"][:2] == ["0.97", "0.97"]
    assert rows["vertices of W"][0] == str(len(d.W.vertices))
    assert rows["s (number of terms)"][0] == str(d.mrpi.s)
    assert float(rows["α (Raković 2005, α°(s) ≤ ε/(ε + M(s)))"][0]) == pytest.approx(d.mrpi.alpha, rel=1e-3)
    assert float(rows["ε (∞-norm on scaled states)"][0]) == pytest.approx(1e-4)
    # X̄ from the design and the paper's X̄ = {−0.1 ≤ x ≤ 1.3, |v| ≤ 0.321, |φ| ≤ 0.094}
    lo, hi = -d.Xbar.h[3:], d.Xbar.h[:3]
    assert rows["X̄ = X ⊖ Z"][0] == f"{lo[0]:.3g} ≤ x ≤ {hi[0]:.3g}, {lo[1]:.3g} ≤ v ≤ {hi[1]:.3g}, {lo[2]:.3g} ≤ φ ≤ {hi[2]:.3g}"
    assert rows["X̄ = X ⊖ Z"][1] == "-0.1 ≤ x ≤ 1.3, -0.321 ≤ v ≤ 0.321, -0.094 ≤ φ ≤ 0.094"
    assert rows["Ū = U ⊖ K Z"][1] == "|u| ≤ 0.332"
    assert rows["Ū = U ⊖ K Z"][0] == f"{-d.Ubar.h[1]:.3g} ≤ u ≤ {d.Ubar.h[0]:.3g}"
    hz = d.z_axis_support()
    assert rows["h_Z(±e) velocity [m/s]"][0] == f"{hz[0, 1]:.4g} / {hz[1, 1]:.4g}"
    assert rows["MOAS X̄f(0): irredundant rows"][0] == str(len(d.Xf0.h))
    assert rows["MOAS determination index"][0] == str(d.moas_index)
    assert rows["N"] == ["30", "30"]
    assert rows["chosen (α, β)"] == ["(0.97, 0.97)", "(0.97, 0.97)"]
    # replay containment per section, from replay.json
    for key, title in (("disturbance", "disturbance W_k^m ∈ W"), ("tube", "tube X_k − X̄_k ∈ Z")):
        s = build["sections"][key]
        assert rows[title][:2] == [f"{s['inside']}/{s['total']}", "100.00 %"]
        role = "W's coverage: tested below" if key == "disturbance" else "guarantee: any sample outside fails"
        assert rows[title][3:] == ["0", role, "all inside"]
    assert build["sections"]["disturbance"]["total"] == sum(len(t.W_meas) for t in build["traces"].values())
    assert "PASS" in md and "FAIL" not in md
    assert "None: every artifact was found" in md


def test_markdown_links_and_html_embeds_the_figures(build, tmp_path):
    root = build["root"]
    md = (root / "report.md").read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    # the sweep's heat-map, the terminal sets of both laws (drawn by the report), Figs. 1–4
    links_expected = ["heatmap.png", "terminal_sets.png", *[f"figures/{s}.png" for s in rh_figures()]]
    assert links == links_expected
    page = (root / "report.html").read_text()
    srcs = re.findall(r'src="([^"]+)"', page)
    assert len(srcs) == 7 and all(s.startswith("data:image/png;base64,") for s in srcs)
    files = [root / link for link in links_expected]
    for src, f in zip(srcs, files):
        assert base64.b64decode(src.split(",", 1)[1]) == f.read_bytes()
    assert "http://" not in page and "https://" not in page and "<link" not in page  # self-contained
    assert "<td>-0.1 ≤ x ≤ 1.3, -0.321 ≤ v ≤ 0.321, -0.094 ≤ φ ≤ 0.094</td>" in page
    # a report written elsewhere links back into the build directory
    elsewhere = tmp_path / "docs" / "r.md"
    res = write_report(root, elsewhere, html_page=False)
    assert res.html is None and not (tmp_path / "docs" / "r.html").exists()
    for link in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", elsewhere.read_text()):
        assert (elsewhere.parent / link).resolve().is_file()


def rh_figures() -> list[str]:
    return ["fig1_disturbance", "fig2_tube", "fig3_trajectory", "fig4_x", "fig4_y"]


def test_cli_report_defaults_and_json(build):
    root = build["root"]
    (root / "report.md").unlink()
    (root / "report.html").unlink()
    res = runner.invoke(app, ["report", str(root), "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["markdown"] == str(root / "report.md") and summary["html"] == str(root / "report.html")
    assert summary["replay_ok"] is True and summary["missing"] == {} and summary["stale"] == []
    assert (root / "report.md").is_file() and (root / "report.html").is_file()
    res = runner.invoke(app, ["report", str(root), "--no-html", "--html", str(root / "x.html")])
    assert res.exit_code == 2 and "exclude each other" in res.output


def test_missing_optional_artifacts_are_stated_not_errors(tmp_path):
    rh.write_build(tmp_path, optional=False)
    shutil.rmtree(tmp_path / "figures")
    (tmp_path / "figures").mkdir()
    (tmp_path / "figures" / "fig2_tube.png").write_bytes(b"not a png")
    res = runner.invoke(app, ["report", str(tmp_path), "--out", str(tmp_path / "r.md")])
    assert res.exit_code == 0, res.output
    md = (tmp_path / "r.md").read_text()
    rows = tables(md)
    for name in ("model.json", "sweep.json", "disturbance.json", "heatmap.png", "figures/fig1_disturbance.png"):
        assert rows[name] == ["not in the build directory"], name
    assert rows["figures/fig2_tube.png"] == ["not a PNG file"]
    assert "No sweep: sweep.json not in the build directory." in md
    assert "A and B are read from sets.json." in md
    assert rows["α (bound on a_v)"][0] == "—"
    # only the terminal sets, which the report draws from sets.json itself
    assert re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md) == ["terminal_sets.png"]
    assert (tmp_path / "r.html").read_text().count("data:image") == 1


def test_corrupt_optional_artifact_is_reported_and_skipped(build, tmp_path):
    root = tmp_path / "b"
    shutil.copytree(build["root"], root)
    (root / "model.json").write_text('{"schema": "tbmpc.model/1", "A": [[1, 2]')
    write_report(root)
    rows = tables((root / "report.md").read_text())
    assert rows["model.json"][0].startswith("unreadable:") and "not valid JSON" in rows["model.json"][0]


@pytest.mark.parametrize("name", ["sets.json", "replay.json"])
def test_missing_or_corrupt_required_artifact_is_exit_2_and_keeps_the_old_report(build, tmp_path, name):
    root = tmp_path / "b"
    shutil.copytree(build["root"], root)
    write_report(root)
    good = (root / "report.md").read_bytes()
    text = (root / name).read_text()
    (root / name).write_text(text[: len(text) // 2])
    res = runner.invoke(app, ["report", str(root)])
    assert res.exit_code == 2
    assert name in res.output and "Traceback" not in res.output and len(res.output.strip().splitlines()) == 1
    assert (root / "report.md").read_bytes() == good
    (root / name).unlink()
    if name == "sets.json":  # without replay.json the report is of the design only (next test)
        res = runner.invoke(app, ["report", str(root)])
        assert res.exit_code == 2 and f"{name}: required file not found" in res.output
        assert (root / "report.md").read_bytes() == good
    assert not [p for p in root.iterdir() if p.name.startswith(".report")]


def test_report_without_replay_is_a_design_only_report(build, tmp_path):
    """A design from real logs before any validation flight: sets.json and the stage artifacts,
    no replay.json and no figures. The report says so at the top and shows the design's numbers."""
    root = tmp_path / "design"
    shutil.copytree(build["root"], root)
    (root / "replay.json").unlink()
    shutil.rmtree(root / "figures")
    res = runner.invoke(app, ["report", str(root), "--json"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    assert s["design_only"] is True and s["replay_ok"] is None
    assert s["missing"]["replay.json"].startswith("not in the build directory: design only")
    md = (root / "report.md").read_text()
    first = [line for line in md.splitlines() if line.strip()][1]
    assert first.startswith("Design only: no validation flight (replay.json is not in the build directory)")
    assert "PASS" not in md and "FAIL" not in md
    rows = tables(md)
    d = ch.paper_design()
    assert rows["A"][0] == "[1 0.049 0.0524; 0 0.97 0.4294; 0 0 0.9389]"
    assert rows["s (number of terms)"][0] == str(d.mrpi.s)
    assert rows["MOAS X̄f(0): irredundant rows"][0] == str(len(d.Xf0.h))
    assert "check" not in rows and "No validation flight: replay.json is not in the build directory." in md
    assert "No figures: Figs. 1–4 show a validation flight" in md
    html = (root / "report.html").read_text()
    assert "Design only: no validation flight" in html and html.count("data:image/png;base64,") == 2  # heat-map and terminal sets
    res = runner.invoke(app, ["report", str(root), "--no-html"])
    assert res.exit_code == 0 and "validation flight: none (design only" in res.output
    assert "replay.json" not in res.output.split("not in the report:")[-1]
    # a replay.json that is there but damaged is still refused: it would misstate the validation
    (root / "replay.json").write_text("{")
    res = runner.invoke(app, ["report", str(root)])
    assert res.exit_code == 2 and "replay.json" in res.output and len(res.output.strip().splitlines()) == 1


def test_replay_sections_are_checked(build, tmp_path):
    p = tmp_path / "replay.json"
    secs = {k: dict(v) for k, v in build["sections"].items()}
    secs["tube"]["inside"] = secs["tube"]["total"] + 1
    write_json_artifact(p, "tbmpc.replay/1", {**secs, "tolerance": 1e-9, "log": "x", "axes": ["x"]})
    with pytest.raises(ReplayError, match=r"replay.json: key 'tube': 'inside' exceeds 'total'"):
        load_replay(p, series=False)
    secs["tube"] = {**build["sections"]["tube"], "events": [{"axis": "x", "k": "17"}]}
    write_json_artifact(p, "tbmpc.replay/1", {**secs, "tolerance": 1e-9, "log": "x", "axes": ["x"]})
    with pytest.raises(ReplayError, match="every event needs"):
        load_replay(p, series=False)


def test_failed_flight_lists_the_kick_steps_and_stale_inputs_are_flagged(tmp_path):
    kick_steps = (100, 150)
    info = rh.write_build(tmp_path, kick={k: np.array([0.0, 0.7, 0.0]) for k in kick_steps})
    d = ch.paper_design()
    save_sets(tmp_path / "sets.json", d, inputs=[])  # a newer sets.json than the one controller.json was made from
    write_report(tmp_path)
    md = (tmp_path / "report.md").read_text()
    # the kicks leave W and then Z: the guarantee fails (tube, and W states no coverage here)
    assert "FAIL: the guarantee fails in tube" in md and "Validation: FAIL" in md
    dist = info["sections"]["disturbance"]
    assert [e["k"] for e in dist["events"]] == list(kick_steps)
    rows = tables(md)
    assert rows["disturbance W_k^m ∈ W"][0] == f"{dist['total'] - 2}/{dist['total']}"
    assert float(rows["disturbance W_k^m ∈ W"][2]) == pytest.approx(dist["max_excess"], rel=1e-3)
    # the event table names the kick steps with their time
    events = re.search(r"Events, disturbance W_k\^m ∈ W:\n\n((?:\|.*\n)+)", md).group(1)
    ks = [int(line.split("|")[2]) for line in events.splitlines()[2:]]
    ts = [float(line.split("|")[3]) for line in events.splitlines()[2:]]
    assert ks == list(kick_steps) and ts == pytest.approx([k * 0.05 for k in kick_steps])
    assert info["sections"]["tube"]["inside"] < info["sections"]["tube"]["total"]  # the error left Z
    assert "Events, tube X_k − X̄_k ∈ Z" in md
    assert rows["controller.json"][0] == "was made from another version of sets.json (sha256 differs): rebuild controller.json"


def test_redraw_from_replay_series_equals_the_flight(build, tmp_path):
    root = tmp_path / "b"
    shutil.copytree(build["root"], root)
    shutil.rmtree(root / "figures")
    art = build["art"]
    loaded = load_replay(root / "replay.json").traces
    assert set(loaded) == {"x", "y"}
    for axis, tr in build["traces"].items():
        got = loaded[axis]
        for k in ("t", "X", "U", "Xbar", "Ubar", "reference", "W_meas"):
            np.testing.assert_array_equal(getattr(got, k), getattr(tr, k))
        np.testing.assert_array_equal(got.W_k, tr.W_k)
        assert got.controlled.dtype == bool and got.controlled.all()
    # the figure drawn from the file plots the file's numbers
    fig = fig_time(loaded["x"], art, "x")
    line = [ln for ln in fig.axes[1].lines if ln.get_gid() == "X1"][0]
    doc = json.loads((root / "replay.json").read_text())
    np.testing.assert_array_equal(line.get_ydata(), np.array(doc["series"]["x"]["X"])[:, 1])
    res = runner.invoke(app, ["report", str(root), "--redraw", "--out", str(tmp_path / "out" / "report.md")])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in (tmp_path / "out" / "figures").iterdir()) == sorted(f"{s}.png" for s in rh_figures())
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", (tmp_path / "out" / "report.md").read_text())
    assert links[2:] == [f"figures/{s}.png" for s in rh_figures()] and links[0].endswith("b/heatmap.png")
    # a replay.json without series, or with a wrong shape, cannot be redrawn: exit 2 naming the key
    doc.pop("checksum")
    doc["series"]["x"]["X"] = doc["series"]["x"]["X"][:-1]
    (root / "replay.json").write_text(json.dumps(doc))
    res = runner.invoke(app, ["report", str(root), "--redraw"])
    assert res.exit_code == 2 and "key 'series.x.X'" in res.output and "expected shape" in res.output
    doc.pop("series")
    (root / "replay.json").write_text(json.dumps(doc))
    res = runner.invoke(app, ["report", str(root), "--redraw"])
    assert res.exit_code == 2 and "key 'series': missing" in res.output


def test_svg_figures_are_linked_and_embedded(build, tmp_path):
    from tbmpc_cli.stages.figures import draw_figures

    root = tmp_path / "b"
    shutil.copytree(build["root"], root)
    shutil.rmtree(root / "figures")
    draw_figures(build["traces"], build["art"], root / "figures", fmt="svg")
    write_report(root)
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", (root / "report.md").read_text())
    assert links[2:] == [f"figures/{s}.svg" for s in rh_figures()]
    srcs = re.findall(r'src="([^"]+)"', (root / "report.html").read_text())
    assert srcs[0].startswith("data:image/png;base64,")  # the heat-map
    assert srcs[1].startswith("data:image/png;base64,")  # the terminal sets
    assert all(s.startswith("data:image/svg+xml;base64,") for s in srcs[2:]) and len(srcs) == 7
    assert base64.b64decode(srcs[2].split(",", 1)[1]) == (root / "figures" / "fig1_disturbance.svg").read_bytes()


def test_the_papers_columns_only_for_the_papers_configuration(build, tmp_path):
    """docs/design.md §1 report: the paper's values are shown beside a build of the paper's τ, K, Q, R,
    constraints with U a fraction; a build whose command is a PX4 attitude set-point (U in radians)
    is set against its own logs instead, and its first screen says the validation log was recorded."""
    md = (build["root"] / "report.md").read_text()
    assert "Compared with the paper (AR.Drone 2.0, values of §4–5)" in md
    assert "U's unit is not recorded" in md  # this build names no command type: taken as the paper's
    root = tmp_path / "px4"
    shutil.copytree(build["root"], root)
    doc = json.loads((root / "replay.json").read_text())
    body = {k: v for k, v in doc.items() if k not in ("schema", "created_by", "inputs", "checksum")}
    body["flight"] = {"format": "ULog", "simulated": False, "evidence": None, "metadata": {},
                      "command": {"topic": "vehicle_attitude_setpoint", "type": "px4_msgs/msg/VehicleAttitudeSetpoint"}}
    write_json_artifact(root / "replay.json", "tbmpc.replay/1", body, inputs=[root / "controller.json"])
    write_report(root)
    md = (root / "report.md").read_text()
    rows = tables(md)
    assert rows["A"] == ["[1 0.049 0.0524; 0 0.97 0.4294; 0 0 0.9389]"]  # this build only: no paper, no difference
    assert rows["N"] == ["30"] and rows["chosen (α, β)"] == ["(0.97, 0.97)"]
    assert "| quantity | this build |" in md and "paper |" not in md.split("## Identified model")[1].split("##")[0]
    first = [line for line in md.splitlines() if line.strip()][:4]
    assert first[2].startswith("Validation flight: a recorded log (ULog, command topic vehicle_attitude_setpoint")
    assert first[3].startswith("Compared with your own logs, not with the paper")
    assert "U is in 'rad' (px4_msgs/msg/VehicleAttitudeSetpoint)" in first[3]
    assert rows["α/β sweep"] == ["8 of 9 cells feasible", "condition (8) over the grid"]
    assert rows["validation flight"][0] == "recorded log (ULog, px4_msgs/msg/VehicleAttitudeSetpoint)"
    # the containment table keeps its numbers, not the paper's "all inside"
    s = build["sections"]["tube"]
    assert rows["tube X_k − X̄_k ∈ Z"] == [f"{s['inside']}/{s['total']}", "100.00 %", "0", "0",
                                           "guarantee: any sample outside fails"]


def test_paper_configuration_names_what_differs():
    import dataclasses

    from tbmpc_cli.report.compose import Build, input_unit, paper_configuration

    assert [input_unit(t) for t in ("geometry_msgs/msg/Twist", "geometry_msgs/TwistStamped",
                                    "px4_msgs/msg/VehicleAttitudeSetpoint", "std_msgs/msg/Float64MultiArray")] == [
        "fraction", "fraction", "rad", "field"]
    d = ch.paper_design()
    assert paper_configuration(Build(title="t", sets=d, replay=None, command_types=["geometry_msgs/msg/Twist"])) == (True, [])
    other = dataclasses.replace(d, K=np.array([[-0.6, -0.4, -1.0]]), tau=0.02)
    same, why = paper_configuration(Build(title="t", sets=other, replay=None, command_types=["geometry_msgs/Twist"]))
    assert not same and why == ["τ = 0.02 s (paper 0.05)", "K = [-0.6 -0.4 -1] (paper [-0.5 -0.4 -1])"]
