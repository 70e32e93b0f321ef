"""A Ctrl-C while a node's process is still importing ends it quietly (status 0, no traceback).

Each node module calls :func:`quiet_until_running` before its heavy imports (rclpy,
numpy, scipy: about 1.5 s on a loaded machine); :func:`tmd_control.ros.process.run_node`
then installs the handlers of the running node. Only processes that run a node get this
(``python -m <node module>`` or one of the node executables), never a program that
imports a node module, such as a test. Python's own start-up, before any project code
runs (about 0.15 s), keeps the interpreter's default.
"""
import os
import signal
import sys

NODE_EXECUTABLES = {"tmd-controller", "controller", "tmd-plant-sim", "plant_sim", "tmd-recorder", "recorder",
                    "tmd-live", "live"}


def _quit(*_):
    # nothing to clean up yet (no ROS context, no file, no thread of ours); raising SystemExit
    # instead could land inside a C extension's initialisation and surface as an ImportError
    os._exit(0)


def quiet_until_running(module_name: str) -> None:
    """Install the quiet SIGINT/SIGTERM handlers if this process runs a node (``module_name`` = __name__)."""
    if module_name == "__main__" or os.path.basename(sys.argv[0] if sys.argv else "") in NODE_EXECUTABLES:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, _quit)
