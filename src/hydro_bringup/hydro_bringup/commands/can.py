"""``hydro can decode FILE``: a CAN log of a run (``hydro launch rig --can-log``, or any
python-can reads) told frame by frame in CANopen terms, with the rig database's signals."""

from __future__ import annotations

import argparse
import time
from collections import Counter
from typing import Any

from ..ui import console

__all__ = ["register"]


def cmd_can_decode(args: argparse.Namespace) -> int:
    """Print every frame of the log decoded, then the frames by service and direction."""
    import cantools
    from rich.table import Table

    from hydro_can_driver.log_decode import decode_log
    from hydro_runtime.config_paths import find_config

    try:
        dbc = args.dbc or find_config("rig.dbc")
        db = cantools.database.load_file(str(dbc))
    except (OSError, ValueError, cantools.database.UnsupportedDatabaseFormatError) as exc:
        console.print(f"[red]CAN database: {exc}[/red]")
        return 2
    wanted = {s.lower() for s in args.service or ()}
    counts: Counter[tuple[str, str]] = Counter()
    first = last = None
    shown = 0
    try:
        for frame in decode_log(args.file, db):
            counts[(frame.service, "Rx" if frame.rx else "Tx")] += 1
            first = frame.t_s if first is None else first
            last = frame.t_s
            if args.summary or (wanted and frame.service.lower() not in wanted):
                continue
            if args.limit and shown >= args.limit:
                continue
            print(frame.line(0.0 if args.absolute else first))
            shown += 1
    except (OSError, ValueError) as exc:
        console.print(f"[red]cannot read {args.file}: {exc}[/red]")
        return 2
    total = sum(counts.values())
    title = f"{args.file}: {total} frames"
    if first is not None and last is not None:
        title += f" over {last - first:.3f} s"
        if first > 1e9:  # a clock of the epoch (a real-time run), not a simulated one
            start = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(first))
            title += f" from {start}.{int(first % 1 * 1e6):06d}"
    # the title on a line of its own: a table's title wraps to the table's width, which
    # would break a long path (and the count after it) over lines
    console.print(title, soft_wrap=True, markup=False, highlight=False)
    table = Table()
    for col in ("service", "Rx", "Tx"):
        table.add_column(col, justify="left" if col == "service" else "right")
    for service in sorted({s for s, _ in counts}):
        table.add_row(service, str(counts[(service, "Rx")]), str(counts[(service, "Tx")]))
    console.print(table)
    return 0 if total else 1


def register(sub: Any) -> None:
    """Add ``hydro can`` to the CLI's subparsers."""
    p = sub.add_parser("can", help="CAN logs of the rig: decode a recorded bus")
    can_sub = p.add_subparsers(dest="can_command", required=True)
    d = can_sub.add_parser(
        "decode",
        help="print a CAN log decoded: CANopen services (NMT, SDO, PDO, EMCY, heartbeat) "
        "and the rig database's signals",
        description="Reads FILE with python-can's reader for its suffix (.blf, .asc, .trc, "
        ".log, .csv, ...) and prints one line per frame: time [s] from the first frame, "
        "direction, COB-ID, service, node, what it says and its signals in SI units; then "
        "the frames by service. Exit 1 when the log holds no frame.",
    )
    d.add_argument("file", help="CAN log (hydro launch rig --can-log FILE)")
    d.add_argument("--dbc", default=None, help="CAN database (default: the rig's config/rig.dbc)")
    d.add_argument("--service", action="append",
                   help="only this service (NMT, SDO request, SDO response, TPDO1, RPDO1, "
                   "EMCY, heartbeat); repeatable")  # fmt: skip
    d.add_argument("--limit", type=int, default=0, help="print at most this many frames (0: all)")
    d.add_argument("--summary", action="store_true", help="only the table of frames by service")
    d.add_argument("--absolute", action="store_true",
                   help="times on the log's clock [s] (a run's: the bag's), not from the first "
                   "frame")  # fmt: skip
    d.set_defaults(func=cmd_can_decode)
