"""A bag as arrays: decode the rig's topics in bulk (tools layer, no ROS imports).

Works on any rosbag2 MCAP: topics are matched by name (with or without a namespace)
and type; unknown ones are ignored, missing ones reported in ``missing``. The sensors come
in either input form: ``relative_displacement`` + ``relative_velocity``, or one
``joint_states`` with position and velocity (joints main_mass, tmd by name), read into the
same two series.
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
#: the one-topic input form: sensor series → (field, its columns) read from ``joint_states``
COMBINED = {"relative_displacement": ("position", ("x1", "x2")), "relative_velocity": ("velocity", ("v1", "v2"))}
JOINTS = ("main_mass", "tmd")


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


def _load_combined(run: RunData, msgs) -> None:
    """The sensor series from the one-topic form (position and velocity in one JointState)."""
    stamps, arrays = cdr.joint_state_columns([m[2] for m in msgs], [(f, JOINTS) for f, _ in COMBINED.values()])
    log_time = np.array([m[0] for m in msgs], dtype=np.int64)
    for (short, (_, keys)), v in zip(COMBINED.items(), arrays):
        run.series[short] = Series(stamps, log_time, {k: v[:, j].copy() for j, k in enumerate(keys)})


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
    combined = _find(bag, "joint_states", "sensor_msgs/msg/JointState")
    if combined and all(short in missing for short in COMBINED):
        missing = [m for m in missing if m not in COMBINED]
        topics["joint_states"] = combined
    run = RunData(path, bag, topics, missing=missing)
    if "joint_states" in topics:
        _load_combined(run, bag.messages[combined])
    joints = {"relative_displacement": [("position", ("main_mass", "tmd"), ("x1", "x2"))],
              "relative_velocity": [("velocity", ("main_mass", "tmd"), ("v1", "v2"))],
              "ground_truth": [("position", ("floor", "main_mass", "tmd"), ("z0", "z1", "z2")),
                               ("velocity", ("floor", "main_mass", "tmd"), ("v0", "v1", "v2")),
                               ("effort", ("main_mass",), ("u",))]}
    for short, columns in joints.items():
        if short in topics:
            msgs = bag.messages[topics[short]]
            datas = [m[2] for m in msgs]
            stamps, arrays = cdr.joint_state_columns(datas, [(f, names) for f, names, _ in columns])
            vals = {k: v[:, j].copy() for (_, _, keys), v in zip(columns, arrays) for j, k in enumerate(keys)}
            run.series[short] = Series(stamps, np.array([m[0] for m in msgs], dtype=np.int64), vals)
    for short in ("actuator_force", "disturbance_force"):
        if short in topics:
            msgs = bag.messages[topics[short]]
            stamps, v = cdr.wrench_stamped_columns([m[2] for m in msgs])
            run.series[short] = Series(stamps, np.array([m[0] for m in msgs], dtype=np.int64),
                                       {"u" if short == "actuator_force" else "F": v[:, 0].copy()})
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
