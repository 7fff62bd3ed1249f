"""The animation's cost: the fast renderer against the matplotlib one, in one run, and the browser player's size.

    PYTHONPATH=. python benchmarks/animation.py [--run DIR] [--stop-time T] [--repeats N] [--no-old]
                                                [--out FILE.json]

Without ``--run`` the nominal scenario (``scenarios/paper_nominal.toml``, 20 s, or ``--stop-time T``) is run
first into a temporary directory. Then, each renderer in the same process, interleaved ``--repeats`` times:
:func:`cdpr_cosim.viz.animate.animate` writing the run's GIF at 25 fps (501 frames for 20 s): wall time, and
CPU time of this process plus its GIF workers (what the GIF costs on idle cores, whatever else the machine
runs); the fast renderer once with one process too. Printed: the best wall and CPU time of each, their ratio
(old / new), the frames, the GIF sizes, and the HTML player's size and time. The machine may be shared: the
load average before and after is printed with the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from cdpr_cosim.errors import run_command  # noqa: E402
from cdpr_cosim.viz.animate import animate  # noqa: E402
from cdpr_cosim.viz.cli import load  # noqa: E402
from cdpr_cosim.viz.gif import gif_workers  # noqa: E402


def _cpu() -> float:
    """User + system time [s] of this process and of its reaped children (the GIF workers)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _measure(data, out: Path, **kwargs) -> dict:  # noqa: ANN001
    cpu, wall = _cpu(), time.perf_counter()
    result = animate(data, out, **kwargs)
    return {"wall_s": time.perf_counter() - wall, "cpu_s": _cpu() - cpu, "frames": result.frames,
            "bytes": out.stat().st_size}


def _best(samples: list[dict]) -> dict:
    return {"wall_s": min(s["wall_s"] for s in samples), "cpu_s": min(s["cpu_s"] for s in samples),
            "frames": samples[0]["frames"], "bytes": samples[0]["bytes"], "samples": samples}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", type=Path, help="a run directory (default: run the nominal scenario first)")
    p.add_argument("--stop-time", type=float, default=None, help="stop time of the nominal run made [s]")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--no-old", action="store_true", help="skip the matplotlib renderer")
    p.add_argument("--out", type=Path, help="write the figures as JSON")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="cdpr-anim-bench-") as tmp:
        work = Path(tmp)
        run = args.run
        if run is None:
            from dataclasses import replace

            from cdpr_cosim.runs.run import run_scenario
            from cdpr_cosim.scenario.parse import load_scenario

            run = work / "run"
            sc = load_scenario(ROOT / "scenarios" / "paper_nominal.toml")
            if args.stop_time is not None:
                sc = replace(sc, stop_time=args.stop_time)
            run_scenario(sc, run, plots=False)
        _, _, _, data = load(run)
        load_before = os.getloadavg()
        fast, fast1, old = [], [], []
        for _ in range(max(1, args.repeats)):
            fast.append(_measure(data, work / "fast.gif"))
            if not args.no_old:
                old.append(_measure(data, work / "old.gif", renderer="matplotlib"))
        fast1.append(_measure(data, work / "fast1.gif", workers=1))
        html = _measure(data, work / "player.html")
        load_after = os.getloadavg()
    record = {"run": str(args.run or "scenarios/paper_nominal.toml"), "rows": len(data.time),
              "gif_workers": gif_workers(fast[0]["frames"]), "cpus": os.cpu_count(),
              "load_before": load_before, "load_after": load_after,
              "fast": _best(fast), "fast_one_process": _best(fast1), "html_player": html}
    f = record["fast"]
    print(f"{f['frames']} frames of {len(data.time)} rows; load average {load_before[0]:.2f} before, "
          f"{load_after[0]:.2f} after ({os.cpu_count()} cores)")
    procs = f"{record['gif_workers']} process" + ("es" if record["gif_workers"] > 1 else "")
    print(f"fast renderer, GIF ({procs}): {f['wall_s']:.2f} s wall, {f['cpu_s']:.2f} s CPU, "
          f"{f['bytes'] / 1e6:.2f} MB")
    f1 = record["fast_one_process"]
    print(f"fast renderer, GIF (1 process):   {f1['wall_s']:.2f} s wall, {f1['cpu_s']:.2f} s CPU")
    if old:
        record["old"] = o = _best(old)
        record["ratio_wall"] = o["wall_s"] / f["wall_s"]
        record["ratio_cpu"] = o["cpu_s"] / f["cpu_s"]
        print(f"matplotlib renderer, GIF:        {o['wall_s']:.2f} s wall, {o['cpu_s']:.2f} s CPU, "
              f"{o['bytes'] / 1e6:.2f} MB")
        print(f"ratio old / new: {record['ratio_wall']:.1f}x wall, {record['ratio_cpu']:.1f}x CPU")
    print(f"HTML player: {html['bytes'] / 1e6:.3f} MB ({html['bytes']} bytes), {html['frames']} frames, "
          f"{html['wall_s']:.2f} s")
    if args.out:
        args.out.write_text(json.dumps(record, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_command(main, "python benchmarks/animation.py"))
