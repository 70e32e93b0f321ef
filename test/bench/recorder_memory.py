"""Benchmark: what the bag writer keeps in memory while it records, per chunk and per message.

    python test/bench/recorder_memory.py [--minutes 1] [--rate 5000] [--flush 0.25]

The recorder's resident memory grows during a soak (about +0.25 MB a minute at the rig's
5,000 messages/s). This writes the same traffic through ``BagWriter`` (no ROS: synthetic
random 120-byte messages on the rig's six 1 kHz topics, log times advancing at ``--rate``, a chunk
finished every ``--flush`` s of that time, as the recorder's ``flush_period`` does) and
measures with tracemalloc what stays allocated, and where:

- at the rig's rate: bytes kept per chunk, per minute, per million messages, per hour;
- with ten times fewer messages per chunk and the same number of chunks: if the growth is
  per chunk, not per message, the two per-chunk figures agree (ratio ~1);
- with the bag split every quarter of the run (``max_bag_duration``): what remains at the end.

The growth is the MCAP summary's chunk index, one ChunkIndex (with one message-index offset
per channel) per chunk, which the mcap Writer keeps until the file is closed, because the
summary written at close must list every chunk. It is bounded per file: a split starts a new
Writer. Not a test: figures to read.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))  # test/
from bag_memory import TOPICS, kept_bytes  # noqa: E402

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=1.0, help="recorded time at the rig's rate [min]")
    ap.add_argument("--rate", type=float, default=5000.0, help="messages per second to the recorder")
    ap.add_argument("--flush", type=float, default=0.25, help="recorder.flush_period: a chunk every this many s")
    a = ap.parse_args(argv)
    per_chunk = max(1, round(a.rate * a.flush))
    chunks = max(8, round(a.minutes * 60.0 / a.flush))
    t = time.perf_counter()
    print(f"recorder memory: {chunks} chunks of {per_chunk} messages ({chunks * per_chunk:,} messages, "
          f"{chunks * a.flush / 60:.1f} min at {a.rate:g}/s), random 120-byte messages on {len(TOPICS)} topics",
          flush=True)
    rig = kept_bytes(chunks, per_chunk, a.rate)
    few = kept_bytes(chunks, max(1, per_chunk // 10), a.rate / 10)
    split = kept_bytes(chunks, per_chunk, a.rate, max_bag_duration=chunks * a.flush / 4)
    n = chunks - 1  # counted from the end of the first chunk
    per = rig["all"] / n
    chunks_per_min = 60.0 / a.flush
    print(f"kept per chunk: {per:.0f} B in all, {rig['mcap'] / n:.0f} B of it in the mcap package "
          f"(its chunk index; the rest: the time stamps it holds), {rig['bag_py'] / n:+.1f} B in recording/bag.py")
    print(f"  = {per * chunks_per_min / 1e6:.3f} MB/min, {per * chunks_per_min * 60 / 1e6:.1f} MB/h, "
          f"{per / per_chunk:.2f} MB per million messages (at {per_chunk} messages a chunk)")
    print(f"{per_chunk // 10 or 1} messages a chunk, same chunks: {few['all'] / n:.0f} B per chunk "
          f"(ratio to {per_chunk} a chunk: {few['all'] / rig['all']:.2f}; per message: growth is per chunk "
          f"if ~1)")
    print(f"split every {chunks * a.flush / 4:.0f} s ({split['files']} files): {split['all'] / 1e3:.1f} kB kept at "
          f"the end, against {rig['all'] / 1e3:.1f} kB unsplit (ratio {split['all'] / rig['all']:.2f}: "
          f"the last file's chunks and a file's fixed state)")
    print(f"({time.perf_counter() - t:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
