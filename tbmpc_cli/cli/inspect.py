"""``tbmpc inspect LOG...``: the topics of flight logs and the ``log:`` section that ingests them."""

from __future__ import annotations

import math
from pathlib import Path
from typing import List, Optional

import typer

from tbmpc_cli.cli.app import JSON_OPTION, app, command, out
from tbmpc_cli.stages.inspect import InspectResult, LogInspection, inspect_logs


def _topics_table(ins: LogInspection) -> list[str]:
    rows = [("topic", "type", "count", "rate", "span [s]", "looks like")]
    for t in ins.topics:
        lo, hi = t.span
        span = "—" if math.isnan(lo) else f"{lo:.2f}–{hi:.2f}"
        rate = f"{t.rate:.1f} Hz" if t.rate else "—"
        count = str(t.count) if t.read else "not read"
        rows.append((t.topic, t.msgtype, count, rate, span, ", ".join(t.roles) or ""))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return ["  " + "  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]


def _human(r: InspectResult) -> str:
    lines: list[str] = []
    for ins in r.logs:
        lines.append(f"{ins.path}: {ins.format}, {ins.duration:.1f} s, {len(ins.topics)} topic(s)")
        lines += _topics_table(ins)
        fs = ins.frame
        if fs is not None:
            up = f", up axis {fs.candidate.up_axis}" if fs.candidate.frame == "enu" else ""
            rest = (f"; at rest ({fs.rest_samples} samples) the body z axis is {math.degrees(fs.rest_tilt):.1f}° "
                    "from the vertical" if fs.rest_tilt is not None else "; never at rest")
            lines.append(f"  frame: {fs.candidate.frame}{up} (tilt/acceleration correlation {fs.corr[0]:+.2f} x, "
                         f"{fs.corr[1]:+.2f} y; vertical speed RMS {fs.vertical_rms:.3g} m/s vs "
                         f"{fs.horizontal_rms:.3g} m/s horizontal{rest})")
            others = [f"{s.candidate.name}: {s.corr[0]:+.2f}, {s.corr[1]:+.2f}" + (" (rejected)" if s.rejected else "")
                      for s in ins.frames if s is not fs]
            if others:
                lines.append("  other frames: " + "; ".join(others))
        for axis, f in ins.command.items():
            if f is not None:
                sign = "-" if f.corr < 0 else ""
                lines.append(f"  command {axis}: {sign}{f.path} of {f.topic} (corr {f.corr:+.2f} with tilt_{axis} "
                             f"at lag {f.lag:.2f} s)")
    lines += ["", "suggested log section:", r.yaml.rstrip("\n")]
    c = r.check
    if c.get("ok"):
        lines.append(f"check: these logs ingest with it: {c['samples']} samples, {c['valid']} valid, "
                     f"{c['usable_pairs']} usable pairs")
    else:
        lines.append(f"check: FAILED: {c.get('error', 'no usable pair')}")
    st = r.starter
    if st is not None and st.source != "template":
        c = st.constraints
        unit = {"rad": " rad", "fraction": " (fraction of euler_angle_max)", "field": ""}[st.unit]
        lines.append(f"constraints ({st.source}; control frame): position [{c['position'][0]:g}, {c['position'][1]:g}] m, "
                     f"|v| <= {c['velocity']:g} m/s, |tilt| <= {c['angle']:g} rad, |U| <= {c['input']:g}{unit}")
        if st.fit is not None:
            a, b = st.sweep["alpha"], st.sweep["beta"]
            lines.append(f"alpha/beta grid: alpha [{a[0]:g}, {a[1]:g}] x {a[2]} containing the unconstrained a_v = "
                         f"{st.fit.a_v:.4f}, beta [{b[0]:g}, {b[1]:g}] x {b[2]} containing a_phi = {st.fit.a_phi:.4f}")
    if r.written is not None:
        tp = r.template
        shown = tp.relative_to(Path.cwd()) if tp is not None and tp.is_relative_to(Path.cwd()) else tp
        lines.append(f"wrote {r.written} ({shown} with this log section, the constraints and the alpha/beta "
                     "grid above, and run.logs)")
    return "\n".join(lines)


@app.command("inspect")
@command
def inspect_cmd(
    logs: List[Path] = typer.Argument(..., help="Flight logs: .mcap, .ulg (PX4), ROS 1 .bag, or ROS 2 bag directories."),
    write_config: Optional[Path] = typer.Option(None, "--write-config", "-w",
                                                help="Write a starter pipeline config with the suggested log section."),
    template: Optional[Path] = typer.Option(None, "--template",
                                            help="Config to base --write-config on (default pipelines/px4.yaml "
                                                 "for a tilt set-point in radians, else pipelines/ardrone2.yaml)."),
    force: bool = typer.Option(False, "--force", help="Replace an existing --write-config file."),
    recover: bool = typer.Option(False, "--recover", help="Use what can be read of a truncated log (with a warning)."),
    json_out: bool = JSON_OPTION,
) -> None:
    """List the topics of flight logs (types, counts, rates, spans), tell which look like pose,
    position, attitude or command, which frame and up axis the motion supports, and suggest the
    config's log: section (command signs from the tilt/command correlation), checked by ingesting.
    --write-config writes a starter config whose constraints span the airborne flight and whose
    alpha/beta grid contains the unconstrained fit of the log.

    Example: tbmpc inspect flight.ulg --write-config pipelines/myquad.yaml
    """
    result = inspect_logs(logs, template=template, write_config=write_config, force=force, recover=recover,
                          on_warning=out.warn)
    out.result(result.summary(), _human(result))
