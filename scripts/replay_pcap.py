"""Replay a Velodyne capture (or a simulated scenario, `sim:NAME[:SEED]`) onto UDP with its original timing.

    python scripts/replay_pcap.py FILE [--to 127.0.0.1:2368] [--rate 1.0] [--loop]

The same as `lopf replay`.
"""

from __future__ import annotations

import argparse
import sys

from lopf.errors import LopfError
from lopf.replay import replay_source


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("source", help="a .pcap/.pcapng capture, or sim:NAME[:SEED]")
    ap.add_argument("--to", default="127.0.0.1:2368", help="where the data packets go (HOST:PORT)")
    ap.add_argument("--rate", type=float, default=1.0, help="speed of the replay (2.0: twice as fast)")
    ap.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    args = ap.parse_args()
    try:
        stats = replay_source(args.source, to=args.to, rate=args.rate, loop=args.loop)
    except LopfError as err:
        print(f"replay_pcap: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    print(f"sent {stats.data} data and {stats.position} position packets ({stats.passes} pass(es))")
    return 0


if __name__ == "__main__":
    sys.exit(main())
