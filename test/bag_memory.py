"""What the bag writer keeps in memory while it records (tracemalloc): shared by
test/test_bag.py and test/bench/recorder_memory.py."""
from __future__ import annotations

import gc
import os
import random
import shutil
import tempfile
import tracemalloc

from tmd_control.recording.bag import BagWriter

#: the rig's 1 kHz topics as the recorder records them
TOPICS = (("/relative_displacement", "sensor_msgs/msg/JointState"),
          ("/relative_velocity", "sensor_msgs/msg/JointState"),
          ("/ground_truth", "sensor_msgs/msg/JointState"),
          ("/disturbance_force", "geometry_msgs/msg/WrenchStamped"),
          ("/actuator_force", "geometry_msgs/msg/WrenchStamped"),
          ("/clock", "rosgraph_msgs/msg/Clock"))


def kept_bytes(chunks: int, per_chunk: int, rate: float, max_bag_duration: float = 0.0, topics=TOPICS,
               size: int = 120) -> dict:
    """Write ``chunks`` chunks of ``per_chunk`` random ``size``-byte messages on ``topics`` in turn (log
    time advancing at ``rate`` messages/s);
    the bytes still allocated at the end against those after the first chunk (tracemalloc), in all
    and in the mcap package and in our bag.py, and the number of files."""
    d = tempfile.mkdtemp(prefix="tmd_recmem_")
    try:
        bag = BagWriter(os.path.join(d, "bag"), flush_s=1e9, max_bag_duration=max_bag_duration)  # flushes: ours
        for name, typ in topics:
            bag.add_topic(name, typ)
        # incompressible: the index's sizes and offsets above Python's cached small ints
        data = random.Random(0).randbytes(size)
        t0, dt = 1_700_000_000 * 10**9, int(1e9 / rate)
        was = tracemalloc.is_tracing()
        tracemalloc.start(1)
        n = 0
        for c in range(chunks):
            for _ in range(per_chunk):
                bag.write(topics[n % len(topics)][0], data, t0 + n * dt)
                n += 1
            bag.flush()
            if c == 0:
                gc.collect()
                before = tracemalloc.take_snapshot()
        gc.collect()
        after = tracemalloc.take_snapshot()
        if not was:
            tracemalloc.stop()
        diff = after.compare_to(before, "filename")

        def of(part: str) -> int:
            return sum(s.size_diff for s in diff if part in s.traceback[0].filename)
        out = {"all": sum(s.size_diff for s in diff), "mcap": of(os.sep + "mcap" + os.sep),
               "bag_py": of(os.path.join("recording", "bag.py")), "files": len(bag.files), "messages": n}
        bag.finish()
        return out
    finally:
        shutil.rmtree(d, ignore_errors=True)
