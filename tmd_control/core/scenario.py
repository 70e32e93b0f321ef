"""The shipped parameter files and tmd-run's default scenario built from them (no ROS imports).

The YAML files in ``config/`` are the one source of the default design, the paper's plant
and the default simulation; the code reads them from the installed package share
(``<prefix>/share/tmd_control/config``) or, in a source tree or an
editable install, from the repository's ``config/``.
"""
from __future__ import annotations

import os
import sys

from tmd_control.core.params import ParameterError, by_node

PACKAGE = "tmd_control"
NODES = ("tmd_controller", "tmd_plant_sim", "tmd_recorder")  #: the node names of a scenario's sections


def config_dir() -> str:
    """The folder holding the shipped ``*.yaml``: the repository's ``config/`` in a source tree or
    editable install, else ``<prefix>/share/tmd_control/config`` of a colcon or pip install."""
    package = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # .../tmd_control
    candidates = [os.path.join(os.path.dirname(package), "config")]
    d = package
    while os.path.dirname(d) != d:  # colcon: <prefix>/lib/python3.X/site-packages/tmd_control
        d = os.path.dirname(d)
        candidates.append(os.path.join(d, "share", PACKAGE, "config"))
    candidates.append(os.path.join(sys.prefix, "share", PACKAGE, "config"))  # a wheel's data_files
    for c in candidates:
        if os.path.isfile(os.path.join(c, "controller.yaml")):
            return c
    raise ParameterError(f"cannot find the shipped config/*.yaml (looked in {candidates[0]!r} and "
                         f"share/{PACKAGE}/config above the package); reinstall the package or pass a scenario file")


def config_path(name: str) -> str:
    """Path of a shipped parameter file, e.g. ``config_path('controller.yaml')``."""
    path = os.path.join(config_dir(), name)
    if not os.path.isfile(path):
        raise ParameterError(f"shipped parameter file {path!r} is missing; reinstall the package")
    return path


def _read(name: str) -> dict:
    import yaml  # local import: the pure core stays importable without PyYAML

    with open(config_path(name), encoding="utf-8") as f:
        return yaml.safe_load(f) or {}


def _merge(base: dict, over: dict) -> dict:
    """``base`` with ``over`` laid on top, mapping by mapping."""
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def by_node_name(doc, where: str = "scenario", extra: tuple[str, ...] = ()) -> dict:
    """A scenario (a ROS parameter file for the nodes of :data:`NODES`, and ``extra`` sections) keyed by
    bare node name, whichever key matched each node (``/**/tmd_controller``, ``tmd_controller``, ...):
    the offline tools' view of it."""
    return by_node(doc, NODES + extra, where)


def as_param_file(doc: dict) -> dict:
    """The offline view back as a parameter file that matches the nodes in any namespace: key ``/**/name``."""
    return {f"/**/{name}": section for name, section in doc.items()}


def default_scenario() -> dict:
    """tmd-run's default: controller.yaml + plant.yaml + run_default.yaml, keyed by bare node name
    (:func:`by_node_name`; :func:`as_param_file` gives the file for the nodes); both nodes get
    controller.yaml's plant."""
    ctrl, plant, run = (by_node_name(_read(n), n) for n in ("controller.yaml", "plant.yaml", "run_default.yaml"))
    doc = _merge({"tmd_controller": ctrl["tmd_controller"], "tmd_plant_sim": plant["tmd_plant_sim"]}, run)
    doc["tmd_plant_sim"]["ros__parameters"]["plant"] = dict(ctrl["tmd_controller"]["ros__parameters"]["plant"])
    return doc
