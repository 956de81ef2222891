"""``make bench``: speed figures, each a ratio or a best-of-N on this machine.

* lockstep: real-time factor of the 10 s pendulum run, recorder included (best of 3)
* dds / can: added by their issues (see ``--help``)
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

__all__ = ["bench_lockstep", "main"]


def bench_lockstep(out: Path, repeats: int = 3, duration_s: float = 10.0) -> dict[str, Any]:
    """Best-of-``repeats`` real-time factor of the pendulum run, recorder included."""
    from .experiments.runs import run_pendulum

    rtf = []
    for i in range(repeats):
        d = out / f"lockstep_{i}"
        shutil.rmtree(d, ignore_errors=True)
        rtf.append(run_pendulum(d, duration_s=duration_s).summary["realtime_factor"])
    return {
        "pendulum_realtime_factor_best": max(rtf),
        "pendulum_realtime_factor_all": rtf,
        "duration_s": duration_s,
    }


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmarks and print a table; JSON goes to OUT/bench.json."""
    parser = argparse.ArgumentParser(prog="python -m hydro_bringup.bench", description=__doc__)
    parser.add_argument("--out", default="runs/bench")
    parser.add_argument("--only", choices=("lockstep", "dds", "can"), default=None)
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {"started": time.strftime("%Y-%m-%dT%H:%M:%S")}
    benches = {"lockstep": bench_lockstep}
    for name, fn in benches.items():
        if args.only and args.only != name:
            continue
        results[name] = fn(out)
    (out / "bench.json").write_text(json.dumps(results, indent=2) + "\n")
    table = Table(title="hydro benchmarks (this machine)")
    table.add_column("figure")
    table.add_column("value", justify="right")
    for name, vals in results.items():
        if isinstance(vals, dict):
            for k, v in vals.items():
                table.add_row(f"{name}.{k}", f"{v:.4g}" if isinstance(v, float) else str(v))
    Console().print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
