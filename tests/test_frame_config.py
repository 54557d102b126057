"""The pipeline-config loader: every docs/design.md §2 key, rejections by name."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tbmpc_cli.core.config import load_config, parse_config
from tbmpc_cli.core.errors import ConfigError

from paper import CONFIG

BASE = Path(CONFIG).read_text()


def test_paper_config_has_the_design_keys():
    cfg = load_config(CONFIG)
    assert cfg.name == "ardrone2" and cfg.tau == 0.05 and cfg.axes == ("x", "y")
    assert cfg.log.pose.topic == "/vrpn_client_node/ardrone/pose" and cfg.log.pose.up_axis == "z"
    assert (cfg.log.command.x, cfg.log.command.y, cfg.log.command.scale) == ("linear.x", "linear.y", 1.0)
    assert cfg.controller.K == (-0.5, -0.4, -1.0) and cfg.controller.N == 30
    assert cfg.controller.Q == (0.8, 1.2, 1.0) and cfg.controller.R == 5.0
    assert cfg.constraints.position == (-0.6, 1.8) and cfg.constraints.input == 0.56
    assert cfg.identification.sweep.grid("alpha")[0] == 0.90 and len(cfg.identification.sweep.grid("beta")) == 10
    assert cfg.sets.epsilon == 1e-4


@pytest.mark.parametrize(
    "edit, match",
    [
        (("tau: 0.05 ", "tau: -0.05"), "key 'tau'"),
        (("tau: 0.05 ", "tau: fast"), "key 'tau': expected a finite number"),
        (("  N: 30 ", "  N: 30.5"), "key 'controller.N': expected an integer"),
        (("  K: [-0.5, -0.4, -1.0]", "  K: [-0.5, -0.4]"), "key 'controller.K': expected a list of 3"),
        (("  R: 5.0 ", "  R: 5.0\n  S: 1"), "unknown key 'controller.S'"),
        (("    up_axis: z ", "    up_axis: w"), "key 'log.pose.up_axis'"),
        (("  position: [-0.6, 1.8]", "  position: [1.8, -0.6]"), "key 'constraints.position'"),
        (("axes: [x, y]", "axes: [x, x]"), "key 'axes'"),
        (("  epsilon: 1.0e-4", "  epsilon: 1e-4\n  epsilonn: 2"), "unknown key 'sets.epsilonn'"),
        (("  R: 5.0 ", "  R: 5.0\n  qp_eps: 0.5"), "key 'controller.qp_eps': must be in (0, 0.01)"),
        (("  R: 5.0 ", "  R: 5.0\n  qp_max_iter: 0"), "key 'controller.qp_max_iter': must be >= 1"),
        (("  R: 5.0 ", "  R: 5.0\n  qp_time_limit: -1"), "key 'controller.qp_time_limit': must be >= 0"),
        (("  R: 5.0 ", "  R: 5.0\n  qp_margin: 0.01"), "key 'controller.qp_margin': must be in [0, 0.01)"),
    ],
)
def test_bad_values_are_named(edit, match):
    text = BASE.replace(*edit)
    assert text != BASE
    with pytest.raises(ConfigError, match=re.escape(match)):
        parse_config(text, "cfg.yaml")


def test_unparsable_alias_bomb_and_missing(tmp_path):
    with pytest.raises(ConfigError, match="invalid YAML at line"):
        parse_config("name: [unclosed\n", "cfg.yaml")
    bomb = "a: &a [x, x]\nb: &b [*a, *a]\nc: &c [*b, *b]\nd: [*c, *c]\n"
    with pytest.raises(ConfigError, match="aliases"):
        parse_config(bomb, "cfg.yaml")
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match="mapping"):
        parse_config("- 1\n- 2\n", "cfg.yaml")


def test_a_section_digest_follows_the_values_of_its_sections_only():
    """What a stage's cache keys on: blind to comments, to key order and to the other sections;
    changed by any value of the sections it names."""
    def digests(text):
        cfg = parse_config(text, "cfg.yaml")
        return {k: cfg.section_digest(*k) for k in (("controller",), ("sets",), ("controller", "sets"))}

    base = digests(BASE)
    assert base == {k: load_config(CONFIG).section_digest(*k) for k in base}  # the same file, loaded again
    k_line = next(ln for ln in BASE.splitlines() if ln.startswith("  K: "))
    n_line = next(ln for ln in BASE.splitlines() if ln.startswith("  N: "))
    reordered = BASE.replace(k_line, "@@").replace(n_line, k_line).replace("@@", n_line)
    recommented = BASE.replace("# input weight of (10)", "# a different comment")
    assert reordered != BASE and recommented != BASE
    assert digests(reordered) == base and digests(recommented) == base
    r = digests(BASE.replace("  R: 5.0 ", "  R: 6.0 "))
    assert r[("controller",)] != base[("controller",)] and r[("controller", "sets")] != base[("controller", "sets")]
    assert r[("sets",)] == base[("sets",)]
    e = digests(BASE.replace("  epsilon: 1.0e-4", "  epsilon: 2.0e-4"))
    assert e[("sets",)] != base[("sets",)] and e[("controller", "sets")] != base[("controller", "sets")]
    assert e[("controller",)] == base[("controller",)]
