"""A bag as arrays: decode the rig's topics in bulk (tools layer, no ROS imports).

Works on any rosbag2 MCAP: topics are matched by name (with or without a namespace)
and type; unknown ones are ignored, missing ones reported in ``missing``.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from tmd_control.recording import cdr
from tmd_control.recording.bag import BagData, read_bag

WANTED = {
    "relative_displacement": "sensor_msgs/msg/JointState",
    "relative_velocity": "sensor_msgs/msg/JointState",
    "actuator_force": "geometry_msgs/msg/WrenchStamped",
    "ground_truth": "sensor_msgs/msg/JointState",
    "disturbance_force": "geometry_msgs/msg/WrenchStamped",
    "design": "std_msgs/msg/String",
}


def decode_string(data: bytes) -> str:
    """std_msgs/msg/String CDR → str."""
    n = int.from_bytes(data[4:8], "little")
    return data[8:8 + n - 1].decode("utf-8", errors="replace")


@dataclass
class Series:
    """One topic's samples: header stamp [ns], log time [ns] and value columns."""

    stamp: np.ndarray
    log_time: np.ndarray
    values: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.stamp)


@dataclass
class RunData:
    path: str
    bag: BagData
    topics: dict[str, str]  #: short name → topic found in the bag
    series: dict[str, Series] = field(default_factory=dict)
    designs: list[tuple[int, dict]] = field(default_factory=list)  #: (log_time, design JSON)
    missing: list[str] = field(default_factory=list)
    t0: int = 0  #: time origin [ns] (first ground-truth stamp)

    @property
    def design(self) -> dict | None:
        """The design the run ended with (the newest on ``design``)."""
        return self.designs[-1][1] if self.designs else None

    def t(self, name: str, which: str = "stamp") -> np.ndarray:
        """Seconds from the time origin."""
        s = self.series[name]
        return (getattr(s, which) - self.t0) * 1e-9


def _find(bag: BagData, short: str, type_name: str) -> str | None:
    for topic, typ in bag.types.items():
        if (topic == short or topic.endswith("/" + short)) and typ == type_name:
            return topic
    return None


def load(path: str) -> RunData:
    """Read a bag and decode the rig's topics into arrays."""
    bag = read_bag(path)
    topics, missing = {}, []
    for short, typ in WANTED.items():
        found = _find(bag, short, typ)
        if found:
            topics[short] = found
        else:
            missing.append(short)
    run = RunData(path, bag, topics, missing=missing)
    for short in ("relative_displacement", "relative_velocity", "ground_truth"):
        if short in topics:
            msgs = bag.messages[topics[short]]
            dec = [cdr.decode_joint_state(b) for _, _, b in msgs]
            vals = {}
            if short == "relative_displacement":
                vals = _joints(dec, "position", ("main_mass", "tmd"), ("x1", "x2"))
            elif short == "relative_velocity":
                vals = _joints(dec, "velocity", ("main_mass", "tmd"), ("v1", "v2"))
            else:
                vals.update(_joints(dec, "position", ("floor", "main_mass", "tmd"), ("z0", "z1", "z2")))
                vals.update(_joints(dec, "velocity", ("floor", "main_mass", "tmd"), ("v0", "v1", "v2")))
                vals.update(_joints(dec, "effort", ("floor", "main_mass", "tmd"), ("_", "u", "__")))
            run.series[short] = Series(np.array([d.stamp_ns for d in dec], dtype=np.int64),
                                       np.array([m[0] for m in msgs], dtype=np.int64), vals)
    for short in ("actuator_force", "disturbance_force"):
        if short in topics:
            msgs = bag.messages[topics[short]]
            dec = [cdr.decode_wrench_stamped(b) for _, _, b in msgs]
            run.series[short] = Series(np.array([d[0] for d in dec], dtype=np.int64),
                                       np.array([m[0] for m in msgs], dtype=np.int64),
                                       {"u" if short == "actuator_force" else "F": np.array([d[2][0] for d in dec])})
    if "design" in topics:
        for log_time, _, b in bag.messages[topics["design"]]:
            try:
                run.designs.append((log_time, json.loads(decode_string(b))))
            except (ValueError, UnicodeDecodeError):
                pass
    if "ground_truth" in run.series and len(run.series["ground_truth"]):
        run.t0 = int(run.series["ground_truth"].stamp[0])
    elif run.series:
        run.t0 = int(min(s.stamp[0] for s in run.series.values() if len(s)))
    return run


def _joints(decoded, field_name: str, names: tuple[str, ...], keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Columns by joint name (order-independent); NaN where a message lacks the joint or field."""
    out = {k: np.full(len(decoded), np.nan) for k in keys if not k.startswith("_")}
    for i, d in enumerate(decoded):
        values = getattr(d, field_name)
        if len(values) != len(d.name):
            continue
        for name, key in zip(names, keys):
            if key.startswith("_") or name not in d.name:
                continue
            out[key][i] = values[d.name.index(name)]
    return out
