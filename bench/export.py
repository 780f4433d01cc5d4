"""Export time and peak memory for a study of 10^5 and 10^6 relational events.

    python bench/export.py [--sizes 100000,1000000] [--repeat 3] [--keep DIR]

For each size: a synthetic study (participants x 12 main trials, ~833 events per trial: the
bulk inserts of ``tests/export/synthetic.py``) in a fresh SQLite file; then ``--repeat`` runs of
the whole export (every file, ``datapackage.json``, ``codebook.md``), each in a fresh child
process that reports its wall time and peak RSS (``ru_maxrss``). Printed beside it, measured in
the same run: a reference read of the same event rows with the bare ``sqlite3`` module (the
floor for any export), and the peak RSS of a child that only imports the export code (the
memory the export itself adds is the difference). Memory is flat when the peak RSS at 10^6
events is close to the one at 10^5.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

EVENTS_PER_TRIAL = 833
TRIALS = 12

CHILD_EXPORT = """
import json, resource, sys, time
from app.data.db import make_engine
from app.data.export.run import export
engine = make_engine(sys.argv[1])
t = time.perf_counter()
result = export(engine, sys.argv[2])
seconds = time.perf_counter() - t
print(json.dumps({"seconds": seconds, "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "events": result.rows["events"]}))
"""

CHILD_IMPORT = """
import json, resource
from app.data.db import make_engine
from app.data.export.run import export
print(json.dumps({"rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""

CHILD_REFERENCE = """
import json, sqlite3, sys, time
con = sqlite3.connect(sys.argv[1])
t = time.perf_counter()
n = 0
for row in con.execute("select trial_id, time, sender, receiver, type, weight, tick, position, text, strategy "
                       "from relational_events order by trial_id, tick, position"):
    n += 1
print(json.dumps({"seconds": time.perf_counter() - t, "rows": n}))
"""


def child(code: str, *args: str) -> dict:
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run(
        [sys.executable, "-c", code, *args], cwd=root, capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def build(path: Path, events: int) -> int:
    from app.data.db import make_engine, upgrade
    from tests.export.synthetic import fill

    url = f"sqlite:///{path}"
    upgrade(url)
    engine = make_engine(url, sqlite_synchronous="NORMAL")
    try:
        participants = max(1, round(events / (TRIALS * EVENTS_PER_TRIAL)))
        return fill(
            engine, participants=participants, trials=TRIALS, events_per_trial=EVENTS_PER_TRIAL
        )
    finally:
        engine.dispose()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="100000,1000000")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--keep", metavar="DIR", help="build the databases here and keep them")
    args = ap.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.1f} {os.getloadavg()[1]:.1f}")
    base = child(CHILD_IMPORT)["rss_mb"]
    print(f"child importing the export code only: peak RSS {base:.0f} MB")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.keep or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        for size in (int(s) for s in args.sizes.split(",")):
            db = folder / f"export-{size}.sqlite"
            if not db.exists():
                t = time.perf_counter()
                n = build(db, size)
                print(
                    f"\n{n} events: database built in {time.perf_counter() - t:.0f} s ({db.stat().st_size / 2**20:.0f} MB)"
                )
            else:
                print(f"\n{db}: reused")
            runs, refs = [], []
            for k in range(args.repeat):
                refs.append(child(CHILD_REFERENCE, str(db))["seconds"])
                out = folder / f"out-{size}-{k}"
                runs.append(child(CHILD_EXPORT, f"sqlite:///{db}", str(out)))
            secs = [r["seconds"] for r in runs]
            rss = [r["rss_mb"] for r in runs]
            size_mb = sum(p.stat().st_size for p in (folder / f"out-{size}-0").iterdir()) / 2**20
            print(
                f"export of {runs[0]['events']} events: {statistics.median(secs):.1f} s "
                f"(range {min(secs):.1f}-{max(secs):.1f}), peak RSS {statistics.median(rss):.0f} MB "
                f"(range {min(rss):.0f}-{max(rss):.0f}); {size_mb:.0f} MB written"
            )
            print(
                f"  reference, sqlite3 reading the same events: {statistics.median(refs):.1f} s "
                f"(range {min(refs):.1f}-{max(refs):.1f})"
            )
    print(f"\nload average after: {os.getloadavg()[0]:.1f} {os.getloadavg()[1]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
