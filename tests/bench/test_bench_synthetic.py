"""Benchmark: synthetic archive build time and rendering throughput (`make bench`).

Targets: the tiny preset in at most 5 s, the demo preset in at most 90 s on 2 cores; the
strip preset in at most 15 minutes and 8 GB of resident memory.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time
from pathlib import Path

from pipeline.synthetic.archive import build_archive
from pipeline.synthetic.presets import preset


def _build(name: str, out: Path) -> dict:
    started = time.perf_counter()
    manifest = build_archive(preset(name), out)
    seconds = time.perf_counter() - started
    build = manifest["build"]
    print(
        f"\n{name}: {len(manifest['images'])} images, {build['pixels'] / 1e6:.2f} Mpx in "
        f"{seconds:.1f} s ({build['megapixels_per_second']:.2f} Mpx/s overall, "
        f"{build['render_megapixels_per_second']:.2f} Mpx/s rendering with photometry, "
        f"noise and file writing)"
    )
    return {"seconds": seconds, **build}


def test_tiny_and_demo_build_times(tmp_path: Path):
    _build("tiny", tmp_path / "warm-up")  # compiles the numba kernels once
    tiny = _build("tiny", tmp_path / "tiny")
    demo = _build("demo", tmp_path / "demo")
    assert tiny["seconds"] <= 5.0
    assert demo["seconds"] <= 90.0


def test_strip_build_time_and_peak_memory(tmp_path: Path):
    """The scale benchmarks' input, as a user builds it: ``ohrc synth OUT --preset strip``
    (two 12 000 x 8 000 images), in a process of its own so that its peak resident memory
    is its own. Targets: minutes on 2 cores, well under 8 GB."""
    out = tmp_path / "strip"
    started = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "server.cli", "synth", str(out), "--preset", "strip"],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    seconds = time.perf_counter() - started
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    peak_gb = usage.ru_maxrss * 1024 / 1e9
    build = json.loads((out / "manifest.json").read_text())["build"]
    print(
        f"\nstrip: {build['pixels'] / 1e6:.0f} Mpx in {seconds:.0f} s, CPU "
        f"{usage.ru_utime + usage.ru_stime:.0f} s "
        f"({build['render_megapixels_per_second']:.2f} Mpx/s rendering), "
        f"peak resident memory {peak_gb:.2f} GB"
    )
    assert peak_gb < 8.0
    assert seconds <= 900.0
