"""Replay page at scale: file size per robot-step, time to write, and frame time in headless Chromium.

Runs the 1,000-robot circle (radius 200 m, Guo & Zuo's spacing) for 2,000 steps,
writes its replay page, loads it in a headless Chromium (software rendering,
``--disable-gpu``) and plays it with the page's own player, timing every
``requestAnimationFrame`` callback: ``draw`` is the time spent drawing one
frame, ``interval`` the time between frames (16.7 ms = 60 fps).

    python benchmarks/replay_bench.py [--n 1000] [--steps 2000] [--seconds 8] [--repeat 3]

Needs ``chromium`` and ``chromedriver`` on PATH and ``selenium``.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from bvcnav import io, scenarios, simulate
from bvcnav.viz import replay

LAYERS = {
    "default (cells, paths 10 s, goals, center)": {},
    "all layers, whole paths": {"targets": True, "starts": True, "trail": "all"},
    "robots only": {"cells": False, "paths": False, "goals": False, "center": False},
}


def start_browser(profile: str):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if not chromium or not driver:
        raise SystemExit("chromium and chromedriver are needed (Debian: apt-get install chromium chromium-driver)")
    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for flag in (
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--force-device-scale-factor=1",
        "--window-size=1280,800",
        f"--user-data-dir={profile}",
    ):
        options.add_argument(flag)
    return webdriver.Chrome(service=Service(driver), options=options)


def timed(label: str, fn, timings: dict):
    t0 = time.perf_counter()
    out = fn()
    timings[label] = time.perf_counter() - t0
    return out


def play(driver, layers: dict, seconds: float) -> tuple[list[float], list[float]]:
    """Play from step 0 for ``seconds``; returns the draw, frame-interval and back-canvas times, ms."""
    driver.execute_script(
        """
        const r = window.bvcReplay, opts = arguments[0];
        for (const name of ['cells', 'paths', 'targets', 'goals', 'center', 'starts']) r.setLayer(name, true);
        r.setLayer('targets', false); r.setLayer('starts', false);
        document.getElementById('trail').selectedIndex = 0;  // last 10 s
        for (const [k, v] of Object.entries(opts)) {
            if (k === 'trail') document.getElementById('trail').value = v; else if (k !== 'speed') r.setLayer(k, v);
        }
        document.getElementById('speed').value = opts.speed || document.getElementById('speed').dataset.default;
        r.setStep(0); r.perf.draw.length = 0; r.perf.interval.length = 0; r.perf.back.length = 0;
        r.setPlaying(true);
        """,
        layers,
    )
    time.sleep(seconds)
    return driver.execute_script(
        "const r = window.bvcReplay; r.setPlaying(false);"
        "return [r.perf.draw.slice(), r.perf.interval.slice(), r.perf.back.slice()];"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--seconds", type=float, default=8.0, help="playback time per measurement")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        t0 = time.perf_counter()
        sc = scenarios.circle(n=args.n, radius=20.0 * max(args.n, 100) / 100, seed=0, max_steps=args.steps)
        result = simulate(sc)
        print(f"simulate: {result.steps} steps of {args.n} robots in {time.perf_counter() - t0:.1f} s")
        io.save_result(result, out)
        result = io.load_result(out)  # as `bvcnav view DIR` sees it (no recorded cells)
        parts: dict[str, float] = {}
        timed("status (Navigator replay)", lambda: replay.step_status(result), parts)
        timed("min distances", lambda: replay.min_distances(result.positions), parts)
        every = replay.default_cells_every(args.n, result.steps)
        stored = replay.cell_steps(result.steps, every)
        timed(f"cells of {len(stored)} steps", lambda: replay._cells_and_targets(result, stored), parts)
        page = out / "replay.html"
        timed("write_replay (all of it)", lambda: replay.write_replay(result, page), parts)
        size = page.stat().st_size
        robot_steps = (result.steps + 1) * args.n
        print(f"page: {size / 2**20:.1f} MiB, {size / robot_steps:.1f} bytes per robot-step, cells every {every} steps")
        payload = replay.replay_payload(result)
        for key in ("positions", "status"):
            print(f"  {key:10s} {len(payload[key]) / robot_steps:5.2f} bytes per robot-step")
        cells = sum(len(payload["cells"][k]) for k in ("counts", "vertices", "targets"))
        per_cell = cells / (len(stored) * args.n)
        print(f"  cells      {cells / robot_steps:5.2f} bytes per robot-step ({per_cell:.1f} per stored cell)")
        for label, seconds in parts.items():
            print(f"  python: {label:32s} {seconds:6.2f} s")

        driver = start_browser(str(out / "profile"))
        try:
            loads = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                driver.get(page.as_uri())
                while not driver.execute_script("return Boolean(window.bvcReplay)"):
                    time.sleep(0.02)
                loads.append(time.perf_counter() - t0)
            print(f"browser: page load to first frame {statistics.median(loads):.2f} s (median of {args.repeat})")
            speed = driver.execute_script("return document.getElementById('speed').dataset.default")
            print(f"playback at the page's default speed {speed}x real time (the whole run in about 20 s)")
            print(
                "| layers | draw median (ms) | draw p95 (ms) | back canvas (ms, redraws) |"
                " frame interval median (ms) | interval p95 (ms) | fps |"
            )
            print("|---|---:|---:|---:|---:|---:|---:|")
            for label, layers in LAYERS.items():
                runs = [play(driver, layers, args.seconds) for _ in range(args.repeat)]
                med = lambda xs, q=50: statistics.median(float(np.percentile(x, q)) if len(x) else 0.0 for x in xs)  # noqa: E731
                draws, intervals, backs = zip(*runs)
                im = med(intervals)
                redraws = statistics.median(len(b) / max(len(d), 1) for b, d in zip(backs, draws))
                print(
                    f"| {label} | {med(draws):.1f} | {med(draws, 95):.1f} | {med(backs):.1f} ({redraws:.0%} of"
                    f" frames) | {im:.1f} | {med(intervals, 95):.1f} | {1000 / im:.0f} |"
                )
        finally:
            driver.quit()


if __name__ == "__main__":
    main()
