"""A long event-only RPG folder from a short simulated one: its events.txt repeated, each
copy shifted by the recording's length, for measuring `spikeflow infer`'s memory on a
recording of any length (issue 34). Usage:

    python3 tile_events.py data/sim3d-room_flying1 600 /tmp/room-10min

writes /tmp/room-10min/events.txt covering 600 s (the scene restarts every 5 s)."""

import os
import sys


def main(src, seconds, out):
    with open(os.path.join(src, "events.txt")) as f:
        rows = [line.split() for line in f if line.strip()]
    times = [float(r[0]) for r in rows]
    period = times[-1] + 1e-6
    copies = int(-(-float(seconds) // period))
    os.makedirs(out, exist_ok=True)
    tmp = os.path.join(out, ".events.txt.partial")
    with open(tmp, "w") as f:
        for k in range(copies):
            shift = k * period
            f.writelines(
                f"{t + shift:.6f} {r[1]} {r[2]} {r[3]}\n" for t, r in zip(times, rows)
            )
    os.replace(tmp, os.path.join(out, "events.txt"))
    print(f"{copies} copies of {len(rows)} events: {copies * period:.1f} s in {out}")


if __name__ == "__main__":
    main(*sys.argv[1:4])
