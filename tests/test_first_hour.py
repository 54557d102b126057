"""A new user's first hour: the README's minimal config runs as written and passes, the defaults that
make it pass (W calibrated to a coverage of 0.999 unless a margin is given by hand, docs/design.md §2
and *Coverage* of the README), and the config errors a first config meets: a typo'd key, a tab, a
command without its config.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from robustness_helpers import CONFIG, invoke
from tbmpc_cli.core.config import DEFAULT_COVERAGE, IdentificationConfig, parse_config
from tbmpc_cli.core.errors import ConfigError
from tbmpc_cli.stages.inputs import hull_options

ROOT = Path(__file__).resolve().parents[1]


def readme_minimal_config() -> str:
    """The YAML block the README introduces as "A minimal config", as written there."""
    text = (ROOT / "README.md").read_text()
    m = re.search(r"A minimal config:\s*```yaml\n(.*?)```", text, re.S)
    assert m, "README.md lost its minimal config"
    return m.group(1)


def test_the_minimal_config_loads_with_the_defaults_that_pass() -> None:
    cfg = parse_config(readme_minimal_config(), "README.md")
    ic = cfg.identification
    assert ic.coverage == DEFAULT_COVERAGE == 0.999 and ic.inflate == (0.0, 0.0, 0.0)
    assert hull_options(cfg).coverage == 0.999  # what the sweep and tbmpc hull then apply
    assert cfg.run.logs == ("data/*.mcap",)  # relative to the current folder: the repository root
    assert sorted(ROOT.glob(cfg.run.logs[0])), "the default run.logs match no sample log of the repository"


@pytest.mark.slow
def test_the_readme_minimal_config_runs_and_passes_from_the_repo_root(tmp_path: Path,
                                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """Written to a file as the README has it and run with `tbmpc run` from the repository root: every
    stage runs on data/*.mcap and the validation flight passes (exit 0)."""
    path = tmp_path / "my_rig.yaml"
    path.write_text(readme_minimal_config())
    monkeypatch.chdir(ROOT)
    r = invoke("run", path, "-o", tmp_path / "build", "--json", "-q")
    assert r.exit_code == 0, (r.stdout[-2000:], r.stderr[-2000:])
    s = json.loads(r.stdout)
    assert [st["status"] for st in s["stages"]] == ["ran"] * 8
    replay = json.loads((tmp_path / "build" / "replay.json").read_text())
    for section in ("disturbance", "tube", "state_constraints", "input_constraints"):
        assert replay[section]["total"] > 1000, section
    assert replay["tube"]["inside"] == replay["tube"]["total"]
    dist = json.loads((tmp_path / "build" / "disturbance.json").read_text())
    assert dist["coverage"]["target"] == 0.999  # W was calibrated, not the plain hull


# --------------------------------------------------------------------------- coverage or inflate


def _identification(section: str) -> IdentificationConfig:
    return parse_config(readme_minimal_config() + section, "c.yaml").identification


def test_inflate_given_switches_the_default_coverage_off_without_an_error() -> None:
    ic = _identification("identification: {inflate: [2.0e-4, 2.0e-3, 2.0e-3]}\n")
    assert ic.coverage is None and ic.inflate == (2e-4, 2e-3, 2e-3)
    plain = _identification("identification: {inflate: [0, 0, 0]}\n")  # an explicit zero margin: the plain hull
    assert plain.coverage is None and plain.inflate == (0.0, 0.0, 0.0)
    assert _identification("identification: {coverage: 0.99}\n").coverage == 0.99
    assert _identification("identification: {coverage: 0.99, inflate: [0, 0, 0]}\n").coverage == 0.99
    assert IdentificationConfig().coverage == 0.999 and IdentificationConfig(inflate=(1e-4, 0, 0)).coverage is None


def test_coverage_and_a_margin_both_given_are_refused_naming_the_key() -> None:
    with pytest.raises(ConfigError, match=r"c\.yaml: key 'identification\.coverage': .*not both"):
        _identification("identification: {coverage: 0.99, inflate: [1.0e-4, 0, 0]}\n")


# --------------------------------------------------------------------------- the errors of a first config


@pytest.mark.parametrize(("edit", "expect"), [
    (("controller:", "contoller:"), "unknown key 'contoller' (did you mean 'controller'? allowed here: axes,"),
    (("  command:", "  comand:"), "unknown key 'log.comand' (did you mean 'command'? allowed here:"),
    (("  epsilon:", "  epsilom:"), "unknown key 'sets.epsilom' (did you mean 'epsilon'? allowed here:"),
    (("    alpha: [0.90", "    alpah: [0.90"), "unknown key 'identification.sweep.alpah' (did you mean 'alpha'?"),
], ids=["top", "log", "sets", "sweep"])
def test_a_typo_in_a_key_names_the_key_it_meant_at_every_level(tmp_path: Path, edit: tuple[str, str],
                                                                expect: str) -> None:
    text = CONFIG.read_text()
    assert text.count(edit[0]) == 1
    with pytest.raises(ConfigError) as err:
        parse_config(text.replace(edit[0], edit[1]), "my.yaml")
    assert str(err.value).startswith(f"my.yaml: {expect}"), str(err.value)


def test_an_unknown_key_far_from_every_key_gets_no_guess() -> None:
    with pytest.raises(ConfigError) as err:
        parse_config(readme_minimal_config() + "zzzz: 1\n", "my.yaml")
    assert str(err.value) == ("my.yaml: unknown key 'zzzz' (allowed here: axes, constraints, controller, "
                              "identification, log, name, run, sets, simulate, tau)")


@pytest.mark.parametrize(("before", "after", "where"), [
    ("  command: {topic: /cmd_vel}", "\tcommand: {topic: /cmd_vel}", "line 5, column 1"),
    ("  command: {topic: /cmd_vel}", "  \tcommand: {topic: /cmd_vel}", "line 5, column 3"),
], ids=["indent", "after-spaces"])
def test_a_tab_in_the_yaml_is_named_with_its_line_and_column(before: str, after: str, where: str) -> None:
    text = readme_minimal_config()
    assert text.count(before) == 1
    with pytest.raises(ConfigError) as err:
        parse_config(text.replace(before, after), "my.yaml")
    msg = str(err.value)
    assert msg == f"my.yaml: {where}: a tab character; YAML indents with spaces only: replace the tab with spaces"


def test_other_invalid_yaml_names_line_and_column() -> None:
    with pytest.raises(ConfigError, match=r"^my\.yaml: invalid YAML at line 2, column 10: mapping values"):
        parse_config("name: a\ntau: 0.05: 1\n", "my.yaml")


@pytest.mark.parametrize("argv", [
    ["replay", "v.mcap", "--controller", "c.json"],
    ["sets", "--model", "m.json", "--disturbance", "d.json"],
    ["export", "--sets", "s.json"],
], ids=["replay", "sets", "export"])
def test_every_command_needs_its_config(argv: list[str]) -> None:
    """No command falls back on a hidden config (replay used to read pipelines/ardrone2.yaml)."""
    r = invoke(*argv)
    assert r.exit_code == 2 and "Missing option" in r.stderr and "--config" in r.stderr, r.stderr
