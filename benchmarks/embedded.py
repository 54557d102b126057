"""The generated C law as an embedded controller, per precision (docs/design.md §3, C code; §7).

For the demo's controller (build/demo: `make demo`) in float64 and its float32 export
(:func:`tbmpc_cli.controller.precision.float32_design`):

1. the worst case over a dense grid of the reachable parameter set — X̄_0 on a grid of X̄'s box, kept
   where the double law has a plan (the N-step domain of attraction), × r on a grid of the admissible
   range, a reset and 4 warm-started steps each — DAQP's most iterations per step in C (all rounds) and
   the fallbacks (none may need it: the iteration cap controller.qp_max_iter must exceed the worst case);
2. instructions per tbmpc_step, deterministic (valgrind --tool=callgrind --toggle-collect=tbmpc_step)
   over a far-jump manoeuvre, beside the measured median and p99 of the same steps (driver --bench) on
   this machine;
3. `size` (flash = text + data, RAM = data + bss, with the static tbmpc_t) of the law linked alone
   (tbmpc_static_check.c, --gc-sections) for ARM Cortex-M4 (arm-none-eabi-gcc -mcpu=cortex-m4
   -mfpu=fpv4-sp-d16 -mfloat-abi=hard) and 32-bit ARM Linux (arm-linux-gnueabihf-gcc), where installed.

Run: .venv/bin/python benchmarks/embedded.py [--grid 9] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from tbmpc_cli import TubeMPC  # noqa: E402
from tbmpc_cli.controller.precision import build_c, run_driver  # noqa: E402
from tbmpc_cli.core.config import load_config  # noqa: E402
from tbmpc_cli.core.design import TubeDesign  # noqa: E402
from tbmpc_cli.stages.export import export_controller, load_controller  # noqa: E402

DEMO = ROOT / "build" / "demo"
CONFIG = ROOT / "pipelines" / "ardrone2.yaml"
M4 = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]


def machine() -> str:
    cpu = next((ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
                if ln.startswith("model name")), platform.processor()) if Path("/proc/cpuinfo").exists() else platform.processor()
    return f"{cpu}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f} (1 min) at start"


def grid_commands(art: TubeDesign, n: int) -> tuple[list[str], int]:
    """Reset at every X̄_0 of an n³ grid of X̄'s box that the double law accepts, × n waypoints of the
    admissible range, then 4 steps at the nominal state; returns the commands and the pairs kept."""
    axes = [np.linspace(lo, hi, n) for lo, hi in zip(art.x_lo, art.x_hi)]
    lo, hi = art.waypoint_range
    rs = np.linspace(lo, hi, n)
    ctl = TubeMPC(art, axis=art.axes[0])
    cmds, kept = [], 0
    for p in axes[0]:
        for v in axes[1]:
            for a in axes[2]:
                x0 = np.array([p, v, a])
                for r in rs:
                    try:
                        ctl.reset(x0, reference=float(r))
                    except ValueError:
                        continue
                    kept += 1
                    cmds.append("reset %r %r %r %r" % (float(p), float(v), float(a), float(r)))
                    for _ in range(4):
                        x = ctl.nominal_state
                        cmds.append("step %r %r %r" % tuple(map(float, x)))
                        ctl.step(x)
    return cmds, kept


def manoeuvre(art: TubeDesign, steps: int = 1200) -> list[str]:
    import test_controller_codegen as tc

    return tc.manoeuvre(art, steps, seed=1, kicks=False)[0]


def worst_case(exe: Path, cmds: list[str]) -> dict:
    lines = run_driver(exe, cmds)
    st = [ln for ln in lines if ln[0] == "step" and ln[1] == "0"]
    it = np.array([int(ln[8]) for ln in st])
    return {"steps": len(st), "max_iterations": int(it.max()), "p99_iterations": float(np.percentile(it, 99)),
            "fallbacks": int(sum(int(ln[7]) for ln in st)),
            "resets_refused": sum(1 for ln in lines if ln[0] == "reset" and ln[1] != "0")}


def callgrind(exe: Path, cmds: list[str], tmp: Path) -> float | None:
    """Instructions per tbmpc_step (callgrind, collection on inside tbmpc_step only)."""
    if shutil.which("valgrind") is None:
        return None
    out = tmp / "cg.out"
    r = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", "--toggle-collect=tbmpc_step",
                        str(exe), "x"], input="\n".join(cmds) + "\n", capture_output=True, text=True, timeout=1200)
    tot = next((ln for ln in r.stderr.splitlines() if "Collected" in ln), None)
    if tot is None:
        return None
    n = sum(1 for c in cmds if c.startswith("step"))
    return int(tot.split(":")[-1].strip().replace(",", "")) / n


def timed(exe: Path, cmds: list[str], repeats: int = 3) -> tuple[float, float]:
    best = None
    for _ in range(repeats):
        r = subprocess.run([str(exe), "x", "--bench"], input="\n".join(cmds) + "\n", capture_output=True, text=True)
        head = r.stdout.strip().splitlines()[-1].split()
        med, p99 = float(head[2]) / 1e3, float(head[3]) / 1e3
        best = (med, p99) if best is None or p99 < best[1] else best
    return best


def arm_size(folder: Path, cc: str, flags: list[str], link: list[str]) -> dict | None:
    """text, data, bss of the law linked alone (tbmpc_static_check.c) with the cross compiler."""
    size = shutil.which(cc.replace("gcc", "size"))
    if shutil.which(cc) is None or size is None:
        return None
    work = folder.parent / (folder.name + "_" + cc.split("-")[0] + cc.split("-")[1])
    shutil.copytree(folder, work, dirs_exist_ok=True, ignore=shutil.ignore_patterns("*.o", "*.a", "tbmpc_driver",
                                                                                    "tbmpc_static_check"))
    cflags = " ".join(["-O2", "-DTBMPC_STATIC=1", *flags])  # both precisions with static memory
    r = subprocess.run(["make", "-s", "-j2", f"CC={cc}", f"CFLAGS={cflags}", f"LDFLAGS=-Wl,--gc-sections {' '.join(link)}",
                        "tbmpc_static_check"], cwd=work, capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        return {"error": r.stderr.strip()[-300:]}
    out = subprocess.run([size, str(work / "tbmpc_static_check")], capture_output=True, text=True).stdout.splitlines()
    text, data, bss = map(int, out[1].split()[:3])
    lib = subprocess.run([size, "-t", str(work / "libtbmpc.a")], capture_output=True, text=True).stdout.splitlines()
    lt, ld, lb = map(int, lib[-1].split()[:3])
    return {"elf": {"text": text, "data": data, "bss": bss, "flash": text + data, "ram": data + bss},
            "libtbmpc.a": {"text": lt, "data": ld, "bss": lb}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--grid", type=int, default=9, help="grid points per state component and of the waypoints")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    if not (DEMO / "controller.json").is_file():
        sys.exit("run `make demo` first (benchmarks/embedded.py reads build/demo)")
    print(f"machine: {machine()}; python {platform.python_version()}")
    result: dict = {"machine": machine()}
    with tempfile.TemporaryDirectory(prefix="tbmpc-embedded-") as t:
        tmp = Path(t)
        t0 = time.perf_counter()
        export_controller(DEMO / "sets.json", load_config(CONFIG), tmp / "c32.json", tmp / "c32", precision="float32")
        t_export = time.perf_counter() - t0
        laws = {"float64": load_controller(DEMO / "controller.json").without_time_limit(),
                "float32": load_controller(tmp / "c32.json").without_time_limit()}
        cc32 = laws["float32"].c_code
        print(f"float32 export: {t_export:.1f} s; delta {cc32.delta:.3g} (2 x {cc32.delta_measured:.3g}, "
              f"{cc32.samples} samples; {cc32.delta_verified:.3g} re-measured); QP margin {laws['float32'].solver.margin:g}")
        result["float32"] = {"export_s": t_export, "delta": cc32.delta, "cost": cc32.cost}
        for prec, art in laws.items():
            folder = tmp / f"b{prec}"
            exe = build_c(art, folder, prec, cflags="-O3 -march=native")
            gcmds, kept = grid_commands(art, args.grid)
            wc = worst_case(exe, gcmds)
            mcmds = manoeuvre(art)
            wm = worst_case(exe, mcmds)
            ins = callgrind(build_c(art, tmp / f"g{prec}", prec, cflags="-O2 -g"), mcmds, tmp)
            med, p99 = timed(exe, mcmds)
            sizes = {"cortex-m4": arm_size(folder, "arm-none-eabi-gcc", M4, ["--specs=nosys.specs"]),
                     "arm-linux-gnueabihf": arm_size(folder, "arm-linux-gnueabihf-gcc", [], [])}
            row = {"grid_pairs": kept, "grid": wc, "manoeuvre": wm, "instructions_per_step": ins,
                   "median_us": med, "p99_us": p99, "size": sizes, "max_iter_setting": art.solver.max_iter}
            result[prec] = {**result.get(prec, {}), **row}
            print(f"\n{prec} (law {art.law}, N = {art.N}):")
            print(f"  grid {args.grid}^3 x {args.grid} ({kept} pairs in the domain of attraction, {wc['steps']} steps): "
                  f"worst {wc['max_iterations']} DAQP iterations per step, p99 {wc['p99_iterations']:.0f}, "
                  f"fallbacks {wc['fallbacks']}, C resets refused {wc['resets_refused']} (cap {art.solver.max_iter})")
            print(f"  manoeuvre ({wm['steps']} steps, far jumps): worst {wm['max_iterations']} iterations, fallbacks "
                  f"{wm['fallbacks']}; {ins:,.0f} instructions per step (callgrind, -O2)" if ins else
                  f"  manoeuvre: worst {wm['max_iterations']} iterations (valgrind not installed)")
            print(f"  measured (-O3 -march=native, this machine): median {med:.1f} us, p99 {p99:.1f} us per step")
            for tgt, sz in sizes.items():
                if sz and "elf" in sz:
                    e = sz["elf"]
                    print(f"  {tgt}: law linked alone flash {e['flash']:,} B (text {e['text']:,}), RAM {e['ram']:,} B "
                          f"(bss {e['bss']:,}, the static tbmpc_t); libtbmpc.a text {sz['libtbmpc.a']['text']:,} B")
                else:
                    print(f"  {tgt}: {'not installed' if sz is None else sz['error']}")
    if args.out:
        args.out.write_text(json.dumps(result, indent=1, default=float))


if __name__ == "__main__":
    main()
