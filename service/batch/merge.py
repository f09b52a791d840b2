"""python -m service.batch.merge OUT: one summary.json from the shard summaries of a run.

Each shard of `python -m service.batch ... --shard I/N` writes OUT/summary-I-of-N.json; this
pools their records (counts, failures, p50) into OUT/summary.json and says which shards are
missing, so a scheduler's last step (or a person) sees whether the whole run is complete.
Exit status 0 when all N shards are there and nothing failed, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import sys
from pathlib import Path

from service.batch.summary import log_summary, merge_summaries
from service.batch.writers import write_atomic

log = logging.getLogger("service.batch.merge")
SHARD_FILE = re.compile(r"summary-(\d+)-of-(\d+)\.json$")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m service.batch.merge",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("out", type=Path, metavar="OUT", help="the output folder of the shards")
    args = p.parse_args(argv)
    logging.basicConfig(level="INFO", format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    found = {}
    for path in sorted(args.out.glob("summary-*-of-*.json")):
        match = SHARD_FILE.search(path.name)
        if match:
            found.setdefault(int(match.group(2)), {})[int(match.group(1))] = path
    if len(found) != 1:
        print(
            f"error: {args.out}: expected the shard summaries of one run "
            f"(summary-I-of-N.json), found {sum(map(len, found.values()))} for "
            f"{len(found)} shard count(s)",
            file=sys.stderr,
        )
        return 2
    ((count, shards),) = found.items()
    missing = sorted(set(range(count)) - set(shards))
    merged = merge_summaries([shards[i] for i in sorted(shards)])
    merged["missing_shards"] = missing
    write_atomic(args.out / "summary.json", json.dumps(merged, indent=1).encode())
    log_summary(merged)
    if missing:
        log.warning("missing shard(s) %s of %d", missing, count)
    return 1 if missing or merged["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
