"""Benchmark: ``tbmpc ingest`` of a 10-minute log with a camera topic to skip (docs/design.md §7).

The log: 120 Hz mocap (PoseStamped), 20 Hz commands (Twist), 200 Hz truth, and a
10 Hz 640×360 rgb8 camera (sensor_msgs/Image, 691 200 bytes a frame, 4.1 GB raw),
bare MCAP with zstd chunks (the writer's default). Target: ingest under 5 s; unused
topics are never decoded.

Camera frames are synthetic (a moving gradient and bars, see ``frame``): zstd packs them
about 9:1 (a 450 MB file), while every frame is still decompressed and CRC-checked,
because the camera shares its chunks with the mocap. ``--noise 3`` adds sensor noise so
the frames compress like a real camera's (~1.1:1, a 3.6 GB file): then zstd
decompression (~5 s for 4 GB) and the sha256 of the source (~2.4 s) dominate and the
5 s target is out of reach on two cores — the figures say so rather than hide it.

Prints the machine, messages per second, the time per part (container read with CRCs,
decode + extract, resample + states + flags = the rest) and, as a baseline measured in the same
run, the mcap library's own reader with mcap-ros2-support decoding the same two topics.

    .venv/bin/python benchmarks/ingest.py [--minutes 10] [--noise 0] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from logs_helpers import CFG  # noqa: E402  (the ingest tests' config: tests/logs_helpers.py)
from logs_synth import synth_record  # noqa: E402  (tests/logs_synth.py: analytic trajectory, known truth)
from tbmpc_cli.core.config import parse_config  # noqa: E402
from tbmpc_cli.logs.extract import extract_command, extract_pose  # noqa: E402
from tbmpc_cli.stages.ingest import ingest_logs  # noqa: E402
from tbmpc_cli.logs.reader import read_log  # noqa: E402
from tbmpc_cli.logs.writer import ExtraTopic, write_flight  # noqa: E402

W, H = 640, 360


def frame(i: int, noise: float, rng: np.random.Generator) -> np.ndarray:
    """A 360×640 rgb8 frame: a gradient drifting with i and vertical bars (+ optional noise)."""
    x = (np.arange(W)[None, :] + 3 * i) % 256
    y = np.arange(H)[:, None]
    img = np.empty((H, W, 3), dtype=np.uint8)
    img[..., 0] = (x + y // 2) % 256
    img[..., 1] = (2 * y + i) % 256
    img[..., 2] = np.where((x // 32) % 2 == 0, 40, 200)
    if noise:
        img = np.clip(img + rng.normal(0, noise, img.shape), 0, 255).astype(np.uint8)
    return img.reshape(-1)


def make_log(path: Path, minutes: float, noise: float) -> tuple[int, float]:
    rec = synth_record(duration=60.0 * minutes, seed=7, noise=5e-4)
    t_cam = rec.pose.stamp[0] + np.arange(int(600 * minutes)) / 10.0
    rng = np.random.default_rng(0)
    msgs = ({"header": {"stamp": float(t), "frame_id": "camera"}, "height": H, "width": W, "encoding": "rgb8",
             "step": 3 * W, "data": frame(i, noise, rng)} for i, t in enumerate(t_cam))
    cam = ExtraTopic("/ardrone/front/image_raw", "sensor_msgs/msg/Image", t_cam, msgs)
    t0 = time.perf_counter()
    write_flight(rec, path, "mcap", extra=[cam])
    n = len(rec.pose.stamp) + len(rec.cmd.log_time) + len(rec.truth.log_time) + len(t_cam)
    return n, time.perf_counter() - t0


def baseline(path: Path, topics: list[str]) -> tuple[int, float]:
    """The mcap library's reader + mcap-ros2-support decoder over the same two topics."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    t0 = time.perf_counter()
    n = 0
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()], validate_crcs=True)
        for _s, _c, _m, msg in reader.iter_decoded_messages(topics=topics):
            n += 1
    return n, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--noise", type=float, default=0.0, help="camera sensor noise (std, 8-bit levels)")
    ap.add_argument("--keep", type=Path, default=None, help="write the log into this folder and keep it")
    ap.add_argument("--no-baseline", action="store_true")
    args = ap.parse_args()
    print(f"machine: {platform.machine()} {platform.processor() or ''} {platform.system()} {platform.release()}, "
          f"{os.cpu_count()} cpus, python {platform.python_version()}")
    cfg = parse_config(CFG)
    with tempfile.TemporaryDirectory(dir=args.keep) as tmp:  # the log is removed unless --keep
        path = (args.keep or Path(tmp)) / "bench.mcap"
        n_all, t_write = make_log(path, args.minutes, args.noise)
        size = path.stat().st_size
        print(f"log: {args.minutes:g} min, {n_all} messages (camera {int(600 * args.minutes)} frames, "
              f"{int(600 * args.minutes) * W * H * 3 / 1e9:.2f} GB raw), file {size / 1e6:.1f} MB, written in {t_write:.1f} s")
        topics = [cfg.log.pose.topic, cfg.log.command.topic]
        # parts, each timed alone (cold parts first: the page cache is warm from the write)
        t0 = time.perf_counter()
        raw = read_log(path, set(topics))
        t_read = time.perf_counter() - t0
        t0 = time.perf_counter()
        extract_pose(path, raw.messages[topics[0]], "header", "log.pose")
        extract_command(path, raw.messages[topics[1]], "header", {"x": "linear.x", "y": "linear.y"}, 1.0, "log.command")
        t_decode = time.perf_counter() - t0
        t0 = time.perf_counter()
        ds = ingest_logs([path], cfg)
        t_total = time.perf_counter() - t0
        n_used = sum(len(m.data) for m in raw.messages.values())
        print(f"ingest total: {t_total:.2f} s (target < 5 s) -> {len(ds.t)} samples, {int(ds.valid.sum())} valid")
        print(f"  container read + CRC (all chunks, only 2 topics kept): {t_read:.2f} s")
        print(f"  decode + extract ({n_used} messages):                 {t_decode:.2f} s")
        print(f"  resample + states + flags + sha256 (the rest):        {max(t_total - t_read - t_decode, 0):.2f} s")
        print(f"  throughput: {n_all / t_total:,.0f} messages/s of the log, {n_used / t_total:,.0f} used messages/s, "
              f"{size / t_total / 1e6:,.0f} MB/s of file")
        cfg_path = Path(tmp) / "bench.yaml"
        cfg_path.write_text(CFG)
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "tbmpc_cli", "--quiet", "ingest", str(path), "--config", str(cfg_path),
                               "--out", str(Path(tmp) / "dataset.npz")], capture_output=True, text=True, cwd=ROOT)
        t_cli = time.perf_counter() - t0
        print(f"tbmpc ingest end to end (new process: imports, ingest, dataset.npz/json with input sha256s): "
              f"{t_cli:.2f} s, exit {proc.returncode}")
        if not args.no_baseline:
            n_b, t_b = baseline(path, topics)
            print(f"baseline (mcap reader + mcap-ros2-support decoder, same 2 topics, CRCs on): {t_b:.2f} s for "
                  f"{n_b} messages -> ours is {t_b / (t_read + t_decode):.1f}x faster at read + decode")


if __name__ == "__main__":
    main()
